"""The engine's thread budget: may it run a second thread beside the caller's?

Two places do: a shifted system's factor beside the refit's own (:mod:`.solver`), and the
second ray direction of an inside test (:mod:`.rays`). A farm slot given one core must not
get two, so both ask :func:`helper_threads` first. The pipeline sets the budget:
``--threads N`` (:func:`refit_pipeline.pipeline.threads.limit_threads`) and each local
worker's share of the cores, through ``REFIT_PIPELINE_THREADS``. Unset, it is the machine's
core count. ``OMP_NUM_THREADS`` and the like bound the BLAS pools only.
"""

from __future__ import annotations

import os

__all__ = ["THREADS_ENV", "helper_threads", "set_thread_budget", "thread_budget"]

THREADS_ENV = "REFIT_PIPELINE_THREADS"
_BUDGET: list[int] = []  # set in this process (a dask worker's --threads), over the environment


def set_thread_budget(n: int | None) -> None:
    """Bound this process's engine threads to ``n`` (None: back to the environment)."""
    _BUDGET[:] = [] if n is None else [max(1, int(n))]


def thread_budget() -> int:
    """Threads the engine may use in this process (>= 1)."""
    if _BUDGET:
        return _BUDGET[0]
    value = os.environ.get(THREADS_ENV, "")
    if value.isdigit() and int(value) >= 1:
        return int(value)
    return os.cpu_count() or 1


def helper_threads() -> bool:
    """Whether a second thread may run beside the caller's."""
    return thread_budget() >= 2
