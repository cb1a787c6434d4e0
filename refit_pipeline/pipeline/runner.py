"""Execute a plan: skip up-to-date tasks, run the rest, record them, write assemblies.

``--workers N`` runs chunks of frames in a ``ProcessPoolExecutor`` (spawn context: pxr
is not fork-safe once its thread pool is running). Workers receive file and prim paths
and return numpy arrays; only the main process writes task files, the manifest and
the assembly layers, so every file has exactly one writer.
"""

from __future__ import annotations

import logging
import math
import os
import queue as _queue
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from refit_pipeline.errors import EXIT_INTERNAL, Failure, InputError, OutputError
from refit_pipeline.files import check_writable, directory_lock, remove_quietly, sweep_stale_temporaries, temp_token
from refit_pipeline.pipeline.execute import (
    JobResult,
    JobSpec,
    merge_results,
    run_job,
    unit_times,
    write_task_files,
)
from refit_pipeline.pipeline.plan import Plan, Task
from refit_pipeline.pipeline.progress import Progress

log = logging.getLogger(__name__)

@dataclass
class RunSummary:
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, Failure] = field(default_factory=dict)  # task id -> (kind, message) + exit code
    assemblies: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0; else the failures' exit code when they share one (3: bad inputs only), else 4."""
        codes = {getattr(f, "exit_code", EXIT_INTERNAL) for f in self.failed.values()}
        if not codes:
            return 0
        return codes.pop() if len(codes) == 1 else EXIT_INTERNAL


def task_status(plan: Plan, force: bool) -> dict[str, bool]:
    """{task id: up to date?}."""
    return {t.id: (not force) and plan.manifest.is_up_to_date(t) for t in plan.selected}


def make_jobs(plan: Plan, tasks: list[Task], workers: int) -> list[JobSpec]:
    """One job per unit; with several workers, each unit's frames are split into chunks.

    Every job refits its frames to all of the unit's pending targets, so each garment
    pose is prepared exactly once whatever the worker count. Chunks of the largest
    units come first so that small units fill in at the end.
    """
    by_unit: dict[str, list[Task]] = {}
    for t in tasks:
        by_unit.setdefault(t.unit, []).append(t)
    jobs: list[tuple[int, JobSpec]] = []
    for unit, ts in by_unit.items():
        garments = [plan.garments[g] for g in ts[0].garments]
        base = dict(
            unit=unit, garments=garments, source=plan.bodies[plan.sources[unit]],
            targets=[plan.bodies[t.target] for t in ts], outputs={t.target: dict(t.outputs) for t in ts},
            frames=plan.frames, solver=plan.solver, units_policy=plan.config.model.units,
            task_format=plan.config.model.output.task_format)
        times: list = [None]
        if workers > 1:
            try:
                times = unit_times(garments, plan.frames)
            except Exception:  # noqa: BLE001 - the job itself will report the problem
                times = [None]
        n = max(1, min(workers, len(times)))
        if n == 1:
            jobs.append((len(times) * len(ts), JobSpec(**base)))
            continue
        size = math.ceil(len(times) / n)
        for i in range(0, len(times), size):
            chunk = tuple(times[i:i + size])
            jobs.append((len(chunk) * len(ts), JobSpec(**base, times=chunk, n_times=len(times))))
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i][0])  # stable: config order among equals
    return [jobs[i][1] for i in order]


def _worker_init(log_level: int, log_json: bool, threads: int) -> None:
    from pxr import Work

    from refit_pipeline.pipeline.logs import setup_logging

    setup_logging(log_level, log_json)
    # Work.SetConcurrencyLimit rather than PXR_WORK_THREAD_LIMIT: same effect, no banner;
    # a limit the user gave (taken over by the CLI, see cli._adopt_usd_thread_limit) wins
    user = os.environ.get("REFIT_PIPELINE_USD_THREADS") or os.environ.get("PXR_WORK_THREAD_LIMIT")
    Work.SetConcurrencyLimit(int(user) if user and user.lstrip("-").isdigit() else threads)


