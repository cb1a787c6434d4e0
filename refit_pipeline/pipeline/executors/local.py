"""Local back ends: a spawn process pool, and threads for calls that start their own process.

:class:`ProcessExecutor` uses the spawn context: pxr and Embree hold threads that fork
does not copy safely. Workers get the thread limits that let N of them share the
machine's cores (``OMP_NUM_THREADS`` & co, USD's Work pool) and the parent's logging.
"""

from __future__ import annotations

import logging
import os
import queue as _queue
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool

from refit_pipeline.pipeline.executors import SerialExecutor
from refit_pipeline.pipeline.threads import THREAD_ENV


def threads_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def thread_env(workers: int, threads: int | None = None) -> dict[str, str]:
    """Thread limits so N workers share the slot's cores instead of oversubscribing them.

    An explicit ``threads`` (``--threads``) wins over variables already set.
    """
    per = str(threads or threads_per_worker(workers))
    return {n: per for n in THREAD_ENV if threads or n not in os.environ}


def _worker_init(log_level: int, log_json: bool, threads: int) -> None:
    from pxr import Work

    from refit_pipeline.pipeline.logs import setup_logging

    setup_logging(log_level, log_json)
    # Work.SetConcurrencyLimit rather than PXR_WORK_THREAD_LIMIT: same effect, no banner;
    # a limit the user gave (taken over by the CLI, see cli._adopt_usd_thread_limit) wins
    user = os.environ.get("REFIT_PIPELINE_USD_THREADS") or os.environ.get("PXR_WORK_THREAD_LIMIT")
    Work.SetConcurrencyLimit(int(user) if user and user.lstrip("-").isdigit() else threads)


def _call_with_queue(fn, item, q):
    return fn(item, lambda key, delta: q.put((key, delta)))


class ProcessExecutor:
    """``workers`` spawned processes on this machine; progress comes back through a queue.

    One item (or one worker) runs in this process: a pool would only add its start-up.

    A worker that dies (a crash below Python) breaks the whole pool: every item it took
    down runs again, alone in a fresh worker, so only an item that crashes again fails
    (``on_done(item, None, BrokenProcessPool)``); without a crash this costs nothing.
    """

    streams_progress = True

    def __init__(self, workers: int, *, threads: int | None = None, log_level: int = logging.INFO,
                 log_json: bool = False):
        self.slots = max(1, workers)
        self.threads = threads
        self.log_level = log_level
        self.log_json = log_json

    def run(self, fn, items, on_done, report=None) -> None:
        items = list(items)
        if self.slots <= 1 or len(items) <= 1:
            SerialExecutor().run(fn, items, on_done, report)
            return
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        workers = min(self.slots, len(items))
        env = thread_env(self.slots, self.threads)
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)  # spawned children inherit the environment at start
        initargs = (self.log_level, self.log_json, self.threads or threads_per_worker(self.slots))
        try:
            with ctx.Manager() as manager:
                q = manager.Queue()
                broken = []  # items lost with a worker that died
                with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                         initargs=initargs) as pool:
                    futures = {pool.submit(_call_with_queue, fn, item, q): item for item in items}
                    pending = set(futures)
                    try:
                        while pending:
                            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                            _drain(q, report)
                            for f in done:
                                value, error = _outcome(f)
                                if isinstance(error, BrokenProcessPool):
                                    broken.append(futures[f])
                                else:
                                    on_done(futures[f], value, error)
                        _drain(q, report)
                    except BaseException:
                        for f in pending:
                            f.cancel()
                        raise
                for item in broken:
                    on_done(item, *_run_alone(fn, item, ctx, q, report, initargs))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def close(self) -> None:
        pass


class ThreadExecutor:
    """``workers`` threads in this process: for calls that wait on a subprocess of their own
    (``validate`` isolates every asset in one, so a parser crash or hang costs one result)."""

    streams_progress = True

    def __init__(self, workers: int):
        self.slots = max(1, workers)

    def run(self, fn, items, on_done, report=None) -> None:
        with ThreadPoolExecutor(self.slots) as pool:
            futures = {pool.submit(fn, item, report): item for item in items}
            for f in as_completed(futures):
                on_done(futures[f], f.result(), None)

    def close(self) -> None:
        pass


def _run_alone(fn, item, ctx, q, report, initargs):
    """(value, error) of ``fn(item)`` in a worker process of its own: its death fails only this item."""
    with ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init, initargs=initargs) as pool:
        future = pool.submit(_call_with_queue, fn, item, q)
        while not wait([future], timeout=0.25)[0]:
            _drain(q, report)
        _drain(q, report)
    return _outcome(future)


def _outcome(future):
    """(value, None), or (None, exception) for a call that raised or whose worker died."""
    try:
        return future.result(), None
    except Exception as exc:  # noqa: BLE001 - BrokenProcessPool and the like: the caller decides
        return None, exc


def _drain(q, report) -> None:
    while True:
        try:
            key, delta = q.get_nowait()
        except _queue.Empty:
            return
        if report is not None:
            report(key, delta)
