"""dask.distributed back end: ``run CONFIG --executor dask --scheduler tcp://HOST:PORT``.

Jobs (:class:`~refit_pipeline.pipeline.execute.JobSpec`, plain picklable data: file
and prim paths) are submitted to a running scheduler; each worker opens the stages by
path, refits, and returns numpy arrays. The submitting process writes every file, as
with the local process pool, so outputs are byte-identical to a local run. Workers need
the same package installed and the same paths visible (a shared file system).
"""

from __future__ import annotations

import logging
import uuid

from refit_pipeline.errors import RefitError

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
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ExecutorError(f"cannot reach dask scheduler {address}: {text}") from None


def worker_slots(client) -> int:
    """Total worker threads of the cluster (at least 1)."""
    return max(1, sum(client.nthreads().values()))


def remote_job(spec, threads: int | None):
    """Runs on a dask worker: bound its threads, refit, return the points."""
    from refit_pipeline.pipeline.execute import run_job

    if threads:
        from refit_pipeline.pipeline.threads import limit_threads

        limit_threads(threads, environ=False)
    return run_job(spec)


def run_on_cluster(client, jobs, finish, progress, threads: int | None) -> None:
    """Submit every job, call ``finish`` here as results arrive (in completion order)."""
    from distributed import as_completed

    from refit_pipeline.pipeline.runner import _result_or_failure

    # pure=False: a retried run must recompute, never reuse a cached result by key
    futures = {client.submit(remote_job, job, threads, pure=False, key=f"refit-{job.unit}-{i}-{uuid.uuid4().hex[:8]}"): job
               for i, job in enumerate(jobs)}
    try:
        for fut in as_completed(list(futures)):
            job = futures[fut]
            result = _result_or_failure(fut, job)
            for t in job.targets:  # workers send no partial progress; a job counts when it returns
                progress.advance(f"{job.unit}__{t.name}", _job_share(job))
            finish(result, job)
    except BaseException:
        client.cancel(list(futures))
        raise


def _job_share(job) -> float:
    """Fraction of its task (unit x target) one job is: its frames of the unit's frames."""
    return 1.0 if job.times is None else len(job.times) / max(job.n_times or len(job.times), 1)