def _run_job_with_queue(spec: JobSpec, q) -> JobResult:
    return run_job(spec, lambda task_id, delta: q.put((task_id, delta)))


def _threads_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def _thread_env(workers: int, threads: int | None = None) -> dict[str, str]:
    """Thread limits so N workers share the slot's cores instead of oversubscribing them.

    An explicit ``threads`` (``--threads``) wins over variables already set.
    """
    per = str(threads or _threads_per_worker(workers))
    names = ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"]
    return {n: per for n in names if threads or n not in os.environ}


def run_plan(plan: Plan, *, workers: int = 1, force: bool = False, progress_mode: str = "auto",
             log_level: int = logging.INFO, log_json: bool = False, executor: str = "local",
             scheduler: str | None = None, threads: int | None = None) -> RunSummary:
    """Run every selected task of ``plan`` that is not up to date, then write the assemblies.

    Parameters
    ----------
    workers : local worker processes (``executor="local"``).
    executor : ``"local"`` (this machine, a process pool when ``workers > 1``) or ``"dask"``
        (jobs are submitted to the dask.distributed scheduler at ``scheduler``).
    threads : threads one job may use (USD Work, BLAS); default cores / workers.
    """
    summary = RunSummary()
    client = None
    if executor == "dask":
        from refit_pipeline.pipeline.executors.dask import connect, worker_slots

        client = connect(scheduler)
        workers = worker_slots(client)  # frame chunks per unit: one per dask worker thread
    status = task_status(plan, force)
    pending = [t for t in plan.selected if not status[t.id]]
    summary.skipped = [t.id for t in plan.selected if status[t.id]]
    for tid in summary.skipped:
        log.info("up to date: %s", tid)
    tasks_by_id = {t.id: t for t in plan.tasks}
    prepare_output_dir(plan.out_dir, check=bool(pending))
    for t in [t for t in pending if t.error]:  # its inputs could not even be read for its key
        pending.remove(t)
        summary.failed[t.id] = t.error
        plan.manifest.forget(t)
    progress = Progress(len(pending), progress_mode)
    jobs = make_jobs(plan, pending, workers)
    chunks_left = {}
    for job in jobs:
        chunks_left[job.unit] = chunks_left.get(job.unit, 0) + 1
    merged: dict[str, JobResult] = {}

    def finish(result: JobResult, job: JobSpec) -> None:
        unit = result.unit
        if unit in merged:
            merge_results(merged[unit], result)
        else:
            merged[unit] = result
        chunks_left[unit] -= 1
        if chunks_left[unit]:
            return
        result = merged.pop(unit)
        with directory_lock(plan.out_dir):  # files and their manifest entries, one run at a time
            _write_and_record(result, job)

    def _write_and_record(result: JobResult, job: JobSpec) -> None:
        unit = result.unit
        done, write_failed = write_task_files(result, job.outputs, job.task_format)
        result.failed.update(write_failed)
        for target in done:
            task = tasks_by_id[f"{unit}__{target}"]
            plan.manifest.record(task, result.convergence.get(target, {}))
            summary.ran.append(task.id)
            progress.update(task.id, 1.0)
            progress.status(f"done: {task.id} ({result.frames} frames)")
        for target, failure in result.failed.items():
            msg = failure[1]
            task = tasks_by_id[f"{unit}__{target}"]
            plan.manifest.forget(task)
            summary.failed[task.id] = failure
            progress.update(task.id, 1.0)
            if progress.mode == "openjd":  # elsewhere the CLI lists failures at the end
                progress.status(f"FAILED: {task.id}: {msg}")
        plan.manifest.save()

    try:
        execute_jobs(jobs, finish, progress, workers=workers, client=client, threads=threads,
                     log_level=log_level, log_json=log_json)
    finally:
        progress.close()
        if client is not None:
            client.close()
    summary.assemblies = [str(p) for p in write_assemblies(plan)]
    return summary


