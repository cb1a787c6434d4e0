"""The engine's thread budget: may it run a second thread beside the caller's?

Three places in the engine do: a shifted system's factor beside the refit's own and a large
system's METIS ordering beside its AMD analysis (:mod:`.solver`), and the second ray
direction of an inside test (:mod:`.rays`); the
pipeline prepares and refits up to :func:`thread_budget` garment poses side by side (a single
pose: its targets), in ``pipeline.execute``. A farm slot given one core must not get two, so
all of them ask first. The pipeline sets the budget:
``--threads N`` (:func:`refit_pipeline.pipeline.threads.limit_threads`) and each local
worker's share of the cores, through ``REFIT_PIPELINE_THREADS``. Unset, it is the machine's
core count. ``OMP_NUM_THREADS`` and the like bound the BLAS pools only.
"""

from __future__ import annotations

import importlib
import os
import threading

__all__ = ["THREADS_ENV", "Pending", "helper_threads", "in_thread", "lazy_import", "set_thread_budget",
           "thread_budget"]

_IMPORTS = threading.RLock()

THREADS_ENV = "REFIT_PIPELINE_THREADS"
_BUDGET: list[int] = []  # set in this process (a dask worker's --threads), over the environment


def lazy_import(name: str):
    """``importlib.import_module(name)``, one thread at a time.

    The engine imports its accelerators (cvxopt, pymetis, lagrange) on first use, and
    refits run side by side in threads: two threads importing a package's submodule for the
    first time at once can find it half made ("cannot access submodule 'cholmod' of module
    'cvxopt' (most likely due to a circular import)").
    """
    with _IMPORTS:
        return importlib.import_module(name)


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


class Pending:
    """A call running in a thread of its own; :meth:`result` joins it."""

    def __init__(self, fn, name: str):
        self._outcome: list = []  # [(value, None)] or [(None, exception)]

        def run():
            try:
                self._outcome.append((fn(), None))
            except BaseException as exc:  # noqa: BLE001 - raised again by result(), in the caller's thread
                self._outcome.append((None, exc))

        self._thread = threading.Thread(target=run, name=name)
        self._thread.start()

    def result(self):
        """The call's return value; its exception, if it raised one, is raised here."""
        self._thread.join()
        value, error = self._outcome[0]
        if error is not None:
            raise error
        return value


def in_thread(fn, name: str) -> Pending:
    """Start ``fn()`` beside the caller (ask :func:`helper_threads` first). A thread per call,
    not a pool: a pool's workers would not survive a fork."""
    return Pending(fn, name)
