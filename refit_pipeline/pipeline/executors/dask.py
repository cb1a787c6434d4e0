"""dask.distributed back end: ``run CONFIG --executor dask --scheduler tcp://HOST:PORT``.

Jobs (:class:`~refit_pipeline.pipeline.execute.JobSpec`, plain picklable data: file
and prim paths) are submitted to a running scheduler; each worker opens the stages by
path, refits, and returns numpy arrays. The submitting process writes every file, as
with the local process pool, so outputs are byte-identical to a local run. Workers need
the same package installed and the same paths visible (a shared file system).
"""

from __future__ import annotations

import logging
import os
import uuid
from contextlib import contextmanager
from urllib.parse import urlparse

from refit_pipeline.errors import RefitError
from refit_pipeline.text import one_line

log = logging.getLogger(__name__)

CONNECT_TIMEOUT = "10s"


class ExecutorError(RefitError):
    """The execution back end is unavailable (exit code 4)."""


def connect(address: str | None):
    """A :class:`distributed.Client` for the scheduler at ``address``.

    Raises
    ------
    ConfigError
        No address given.
    ExecutorError
        dask.distributed is not installed or the scheduler does not answer.
    """
    from refit_pipeline.errors import ConfigError

    if not address:
        raise ConfigError("--executor dask needs --scheduler tcp://HOST:PORT")
    try:
        from distributed import Client
    except ImportError:
        raise ExecutorError("--executor dask needs dask.distributed (pip install 'dask[distributed]')") from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ExecutorError(f"cannot reach dask scheduler {address}: {one_line(exc)}") from None


def worker_slots(client) -> int:
    """Total worker threads of the cluster (at least 1)."""
    return max(1, sum(client.nthreads().values()))


def host_threads(client) -> dict[str, int]:
    """{host: the worker threads of every worker process on it}, from the scheduler."""
    out: dict[str, int] = {}
    for address, info in client.scheduler_info().get("workers", {}).items():
        host = urlparse(address).hostname or address
        out[host] = out.get(host, 0) + int(info.get("nthreads", 1))
    return out


def default_job_threads(cores: int, sharing: int) -> int:
    """A job's thread budget without ``--threads``: its host's cores shared among the worker
    threads there (each may run a job at once), at least 1."""
    return max(1, int(cores) // max(1, int(sharing)))


def _remote_call(fn, item, threads: int | None, sharing: dict[str, int] | None = None):
    """Runs on a dask worker: bound its threads, then the call (its progress stays there).
    Without ``threads``, the budget is the host's cores over the worker threads on that host
    (``sharing``), so jobs side by side on one host do not each take every core."""
    from refit_pipeline.pipeline.threads import limit_threads

    if not threads and sharing:
        from distributed import get_worker

        host = urlparse(get_worker().address).hostname
        threads = default_job_threads(os.cpu_count() or 1, sharing.get(host, 1))
    if threads:
        limit_threads(threads, environ=False)
    return fn(item, None)


class DaskExecutor:
    """Calls submitted to the dask.distributed scheduler at ``address``.

    Workers send no partial progress (``streams_progress`` False): an item counts when
    its result arrives.
    """

    streams_progress = False

    def __init__(self, address: str | None, *, threads: int | None = None):
        self.client = connect(address)
        self.slots = worker_slots(self.client)  # e.g. frame chunks per unit: one per worker thread
        self.threads = threads
        self.sharing = None if threads else host_threads(self.client)

    def run(self, fn, items, on_done, report=None) -> None:
        """Submit every item, call ``on_done`` here as results arrive (in completion order)."""
        from distributed import as_completed

        name = getattr(fn, "__name__", "call")
        # pure=False: a retried run must recompute, never reuse a cached result by key
        futures = {self.client.submit(_remote_call, fn, item, self.threads, self.sharing, pure=False,
                                      key=f"refit-{name}-{i}-{uuid.uuid4().hex[:8]}"): item
                   for i, item in enumerate(items)}
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                try:
                    value, error = fut.result(), None
                except Exception as exc:  # noqa: BLE001 - a remote exception or a lost worker: the caller decides
                    value, error = None, exc
                on_done(futures[fut], value, error)
        except BaseException:
            self.client.cancel(list(futures))
            raise

    def close(self) -> None:
        self.client.close()


@contextmanager
def loopback_cluster(n_workers: int = 2, threads_per_worker: int = 1):
    """A real dask.distributed scheduler and ``n_workers`` worker processes on 127.0.0.1.

    :class:`distributed.LocalCluster`, for tests, benchmarks and trying ``--executor dask``
    on one machine; a studio cluster is started with ``dask scheduler`` / ``dask worker``
    (docs/FARM.md).

    Yields
    ------
    str : the scheduler address, ``tcp://127.0.0.1:PORT``.
    """
    from distributed import LocalCluster

    limits = {name: str(threads_per_worker) for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    with LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker, processes=True,
                      host="127.0.0.1", dashboard_address=None, env=limits) as cluster:
        yield cluster.scheduler_address
