"""Farm tasks: refit units split into frame chunks, run one at a time, assembled at the end.

A *farm task* is one refit unit (a garment, or a layer group refit together) x its
selected targets x one chunk of frames. Its id is ``<unit>@<frames>``, e.g. ``upper@1-10``
(``upper@static`` for a garment with a default value only). Inside a task every garment
pose is prepared once and refit to each of the task's targets, as in a plain ``run``.

Each farm task writes only its own files, so retries and concurrent tasks never share
a file:

- ``tasks/<garment>/<target>.<frames>.<ext>``: the chunk's refit points (``over`` specs);
- ``records/<unit>/<target>.<frames>.json``: the chunk's key and output SHA-256s, which
  make the task idempotent (a retry whose inputs did not change does nothing), and the
  chunk's convergence summary (:func:`~refit_pipeline.pipeline.plan.convergence_summary`).

``assemble`` then writes the assembly layers: a target whose frames come from several
chunks gets a variant that joins them with USD value clips (one clip per chunk file,
identity time mapping) and references the first chunk for the default value.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from refit_pipeline.errors import ConfigError
from refit_pipeline.files import write_text_atomic
from refit_pipeline.pipeline.execute import JobResult, JobSpec, unit_times
from refit_pipeline.pipeline.executors import SerialExecutor, make_executor
from refit_pipeline.pipeline.frame_ranges import format_frames, parse_frames
from refit_pipeline.pipeline.plan import Plan, Task, convergence_summary, sha256_of
from refit_pipeline.pipeline.progress import Progress
from refit_pipeline.pipeline.runner import RunSummary, execute_jobs, prepare_output_dir, record_outcomes, task_record

log = logging.getLogger(__name__)

DEFAULT_CHUNK_SIZE = 10
RECORDS_DIR = "records"
STATIC = "static"
MAX_LABEL = 40


@dataclass
class FarmTask:
    """One unit x its selected targets x one chunk of frames."""

    unit: str
    label: str
    times: tuple[float | None, ...]
    n_times: int  # the unit's number of selected time codes
    garments: list[str]
    targets: list[str]  # selected targets
    base: dict[str, Task] = field(repr=False, default_factory=dict)  # target -> the unit x target task

    @property
    def id(self) -> str:
        return f"{self.unit}@{self.label}"

    @property
    def frames_expr(self) -> str:
        """The chunk as a frame expression (``static`` for a default-value garment)."""
        return STATIC if self.times == (None,) else format_frames(list(self.times))


def chunk_label(times: tuple[float | None, ...]) -> str:
    """File-name-safe label of a chunk: ``1-10``, ``1-3_7``, ``static``; long ones are hashed."""
    if times == (None,):
        return STATIC
    label = format_frames(list(times)).replace(",", "_")
    if len(label) > MAX_LABEL:
        digest = hashlib.sha256(json.dumps([float(t) for t in times]).encode()).hexdigest()[:10]
        label = f"{times[0]:g}-{times[-1]:g}~{digest}"
    return label


def chunk_file(plan: Plan, garment: str, target: str, label: str) -> Path:
    ext = plan.config.model.output.task_format
    return plan.out_dir / "tasks" / garment / f"{target}.{label}.{ext}"


def record_file(plan: Plan, unit: str, target: str, label: str) -> Path:
    return plan.out_dir / RECORDS_DIR / unit / f"{target}.{label}.json"


def chunk_key(task: Task, times: tuple[float | None, ...]) -> str:
    """The unit x target task's key (inputs, options, code) plus the chunk's time codes."""
    payload = {"task": task.key, "times": [None if t is None else float(t) for t in times]}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def chunk_outputs(plan: Plan, ft: FarmTask, target: str) -> dict[str, str]:
    return {g: str(chunk_file(plan, g, target, ft.label)) for g in ft.garments}


def _units(plan: Plan) -> dict[str, list[Task]]:
    by_unit: dict[str, list[Task]] = {}
    for t in plan.tasks:
        by_unit.setdefault(t.unit, []).append(t)
    return by_unit


def _unit_times(plan: Plan, unit: str, tasks: list[Task]) -> list[float | None]:
    return unit_times([plan.garments[g] for g in tasks[0].garments], plan.frames)


def farm_tasks(plan: Plan, chunk_size: int = DEFAULT_CHUNK_SIZE) -> list[FarmTask]:
    """Every farm task of the plan's selected units and targets, in config order.

    Consecutive groups of ``chunk_size`` of each unit's selected time codes (opens the
    garment stages to list them).

    Raises
    ------
    InputError
        A garment stage cannot be read or has none of the selected frames.
    """
    if chunk_size < 1:
        raise ConfigError(f"--chunk-size must be at least 1, got {chunk_size}")
    out = []
    for unit, tasks in _units(plan).items():
        selected = [t for t in tasks if t.selected]
        if not selected:
            continue
        times = _unit_times(plan, unit, tasks)
        for i in range(0, len(times), chunk_size):
            chunk = tuple(times[i:i + chunk_size])
            out.append(_farm_task(plan, unit, tasks, chunk, len(times)))
    return out


def _farm_task(plan: Plan, unit: str, tasks: list[Task], chunk: tuple, n_times: int) -> FarmTask:
    selected = [t for t in tasks if t.selected]
    return FarmTask(unit, chunk_label(chunk), chunk, n_times, list(tasks[0].garments),
                    [t.target for t in selected], {t.target: t for t in tasks})


def resolve_tasks(plan: Plan, ids: list[str], chunk_size: int = DEFAULT_CHUNK_SIZE) -> list[FarmTask]:
    """Farm tasks named by ``--task`` ids.

    An id is ``<unit>@<frames>``: a listed id (``plan``), or any frame expression, so a
    farm that chunks frames itself (Open Job Description ``CHUNK[INT]``) can pass its
    chunk, e.g. ``upper@1-10`` or ``upper@1,3,7-20:2``. The chunk is the unit's selected
    frames within the expression.

    Raises
    ------
    ConfigError
        Malformed id, unknown unit, or an expression that selects none of the unit's frames.
    """
    listed = None
    by_unit = _units(plan)
    out: list[FarmTask] = []
    for tid in ids:
        unit, sep, expr = tid.partition("@")
        if not sep or not unit or not expr:
            raise ConfigError(f"--task: expected UNIT@FRAMES (e.g. {next(iter(by_unit), 'shirt')}@1-10), got {tid!r}")
        if unit not in by_unit:
            raise ConfigError(f"--task {tid}: unknown garment or layer group {unit!r} "
                              f"(known: {', '.join(by_unit) or 'none selected'})")
        if listed is None:
            listed = {ft.id: ft for ft in farm_tasks(plan, chunk_size)}
        if tid in listed:
            out.append(listed[tid])
            continue
        times = _unit_times(plan, unit, by_unit[unit])
        if expr == STATIC:
            chunk = tuple(t for t in times if t is None)
        else:
            try:
                wanted = set(parse_frames(expr.replace("_", ",")) or ())
            except ConfigError as exc:
                raise ConfigError(f"--task {tid}: {exc}") from None
            chunk = tuple(t for t in times if t is not None and float(t).is_integer() and int(t) in wanted)
        if not chunk:
            raise ConfigError(f"--task {tid}: selects none of {unit}'s frames ({format_frames(times) if None not in times else STATIC})")
        out.append(_farm_task(plan, unit, by_unit[unit], chunk, len(times)))
    return out


def parse_shard(text: str) -> tuple[int, int]:
    """``K/N`` (1 <= K <= N) -> (K, N)."""
    k, sep, n = text.partition("/")
    if not sep or not k.strip().isdigit() or not n.strip().isdigit() or not 1 <= int(k) <= int(n):
        raise ConfigError(f"--shard: expected K/N with 1 <= K <= N, got {text!r}")
    return int(k), int(n)


def shard(tasks: list[FarmTask], k: int, n: int) -> list[FarmTask]:
    """Tasks K, K+N, K+2N, ... (1-based): N farm jobs together run every task once."""
    return [t for i, t in enumerate(tasks) if i % n == k - 1]


# -- records ----------------------------------------------------------------------------------

def _read_record(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def chunk_done(plan: Plan, unit: str, target: str, times: tuple, task: Task, label: str | None = None) -> bool:
    """Whether the chunk's record matches its key and its outputs still hash as recorded."""
    if task.error:
        return False
    label = label or chunk_label(times)
    rec = _read_record(record_file(plan, unit, target, label))
    if not rec or rec.get("key") != chunk_key(task, times):
        return False
    outputs = rec.get("outputs", {})
    if set(outputs) != {_rel(plan, chunk_file(plan, g, target, label)) for g in task.garments}:
        return False
    for rel, digest in outputs.items():
        p = plan.out_dir / rel
        if not p.is_file() or sha256_of(p) != digest:
            return False
    return True