def prepare_output_dir(out_dir: Path, check: bool = True) -> None:
    """Before any work: prove the output folder is writable, and clear what killed runs left.

    Failing here costs one clear line (``cannot write to output folder ...``) instead of
    the whole refit's time and a failure per task. ``check=False`` (nothing to refit: an
    up-to-date re-run writes nothing, not even a probe) only sweeps.
    """
    if check:
        check_writable(out_dir)
    for p in sweep_stale_temporaries(out_dir):
        log.info("removed %s, left by a run that was killed", p)


def execute_jobs(jobs: list[JobSpec], finish: Callable[[JobResult, JobSpec], None], progress: Progress, *,
                 workers: int = 1, client=None, threads: int | None = None, log_level: int = logging.INFO,
                 log_json: bool = False) -> None:
    """Run ``jobs`` and call ``finish(result, job)`` in this process as each one completes.

    In this process (one worker or one job), in a local spawn process pool, or on a
    dask.distributed cluster (``client``). Only ``finish`` writes files, so every file
    has one writer whatever the executor.
    """
    if client is not None:
        from refit_pipeline.pipeline.executors.dask import run_on_cluster

        run_on_cluster(client, jobs, finish, progress, threads)
    elif workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            finish(run_job(job, progress.advance), job)
    else:
        _run_parallel(jobs, workers, progress, finish, log_level, log_json, threads)


def _run_parallel(jobs, workers, progress, finish, log_level, log_json, threads=None) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    env = _thread_env(workers, threads)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # spawned children inherit the environment at start
    try:
        with ctx.Manager() as manager:
            q = manager.Queue()
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                     initargs=(log_level, log_json, threads or _threads_per_worker(workers))) as pool:
                futures = {pool.submit(_run_job_with_queue, job, q): job for job in jobs}
                pending = set(futures)
                broken = []  # jobs lost with a worker that died (a crash below Python)
                try:
                    while pending:
                        done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                        _drain(q, progress)
                        for f in done:
                            if not f.cancelled() and isinstance(f.exception(), BrokenProcessPool):
                                broken.append(futures[f])
                            else:
                                finish(_result_or_failure(f, futures[f]), futures[f])
                    _drain(q, progress)
                except BaseException:
                    for f in pending:
                        f.cancel()
                    raise
            # a dead worker breaks the whole pool: every job it took down runs again, alone in
            # a fresh worker, so only the job that crashes again fails (no cost without a crash)
            for job in broken:
                finish(_run_alone(job, ctx, q, progress, log_level, log_json,
                                  threads or _threads_per_worker(workers)), job)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _run_alone(job: JobSpec, ctx, q, progress: Progress, log_level, log_json, threads) -> JobResult:
    """Run one job in a worker process of its own; its death fails only this job's tasks."""
    with ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init,
                             initargs=(log_level, log_json, threads)) as pool:
        future = pool.submit(_run_job_with_queue, job, q)
        while True:
            done, _ = wait([future], timeout=0.25)
            _drain(q, progress)
            if done:
                break
    if isinstance(future.exception(), BrokenProcessPool):
        result = JobResult(job.unit)
        for t in job.targets:
            result.failed[t.name] = Failure(
                "WorkerCrash", f"the worker process died refitting {job.unit} (a crash below Python, "
                "e.g. in USD or a native library); its tasks are skipped", EXIT_INTERNAL)
        return result
    return _result_or_failure(future, job)


def _result_or_failure(future, job: JobSpec) -> JobResult:
    """The job's result; a crashed worker (e.g. a parser crash) fails only that job's tasks."""
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - BrokenProcessPool and the like
        result = JobResult(job.unit)
        text = " ".join(str(exc).split()) or type(exc).__name__
        for t in job.targets:
            result.failed[t.name] = Failure.of(exc, f"worker failed: {type(exc).__name__}: {text}")
        return result


def _drain(q, progress: Progress) -> None:
    while True:
        try:
            task_id, delta = q.get_nowait()
        except _queue.Empty:
            return
        progress.advance(task_id, delta)


