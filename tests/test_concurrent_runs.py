"""Two runs writing the same output folder at once: they take turns, nothing interleaves.

Every write to an output folder (task files with their manifest entries, assemblies)
happens under an exclusive ``flock`` on the folder (``refit_pipeline.files.directory_lock``),
so a second run waits for the first one's writes instead of interleaving with them.
Real CLI subprocesses on the same synthetic project as the fault-injection tests.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from conftest import tree_hashes
from test_fault_injection import _project, _start

REPO = Path(__file__).resolve().parents[1]


def _finish(proc: subprocess.Popen) -> str:
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err.decode()
    return err.decode()


def _reference(tmp_path: Path) -> dict[str, str]:
    config = _project(tmp_path / "reference")
    _finish(_start(config))
    return tree_hashes(tmp_path / "reference/out")


def test_two_identical_runs_at_once(tmp_path):
    reference = _reference(tmp_path)
    config = _project(tmp_path / "shared")
    first, second = _start(config), _start(config, "--force")
    assert _finish(first) == _finish(second) == ""
    assert tree_hashes(tmp_path / "shared/out") == reference  # same files, same bytes, no temporaries


def test_runs_split_by_target_at_once_keep_every_variant(tmp_path):
    """Each run writes the assemblies last, under the lock, from the merged manifest: the
    later one lists both targets, so no variant is lost whatever the order."""
    reference = _reference(tmp_path)
    config = _project(tmp_path / "shared")
    wide, tall = _start(config, "--target", "wide"), _start(config, "--target", "tall")
    _finish(wide), _finish(tall)
    assert tree_hashes(tmp_path / "shared/out") == reference


HOLD_LOCK = """
import sys, time
from refit_pipeline.files import directory_lock
with directory_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_a_run_waits_for_the_folder_lock_of_another(tmp_path):
    config = _project(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out), "3"], stdout=subprocess.PIPE,
                              text=True, cwd=REPO, env=dict(os.environ, PYTHONDONTWRITEBYTECODE="1"))
    assert holder.stdout.readline().strip() == "locked"
    released = time.monotonic() + 3.0  # not earlier than this
    run = _start(config)
    while run.poll() is None and time.monotonic() < released - 0.3:
        assert not (out / "manifest.json").exists()  # nothing written while another holds the lock
        time.sleep(0.05)
    _finish(run)
    assert time.monotonic() >= released - 0.3
    holder.wait(timeout=30)
    assert (out / "tasks/jacket/tall.usdc").is_file()