def _rel(plan: Plan, p: str | Path) -> str:
    return Path(os.path.relpath(p, plan.out_dir)).as_posix()


def write_record(plan: Plan, ft: FarmTask, target: str, convergence: dict | None = None) -> None:
    """Atomically record a finished chunk (written only by that chunk's task).

    ``convergence`` ({time: record}, the chunk's frames) is stored as its summary.
    """
    task = ft.base[target]
    path = record_file(plan, ft.unit, target, ft.label)
    data = {"version": 1, "unit": ft.unit, "target": target, "key": chunk_key(task, ft.times),
            "times": [None if t is None else float(t) for t in ft.times],
            "outputs": {_rel(plan, p): sha256_of(p) for p in chunk_outputs(plan, ft, target).values()}}
    if convergence is not None:
        data["convergence"] = convergence_summary(convergence)
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    if path.is_file() and path.read_text() == text:
        return
    write_text_atomic(path, text)


def _chunk_rel_outputs(plan: Plan, ft: FarmTask, target: str) -> dict[str, str]:
    return {g: _rel(plan, p) for g, p in chunk_outputs(plan, ft, target).items()}


def _remove_record(plan: Plan, ft: FarmTask, target: str) -> None:
    record_file(plan, ft.unit, target, ft.label).unlink(missing_ok=True)


