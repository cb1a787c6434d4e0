"""Bound the threads one task uses (``--threads N``), to fit a farm slot.

Three pools matter: USD's Work pool (``Work.SetConcurrencyLimit``), the OpenBLAS builds
that numpy, scipy and cvxopt (CHOLMOD) each bundle, and OpenMP. Environment variables
reach processes started later (pool workers); the running process is limited through
the Work API and OpenBLAS's own ``*_set_num_threads`` entry points, because the BLAS
libraries read their variables only when they load.
"""

from __future__ import annotations

import ctypes
import os

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
            "scipy_openblas_set_num_threads64_")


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

    Work.SetConcurrencyLimit(n)
    for lib in _loaded_openblas():
        for sym in _SETTERS:
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.argtypes = [ctypes.c_int]
                fn(n)
                break


def _loaded_openblas() -> list[ctypes.CDLL]:
    """OpenBLAS libraries already mapped into this process (Linux; elsewhere none)."""
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower() and line.split()[-1].startswith("/")}
    except OSError:
        return []
    libs = []
    for p in sorted(paths):
        try:
            libs.append(ctypes.CDLL(p))
        except OSError:
            continue
    return libs
