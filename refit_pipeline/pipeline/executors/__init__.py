"""Where work runs: one interface for every back end.

An :class:`Executor` calls a picklable top-level function ``fn(item, report)`` for each
item and hands every outcome back to a callback *in this process*, in completion
order. ``report(key, delta)`` is how a call reports progress; back ends that cannot
carry it while the call runs (``streams_progress`` False) drop it, and the caller
counts the item when it returns.

Back ends:

- :class:`SerialExecutor`: this process, one call after the other (exceptions propagate
  as from any call);
- :class:`~refit_pipeline.pipeline.executors.local.ProcessExecutor`: a local spawn
  process pool (``run --workers N``, ``report --workers N``);
- :class:`~refit_pipeline.pipeline.executors.local.ThreadExecutor`: threads, for calls
  that drive their own subprocess (``validate --workers N``: one process per asset);
- :class:`~refit_pipeline.pipeline.executors.dask.DaskExecutor`: a dask.distributed
  cluster (``run --executor dask --scheduler ADDRESS``).

A farm task (``run --task ID``) is the same unit of work run by a farm's own scheduler.
Callers write every output file in ``on_done``, so each file has one writer whatever
runs the calls.
"""

from __future__ import annotations

import logging
from typing import Any, Callable, Iterable, Protocol

#: ``on_done(item, value, error)``: ``error`` is the exception a call raised where the
#: back end ran it apart from this process (a worker that died, a remote exception), else None
DoneFn = Callable[[Any, Any, BaseException | None], None]
ReportFn = Callable[[str, float], None]

EXECUTORS = ("local", "dask")


class Executor(Protocol):
    #: calls that run at once (callers split work into at least this many pieces)
    slots: int
    #: True when ``report`` calls reach this process while the call runs
    streams_progress: bool

    def run(self, fn: Callable, items: Iterable, on_done: DoneFn, report: ReportFn | None = None) -> None:
        """Call ``fn(item, report)`` for every item; ``on_done`` here as each one finishes."""

    def close(self) -> None:
        """Release the back end's resources (pools, cluster connections)."""


class SerialExecutor:
    """This process, one call after the other."""

    slots = 1
    streams_progress = True

    def run(self, fn, items, on_done, report=None) -> None:
        for item in items:
            on_done(item, fn(item, report), None)

    def close(self) -> None:
        pass


def make_executor(kind: str = "local", *, workers: int = 1, scheduler: str | None = None,
                  threads: int | None = None, log_level: int = logging.INFO, log_json: bool = False) -> Executor:
    """The back end ``run`` asked for: ``"local"`` (``workers`` processes) or ``"dask"``.

    Raises
    ------
    ConfigError
        Unknown kind, or ``"dask"`` without a scheduler address.
    ExecutorError
        dask.distributed missing or the scheduler does not answer.
    """
    if kind == "dask":
        from refit_pipeline.pipeline.executors.dask import DaskExecutor

        return DaskExecutor(scheduler, threads=threads)
    if kind != "local":
        from refit_pipeline.errors import ConfigError

        raise ConfigError(f"unknown executor {kind!r} (one of {', '.join(EXECUTORS)})")
    if workers <= 1:
        return SerialExecutor()
    from refit_pipeline.pipeline.executors.local import ProcessExecutor

    return ProcessExecutor(workers, threads=threads, log_level=log_level, log_json=log_json)