# -- running ----------------------------------------------------------------------------------

def run_farm_tasks(plan: Plan, tasks: list[FarmTask], *, force: bool = False, progress_mode: str = "auto",
                   workers: int = 1, executor: str = "local", scheduler: str | None = None,
                   threads: int | None = None, log_level: int = logging.INFO, log_json: bool = False) -> RunSummary:
    """Run farm tasks (their targets that are not up to date); write chunk files and records.

    Writes no manifest and no assembly layer (that is :func:`assemble`'s job), so no
    two tasks write the same file. Summary ids are ``<unit>__<target>@<frames>``.
    """
    summary = RunSummary()
    jobs, ids = _pending_chunk_jobs(plan, tasks, force, summary)
    if jobs:
        prepare_output_dir(plan.out_dir)
    progress = Progress(sum(len(j.targets) for _, j in jobs), progress_mode)
    writer = _ChunkWriter(plan, {id(job): ft for ft, job in jobs}, ids, summary, progress)
    # nothing to run: no cluster to reach
    runner = (make_executor(executor, workers=workers, scheduler=scheduler, threads=threads, log_level=log_level,
                            log_json=log_json) if jobs else SerialExecutor())
    try:
        execute_jobs([j for _, j in jobs], writer.finish, progress, runner)
    finally:
        progress.close()
        runner.close()
    return summary