def write_assemblies(plan: Plan, *, done: set[str] | None = None, task_file=None, decorate=None) -> list[Path]:
    """One assembly layer per garment of the plan; variants for every up-to-date task.

    The source character's variant is the untouched original and is the default
    selection. Written only when the bytes change.

    Parameters
    ----------
    done : ids of the tasks that get a variant (default: those the manifest records as up to date).
    task_file : ``(garment, target) -> Path`` the variant references (default ``plan.task_file``).
    decorate : ``(layer, out, garment, root, variant_set)`` called before writing, e.g. to add
        value clips (``assemble``).
    """
    with directory_lock(plan.out_dir):  # a concurrent run must not write an older assembly over ours
        return _write_assemblies(plan, done=done, task_file=task_file, decorate=decorate)


def _write_assemblies(plan: Plan, *, done, task_file, decorate) -> list[Path]:
    from refit_pipeline.pipeline import preflight
    from refit_pipeline.usd.garment import garment_mesh_prims
    from refit_pipeline.usd.layers import LayerMetadata, Variant, build_assembly_layer
    from refit_pipeline.usd.stage import open_stage, stage_units

    cfg = plan.config
    out_cfg = cfg.model.output
    written = []
    if done is None:
        plan.manifest.save()  # merge entries other processes recorded meanwhile
    done_tasks = {(t.unit, t.target): t for t in plan.tasks
                  if (t.id in done if done is not None else plan.manifest.is_up_to_date(t))}
    task_file = task_file or plan.task_file
    unit_of = {g: t.unit for t in plan.tasks for g in t.garments}
    for unit, members in cfg.units():
        if unit not in plan.sources:
            continue
        for g in members:
            gj = plan.garments[g]
            if preflight.crashed(gj.stage):  # opening it here would crash this process
                continue
            try:
                stage = open_stage(gj.stage)
                root, _ = garment_mesh_prims(stage, gj.prims)
            except InputError as exc:  # its tasks failed and say why; the other garments go on
                log.debug("no assembly for %s: %s", g, exc)
                continue
            units = stage_units(stage)
            meta = LayerMetadata(
                units.meters_per_unit, units.up_axis, stage.GetTimeCodesPerSecond(), stage.GetFramesPerSecond(),
                stage.GetStartTimeCode() if stage.HasAuthoredTimeCodeRange() else None,
                stage.GetEndTimeCode() if stage.HasAuthoredTimeCodeRange() else None)
            source = plan.sources[unit]
            variants = [Variant(source, None)]
            for target in cfg.targets_of(g):
                if (unit_of.get(g, unit), target) in done_tasks:
                    variants.append(Variant(target, task_file(g, target)))
            out = plan.assembly_file(g)
            layer = build_assembly_layer(out, root_path=root, garment_file=Path(gj.stage),
                                         variant_set=out_cfg.variant_set, variants=variants,
                                         default_variant=source, meta=meta, arc=out_cfg.arc)
            if decorate is not None:
                decorate(layer, out, g, root, out_cfg.variant_set)
            export_if_changed(layer, out)
            written.append(out)
    return written


def export_if_changed(layer, path: Path) -> bool:
    """Atomically write ``layer`` to ``path`` unless the file already has those bytes."""
    from refit_pipeline.usd.layers import export_atomic

    from refit_pipeline.files import ensure_dir, output_error

    ensure_dir(path.parent)
    probe = path.with_name(f"{path.stem}.{temp_token()}.probe{path.suffix}")
    try:
        if not layer.Export(str(probe)):
            raise OutputError(f"cannot write {path}: USD export failed")
        if path.is_file() and path.read_bytes() == probe.read_bytes():
            return False
    except OSError as exc:
        if isinstance(exc, OutputError):
            raise
        raise output_error(path, exc) from None
    finally:
        remove_quietly(probe)
    export_atomic(layer, path)
    return True
