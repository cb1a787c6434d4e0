"""Execute a plan: skip up-to-date tasks, run the rest, record them, write assemblies.

Jobs run on an executor (:mod:`refit_pipeline.pipeline.executors`: this process, a
local process pool for ``--workers N``, or a Dask cluster). Workers receive file and
prim paths and return numpy arrays; only the main process writes task files, the
manifest and the assembly layers, so every file has exactly one writer.
"""

from __future__ import annotations

import logging
import math
import os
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
from refit_pipeline.pipeline.executors import Executor, make_executor
from refit_pipeline.pipeline.plan import Plan, Task, convergence_summary
from refit_pipeline.pipeline.quality import quality_summary, refit_seconds
from refit_pipeline.pipeline.progress import Progress, frames_text
from refit_pipeline.text import one_line

log = logging.getLogger(__name__)

@dataclass
class RunSummary:
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, Failure] = field(default_factory=dict)  # task id -> why it failed
    assemblies: list[str] = field(default_factory=list)
    records: dict[str, dict] = field(default_factory=dict)  # task id -> task_record(), for `run --json`

    @property
    def exit_code(self) -> int:
        """0; else the failures' exit code when they share one (3: bad inputs only), else 4."""
        codes = {f.exit_code for f in self.failed.values()}
        if not codes:
            return 0
        return codes.pop() if len(codes) == 1 else EXIT_INTERNAL


def task_record(task_id: str, unit: str, target: str, garments: list[str], state: str, *, frames: int = 0,
                seconds: float | None = None, convergence: dict | None = None, quality: dict | None = None,
                error: Failure | None = None, outputs: dict[str, str] | None = None) -> dict:
    """One task of ``run --json`` (docs/CLI.md#run-json): plain JSON values.

    ``state`` is ``"ran"``, ``"up-to-date"`` or ``"failed"``; ``seconds`` the time in this
    task's refits (None when it did not run); ``convergence`` the manifest's summary
    (:func:`~refit_pipeline.pipeline.plan.convergence_summary`), ``quality`` per garment
    the worst frame's edge distortion (:func:`~refit_pipeline.pipeline.quality.quality_summary`).
    """
    return {"id": task_id, "unit": unit, "target": target, "garments": list(garments), "state": state,
            "frames": frames, "seconds": None if seconds is None else round(seconds, 3),
            "convergence": convergence, "quality": quality,
            "error": None if error is None else {"kind": error.kind, "message": error.message},
            "outputs": outputs or {}}


def run_report(plan: Plan, summary: RunSummary, seconds: float, exit_code: int) -> dict:
    """The document ``run --json FILE`` writes: the run's counts and one record per task, in plan order."""
    return {"version": 1, "config": str(plan.config.path), "output_dir": str(plan.out_dir), "exit_code": exit_code,
            "seconds": round(seconds, 3),
            "counts": {"ran": len(summary.ran), "up_to_date": len(summary.skipped), "failed": len(summary.failed)},
            "tasks": list(summary.records.values())}


def _outputs(plan: Plan, task: Task) -> dict[str, str]:
    return {g: Path(os.path.relpath(p, plan.out_dir)).as_posix() for g, p in task.outputs.items()}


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
    runner = make_executor(executor, workers=workers, scheduler=scheduler, threads=threads, log_level=log_level,
                           log_json=log_json)
    status = task_status(plan, force)
    pending = [t for t in plan.selected if not status[t.id]]
    summary.skipped = [t.id for t in plan.selected if status[t.id]]
    _record_up_to_date(plan, status, summary)
    prepare_output_dir(plan.out_dir, check=bool(pending))
    pending = _without_unreadable(plan, pending, summary)
    progress = Progress(len(pending), progress_mode)
    jobs = make_jobs(plan, pending, runner.slots)  # frame chunks per unit: one per worker
    try:
        execute_jobs(jobs, _UnitWriter(plan, jobs, summary, progress).finish, progress, runner)
    finally:
        progress.close()
        runner.close()
    summary.assemblies = [str(p) for p in write_assemblies(plan)]
    return summary


def _record_up_to_date(plan: Plan, status: dict[str, bool], summary: RunSummary) -> None:
    """A record per selected task in plan order: up to date (from the manifest) or pending
    (run or failed tasks replace theirs as they finish)."""
    for t in plan.selected:
        entry = plan.manifest.tasks.get(t.id, {}) if status[t.id] else {}
        summary.records[t.id] = task_record(
            t.id, t.unit, t.target, t.garments, "up-to-date" if status[t.id] else "pending",
            frames=entry.get("convergence", {}).get("frames", 0), convergence=entry.get("convergence"),
            quality=entry.get("quality"), outputs=_outputs(plan, t))
    for tid in summary.skipped:
        log.info("up to date: %s", tid)


def _without_unreadable(plan: Plan, pending: list[Task], summary: RunSummary) -> list[Task]:
    """``pending`` less the tasks whose inputs are known bad before any work (a wrong prim, a
    body of other connectivity: said once per config key) or could not even be read for
    their key; those are recorded as failed."""
    if pending:
        from refit_pipeline.pipeline.inputs import check_inputs, task_problem

        found, _ = check_inputs(plan)
        for t in pending:
            bad = task_problem(found, plan, t)
            if bad is not None and t.error is None:
                t.error = Failure.of(bad.exception())
    for t in [t for t in pending if t.error]:
        summary.failed[t.id] = t.error
        summary.records[t.id] = task_record(t.id, t.unit, t.target, t.garments, "failed", error=t.error)
        plan.manifest.forget(t)
    return [t for t in pending if not t.error]


