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
import shutil
import uuid
from contextlib import contextmanager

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
        for fut in as_completed(list(futures), loop=client.loop):
            job = futures[fut]
            result = _result_or_failure(fut, job)
            for t in job.targets:  # workers send no partial progress; a job counts when it returns
                progress.advance(f"{job.unit}__{t.name}{job.task_suffix}", _job_share(job))
            finish(result, job)
    except BaseException:
        client.cancel(list(futures))
        raise


def _job_share(job) -> float:
    """Fraction of its task (unit x target) one job is: its frames of the unit's frames."""
    share = 1.0 if job.times is None else len(job.times) / max(job.n_times or len(job.times), 1)
    return share * job.progress_scale


@contextmanager
def loopback_cluster(n_workers: int = 2, threads_per_worker: int = 1, timeout: float = 60.0):
    """A real dask.distributed scheduler and ``n_workers`` worker processes on 127.0.0.1.

    For tests, benchmarks and trying ``--executor dask`` on one machine; a studio
    cluster is started by its own tooling (``dask scheduler`` / ``dask worker``).

    Yields
    ------
    str : the scheduler address, ``tcp://127.0.0.1:PORT``.
    """
    import json
    import subprocess
    import sys
    import tempfile
    import time

    tmp = tempfile.mkdtemp(prefix="refit-dask-")
    sched_file = os.path.join(tmp, "scheduler.json")
    env = dict(os.environ, OMP_NUM_THREADS=str(threads_per_worker), OPENBLAS_NUM_THREADS=str(threads_per_worker),
               MKL_NUM_THREADS=str(threads_per_worker))
    procs: list[subprocess.Popen] = []
    logs = open(os.path.join(tmp, "cluster.log"), "wb")
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", sched_file], stdout=logs, stderr=logs, env=env))
        deadline = time.monotonic() + timeout
        address = None
        while address is None:
            if procs[0].poll() is not None or time.monotonic() > deadline:
                raise ExecutorError(f"dask scheduler did not start (log: {logs.name})")
            try:
                with open(sched_file) as fh:
                    address = json.load(fh)["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.1)
        for i in range(n_workers):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", str(threads_per_worker),
                 "--no-nanny", "--no-dashboard", "--name", f"refit-worker-{i}", "--local-directory", tmp],
                stdout=logs, stderr=logs, env=env))
        from distributed import Client

        with Client(address, timeout="30s", set_as_default=False) as client:
            client.wait_for_workers(n_workers, timeout=max(1.0, deadline - time.monotonic()))
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        logs.close()
        shutil.rmtree(tmp, ignore_errors=True)