def _pending_chunk_jobs(plan: Plan, tasks: list[FarmTask], force: bool, summary: RunSummary):
    """A job per farm task with targets not up to date (those are recorded in ``summary``).

    Returns ([(FarmTask, JobSpec)], {(unit, chunk label, target): summary id}).
    """
    jobs, ids = [], {}
    for ft in tasks:
        pending = []
        for target in ft.targets:
            tid = ids[(ft.unit, ft.label, target)] = f"{ft.unit}__{target}@{ft.label}"
            if force or not chunk_done(plan, ft.unit, target, ft.times, ft.base[target], ft.label):
                pending.append(target)
                continue
            summary.skipped.append(tid)
            conv = (_read_record(record_file(plan, ft.unit, target, ft.label)) or {}).get("convergence")
            summary.records[tid] = task_record(tid, ft.unit, target, ft.garments, "up-to-date",
                                               frames=(conv or {}).get("frames", 0), convergence=conv,
                                               outputs=_chunk_rel_outputs(plan, ft, target))
            log.info("up to date: %s", tid)
        if not pending:
            continue
        base = ft.base[pending[0]]
        jobs.append((ft, JobSpec(
            unit=ft.unit, garments=[plan.garments[g] for g in base.garments], source=plan.bodies[plan.sources[ft.unit]],
            targets=[plan.bodies[t] for t in pending], outputs={t: chunk_outputs(plan, ft, t) for t in pending},
            frames=plan.frames, solver=_point_cache_solver(plan), units_policy=plan.config.model.units,
            task_format=plan.config.model.output.task_format, times=ft.times, n_times=ft.n_times,
            task_suffix=f"@{ft.label}", progress_scale=ft.n_times / len(ft.times))))
    return jobs, ids


class _ChunkWriter:
    """Writes each finished farm job's chunk files and records, and its tasks in the summary."""

    def __init__(self, plan: Plan, by_job: dict, ids: dict, summary: RunSummary, progress: Progress):
        self.plan, self.by_job, self.ids, self.summary, self.progress = plan, by_job, ids, summary, progress

    def finish(self, result: JobResult, job: JobSpec) -> None:
        plan, ft = self.plan, self.by_job[id(job)]
        record_outcomes(result, job, self.summary, self.progress, task_id=lambda t: self.ids[(ft.unit, ft.label, t)],
                        garments=lambda t: ft.garments, keep=lambda t, conv, stats: write_record(plan, ft, t, conv),
                        drop=lambda t: _remove_record(plan, ft, t), outputs=lambda t: _chunk_rel_outputs(plan, ft, t))


# -- assembling -------------------------------------------------------------------------------

@dataclass
class AssembleSummary:
    assemblies: list[str] = field(default_factory=list)
    missing: dict[str, str] = field(default_factory=dict)  # unit__target -> what is not done
    chunked: list[str] = field(default_factory=list)  # unit__target joined from chunks


def _recorded_chunks(plan: Plan, unit: str, target: str, task: Task) -> list[tuple[tuple, str]]:
    """(times, label) of every valid chunk record of a unit x target."""
    d = plan.out_dir / RECORDS_DIR / unit
    out = []
    for p in sorted(d.glob(f"{target}.*.json")) if d.is_dir() else []:
        rec = _read_record(p)
        if not rec or rec.get("target") != target:
            continue
        times = tuple(rec.get("times") or ())
        label = p.name[len(target) + 1:-len(".json")]
        if times and label == chunk_label(times) and chunk_done(plan, unit, target, times, task, label):
            out.append((times, label))
    return out


def _cover(all_times: list, chunks: list[tuple[tuple, str]]) -> list[tuple[tuple, str]] | None:
    """Disjoint chunks whose frames are exactly ``all_times`` (greedy, largest first), or None."""
    need = list(all_times)
    pos = {t: i for i, t in enumerate(need)}
    chosen, covered = [], set()
    for t in need:
        if t in covered:
            continue
        cands = [c for c in chunks if t in c[0] and all(x in pos and x not in covered for x in c[0])]
        if not cands:
            return None
        best = max(cands, key=lambda c: len(c[0]))
        chosen.append(best)
        covered.update(best[0])
    return sorted(chosen, key=lambda c: pos[c[0][0]])