class _UnitWriter:
    """Gathers each unit's job results (one per frame chunk) and, once the last chunk is in,
    writes its task files and records its tasks in the manifest and the summary."""

    def __init__(self, plan: Plan, jobs: list[JobSpec], summary: RunSummary, progress: Progress):
        self.plan, self.summary, self.progress = plan, summary, progress
        self.tasks_by_id = {t.id: t for t in plan.tasks}
        self.chunks_left: dict[str, int] = {}
        for job in jobs:
            self.chunks_left[job.unit] = self.chunks_left.get(job.unit, 0) + 1
        self.merged: dict[str, JobResult] = {}

    def finish(self, result: JobResult, job: JobSpec) -> None:
        unit = result.unit
        if unit in self.merged:
            merge_results(self.merged[unit], result)
        else:
            self.merged[unit] = result
        self.chunks_left[unit] -= 1
        if self.chunks_left[unit]:
            return
        with directory_lock(self.plan.out_dir):  # files and their manifest entries, one run at a time
            self._write_and_record(self.merged.pop(unit), job)

    def _write_and_record(self, result: JobResult, job: JobSpec) -> None:
        plan = self.plan

        def task(target: str) -> Task:
            return self.tasks_by_id[f"{result.unit}__{target}"]

        record_outcomes(result, job, self.summary, self.progress, task_id=lambda t: task(t).id,
                        garments=lambda t: task(t).garments,
                        keep=lambda t, conv, stats: plan.manifest.record(task(t), conv, stats),
                        drop=lambda t: plan.manifest.forget(task(t)), outputs=lambda t: _outputs(plan, task(t)))
        plan.manifest.save()


def record_outcomes(result: JobResult, job: JobSpec, summary: RunSummary, progress: Progress, *,
                    task_id: Callable[[str], str], garments: Callable[[str], list[str]],
                    keep: Callable[[str, dict, dict], None], drop: Callable[[str], None],
                    outputs: Callable[[str], dict]) -> None:
    """Write a finished job's task files and record every target of it as ran or failed.

    The callables (each of a target) say what differs between a run's tasks and a farm's
    chunks: the task id, its garments, how a written target is kept (``keep(target,
    convergence, stats)``: a manifest entry, a chunk record) and a failed one dropped, and the
    output files its summary record lists.
    """
    done, write_failed = write_task_files(result, job.outputs, job.task_format)
    result.failed.update(write_failed)
    for target in done:
        tid = task_id(target)
        conv, stats = result.convergence.get(target, {}), result.stats.get(target, {})
        keep(target, conv, stats)
        summary.records[tid] = task_record(
            tid, result.unit, target, garments(target), "ran", frames=len(conv), seconds=refit_seconds(stats),
            convergence=convergence_summary(conv), quality=quality_summary(stats), outputs=outputs(target))
        summary.ran.append(tid)
        progress.finish(tid, f"done: {tid} ({frames_text(result.frames)})")
    for target, failure in result.failed.items():
        tid = task_id(target)
        drop(target)
        summary.failed[tid] = failure
        summary.records[tid] = task_record(tid, result.unit, target, garments(target), "failed", error=failure)
        # elsewhere the CLI lists failures at the end
        progress.finish(tid, f"FAILED: {tid}: {failure.message}" if progress.mode == "openjd" else "", failed=True)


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


def execute_jobs(jobs: list[JobSpec], finish: Callable[[JobResult, JobSpec], None], progress: Progress,
                 executor: Executor) -> None:
    """Run ``jobs`` on ``executor`` and call ``finish(result, job)`` in this process as each one completes.

    Only ``finish`` writes files, so every file has one writer whatever the executor.
    """
    def done(job: JobSpec, result: JobResult | None, error: BaseException | None) -> None:
        if error is not None:
            result = failed_job(job, error)
        if not executor.streams_progress:  # no partial progress from its workers: a job counts when it returns
            for t in job.targets:
                progress.advance(f"{job.unit}__{t.name}{job.task_suffix}", _job_share(job))
        finish(result, job)

    executor.run(run_job, jobs, done, progress.advance)


def failed_job(job: JobSpec, exc: BaseException) -> JobResult:
    """The result of a job whose worker failed: only its tasks fail.

    A worker that died (a crash below Python, e.g. in USD or a native library; the process
    executor ran the job again alone first) is an internal failure of those tasks; an
    exception a worker raised keeps its kind and exit code.
    """
    from concurrent.futures.process import BrokenProcessPool  # noqa: PLC0415

    result = JobResult(job.unit)
    for t in job.targets:
        if isinstance(exc, BrokenProcessPool):
            result.failed[t.name] = Failure(
                "WorkerCrash", f"the worker process died refitting {job.unit} (a crash below Python, "
                "e.g. in USD or a native library); its tasks are skipped", EXIT_INTERNAL)
        else:
            result.failed[t.name] = Failure.of(exc, f"worker failed: {type(exc).__name__}: {one_line(exc)}")
    return result


def _job_share(job: JobSpec) -> float:
    """Fraction of its task (unit x target) one job is: its frames of the unit's frames."""
    share = 1.0 if job.times is None else len(job.times) / max(job.n_times or len(job.times), 1)
    return share * job.progress_scale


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
