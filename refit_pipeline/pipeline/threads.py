"""Bound the threads one task uses (``--threads N``), to fit a farm slot.

Four kinds of thread matter: USD's Work pool (``Work.SetConcurrencyLimit``), the BLAS
libraries numpy, scipy and cvxopt (CHOLMOD) each bundle, OpenMP runtimes, and the engine's
own helper threads (``REFIT_PIPELINE_THREADS``, :mod:`refit_pipeline.geometry.concurrency`).
Environment variables reach processes started later (pool workers); the running
process is limited through the Work API and threadpoolctl, because BLAS and OpenMP
read their variables only when they load.
"""

from __future__ import annotations

import os

# the last is geometry.concurrency.THREADS_ENV, spelled out: importing the geometry package loads numpy
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "REFIT_PIPELINE_THREADS")


def limit_threads(n: int, *, environ: bool = True) -> None:
    """Limit this process (and, with ``environ``, processes it starts) to ``n`` threads.

    Parameters
    ----------
    n : threads per task (>= 1).
    environ : also export the limit for child processes (``OMP_NUM_THREADS`` & co and
        ``REFIT_PIPELINE_USD_THREADS``, which pool workers apply to USD).
    """
    if environ:
        for name in THREAD_ENV:
            os.environ[name] = str(n)
        os.environ["REFIT_PIPELINE_USD_THREADS"] = str(n)
    from pxr import Work
    from threadpoolctl import threadpool_limits

    from refit_pipeline.geometry.concurrency import set_thread_budget

    set_thread_budget(n)  # the engine's own helper threads (a second factor, a second ray cast)

    Work.SetConcurrencyLimit(n)
    # every BLAS (OpenBLAS, MKL, BLIS) and OpenMP runtime loaded so far; the limit stays in place
    threadpool_limits(limits=n)
