"""`--threads N` limits the BLAS and OpenMP pools already loaded in the process, and USD's."""

from __future__ import annotations

import json
import os
import subprocess
import sys

SCRIPT = """
import json
import numpy, scipy.linalg, cvxopt.cholmod  # the engine's BLAS libraries, loaded as a task loads them
from pxr import Work
from threadpoolctl import threadpool_info

before = [i["num_threads"] for i in threadpool_info()]
from refit_pipeline.pipeline.threads import limit_threads
limit_threads(1)
print(json.dumps({"before": before, "after": [i["num_threads"] for i in threadpool_info()],
                  "apis": [i["internal_api"] for i in threadpool_info()], "usd": Work.GetConcurrencyLimit()}))
"""


def test_limit_threads_reaches_every_loaded_pool():
    env = dict(os.environ, OMP_NUM_THREADS="2", OPENBLAS_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert "openblas" in got["apis"] and max(got["before"]) == 2  # numpy's and scipy's OpenBLAS at least
    assert got["after"] == [1] * len(got["before"])
    assert got["usd"] == 1