def assemble(plan: Plan) -> AssembleSummary:
    """Write the assembly layers from finished tasks (farm chunks or plain ``run`` outputs).

    For each garment and target: a plain ``run`` task file that the manifest records as
    up to date is referenced directly; otherwise the target's recorded chunks must
    cover every selected frame, and are joined with value clips. Targets with neither
    get no variant and are listed in :attr:`AssembleSummary.missing`.
    """
    from refit_pipeline.pipeline.runner import write_assemblies

    summary = AssembleSummary()
    done, clips = _finished_tasks(plan, summary)

    def variant_file(garment: str, target: str) -> Path:
        if (garment, target) in clips:
            return chunk_file(plan, garment, target, clips[(garment, target)][0][1])
        return plan.task_file(garment, target)

    def decorate(layer, out: Path, garment: str, root: str, variant_set: str) -> None:
        _author_chunk_clips(plan, layer, out, garment, root, variant_set, clips)

    summary.assemblies = [str(p) for p in write_assemblies(plan, done=done, task_file=variant_file,
                                                           decorate=decorate)]
    return summary


def _finished_tasks(plan: Plan, summary: AssembleSummary) -> tuple[set[str], dict]:
    """The tasks an assembly can show: up to date in the manifest, or covered by recorded
    chunks; the others go to ``summary.missing`` with the frames they lack.

    Returns (task ids, {(garment, target): [(chunk times, chunk label)] covering every frame}).
    """
    clips: dict[tuple[str, str], list[tuple[tuple, str]]] = {}
    done: set[str] = set()
    for unit, tasks in _units(plan).items():
        all_times = None
        for task in tasks:
            if plan.manifest.is_up_to_date(task):
                done.add(task.id)
                continue
            if all_times is None:
                all_times = _unit_times(plan, unit, tasks)
            chunks = _recorded_chunks(plan, unit, task.target, task)
            cover = _cover(all_times, chunks)
            if cover is None:
                have = {t for c, _ in chunks for t in c}
                lacking = [t for t in all_times if t not in have]
                summary.missing[task.id] = ("frames " + (format_frames(lacking) if None not in lacking else STATIC)
                                            if lacking else "chunks overlap; rerun with --force")
                continue
            done.add(task.id)
            summary.chunked.append(task.id)
            for g in task.garments:
                clips[(g, task.target)] = cover
    return done, clips


def _author_chunk_clips(plan: Plan, layer, out: Path, garment: str, root: str, variant_set: str,
                        clips: dict) -> None:
    """Variants of chunked targets: one value clip per chunk file; the reference to the
    first chunk (authored by ``build_assembly_layer``) supplies the default value."""
    from pxr import Sdf, Vt

    from refit_pipeline.usd.layers import asset_path_from

    with Sdf.ChangeBlock():
        prim = layer.GetPrimAtPath(root)
        vset = prim.variantSets[variant_set]
        for target, vspec in vset.variants.items():
            chunks = clips.get((garment, target))
            if not chunks or len(chunks) == 1:
                continue
            first = [c[0][0] for c in chunks]
            last = chunks[-1][0][-1]
            vspec.primSpec.SetInfo("clips", {"default": {
                "assetPaths": Sdf.AssetPathArray([asset_path_from(out, chunk_file(plan, garment, target, lab))
                                                  for _, lab in chunks]),
                "primPath": root,
                "active": Vt.Vec2dArray([(float(t), float(i)) for i, t in enumerate(first)]),
                "times": Vt.Vec2dArray([(float(first[0]), float(first[0])), (float(last), float(last))]),
            }})


def _point_cache_solver(plan) -> dict:
    """The solver options without ``skinning``: farm chunks are stitched as value clips,
    which carry time samples only, so farm tasks write point caches (docs/FARM.md)."""
    if "skinning" not in plan.solver:
        return plan.solver
    if not getattr(plan, "_skinning_logged", False):
        log.info("output.skinning: farm tasks write point caches; skinned output needs `refit-pipeline run`")
        plan._skinning_logged = True
    return {k: v for k, v in plan.solver.items() if k != "skinning"}
