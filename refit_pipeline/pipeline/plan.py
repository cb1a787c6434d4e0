"""Expand a config into tasks, and decide which are up to date.

A *task* is one refit unit (a garment, or a layer group of garments refit together)
times one target character. Its id is ``<unit>__<target>``. It writes one task file
per garment: ``<output>/tasks/<garment>/<target>.<ext>``.

A task is up to date when the manifest holds an entry whose key equals the task's
key and every output listed there still exists with the recorded SHA-256. The key
hashes everything that determines the output: the bytes of every layer the garment
and both body stages use, prim paths, the resolved options and frames, and the code
version (package version plus a hash of the engine and USD sources).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from refit_pipeline.errors import ConfigError, Failure, InputError
from refit_pipeline.files import directory_lock, ensure_dir, write_text_atomic
from refit_pipeline.pipeline.frame_ranges import parse_frames

if TYPE_CHECKING:  # annotations only: a one-off refit needs no config schema (pydantic)
    from refit_pipeline.pipeline.config import LoadedConfig

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1


@dataclass(frozen=True)
class GarmentJob:
    """Everything a worker needs to read one garment (plain data, picklable)."""

    name: str
    stage: str
    prims: tuple[str, ...] | None
    tightness_default: float
    tightness_primvar: str | None
    tightness_family: str | None
    tightness_subsets: tuple[tuple[str, float], ...]
    seams: bool | str  # True, False, or "auto" (use UVs where present)
    uv: str


@dataclass(frozen=True)
class BodyRef:
    """A character's body: stage file and prim path (None = defaultPrim)."""

    name: str
    stage: str
    prim: str | None


@dataclass
class Task:
    """One refit unit x one target character."""

    unit: str
    target: str
    garments: list[str]
    outputs: dict[str, str]  # garment name -> absolute output path
    key: str = ""
    selected: bool = True  # False: only planned so assemblies know about it (--target filter)
    error: Failure | None = None  # an input stage could not be read for the key

    @property
    def id(self) -> str:
        return f"{self.unit}__{self.target}"


@dataclass
class Plan:
    """The tasks of a run plus what the runner needs to execute them."""

    @property
    def selected(self) -> list[Task]:
        return [t for t in self.tasks if t.selected]

    config: LoadedConfig
    out_dir: Path
    frames: tuple[int, ...] | None
    tasks: list[Task]  # every task of the selected units; see Task.selected
    garments: dict[str, GarmentJob]
    bodies: dict[str, BodyRef]
    sources: dict[str, str]  # unit -> source character
    solver: dict[str, Any]
    manifest: "Manifest" = field(repr=False, default=None)  # type: ignore[assignment]

    def task_file(self, garment: str, target: str) -> Path:
        ext = self.config.model.output.task_format
        return self.out_dir / "tasks" / garment / f"{target}.{ext}"

    def assembly_file(self, garment: str) -> Path:
        ext = self.config.model.output.assembly_format
        return self.out_dir / "garments" / f"{garment}.{ext}"


# -- hashing -----------------------------------------------------------------------------------

@lru_cache(maxsize=None)
def file_sha256(path: str, mtime_ns: int = 0, size: int = 0) -> str:
    """SHA-256 of a file's bytes (cached per path, mtime and size)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_of(path: str | os.PathLike) -> str:
    st = os.stat(path)
    return file_sha256(str(path), st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=None)
def code_version() -> str:
    """Package version plus a hash of the sources that shape outputs."""
    import refit_pipeline

    root = Path(refit_pipeline.__file__).parent
    h = hashlib.sha256(getattr(refit_pipeline, "__version__", "0").encode())
    for sub in ("geometry", "usd", "pipeline"):
        for f in sorted((root / sub).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def inputs_digest(stage_paths: list[str]) -> str:
    """Hash of the bytes of every layer used by the given stages."""
    # content only, not paths: moving a project does not invalidate its outputs
    digests = sorted(sha256_of(f) for f in {f for s in stage_paths for f in _cached_layer_files(s)})
    return hashlib.sha256("".join(digests).encode()).hexdigest()


@lru_cache(maxsize=None)
def _cached_layer_files(stage_path: str) -> tuple[str, ...]:
    """Real paths of every layer a stage uses (root, sublayers, references, payloads), read by
    the isolated pre-flight (:mod:`.preflight`): a file that crashes the USD parser fails its
    tasks there instead of taking the process down."""
    from refit_pipeline.pipeline import preflight

    return tuple(preflight.layer_files(stage_path))


# -- convergence -------------------------------------------------------------------------------

def convergence_summary(records: dict) -> dict[str, Any]:
    """What happened over a task's frames, from the per-frame convergence records.

    Parameters
    ----------
    records : {time code or None: dict}
        ``RefitResult.convergence()`` per frame (the values written to the task files).

    Returns
    -------
    dict with ``frames`` (number of frames refit), ``not_converged`` (their frame keys,
    ``"1"``, ``"default"``, in time order), ``worst_residual_ratio`` (largest residual /
    tolerance), ``worst_frame`` (its frame key, None without frames), ``refused_rebindings``
    and ``transport_fallbacks`` (totals over the frames). Floats are rounded like the
    task files' records, so the manifest stays byte-identical between re-runs.
    """
    from refit_pipeline.usd.layers import frame_key, rounded_record

    times = sorted(records, key=lambda t: float("-inf") if t is None else t)
    recs = [rounded_record(records[t]) for t in times]
    worst = max(range(len(recs)), key=lambda i: recs[i]["residual_ratio"], default=None)
    return {
        "frames": len(recs),
        "not_converged": [frame_key(t) for t, r in zip(times, recs) if not r["converged"]],
        "worst_residual_ratio": recs[worst]["residual_ratio"] if worst is not None else 0.0,
        "worst_frame": frame_key(times[worst]) if worst is not None else None,
        "refused_rebindings": sum(r["refused_rebindings"] for r in recs),
        "transport_fallbacks": sum(r["transport_fallbacks"] for r in recs),
    }


# -- manifest ----------------------------------------------------------------------------------

class Manifest:
    """``<output>/manifest.json``: per task id, its key, output hashes and convergence summary.

    Written atomically after every finished task, with sorted keys and no timestamps,
    so an unchanged re-run leaves it byte-identical. Several ``run`` processes may share
    one output directory (farm chunks split by ``--garment`` / ``--target``): saving takes
    an exclusive lock on the directory, re-reads the file and merges only this process's
    changes, so no process drops another's entries.
    """

    def __init__(self, path: Path):
        self.path = path
        self.tasks: dict[str, dict[str, Any]] = self._read()
        self._dirty: set[str] = set()

    def _read(self) -> dict[str, dict[str, Any]]:
        if not self.path.is_file():
            return {}
        try:
            data = json.loads(self.path.read_text())
            if isinstance(data, dict) and data.get("version") == MANIFEST_VERSION:
                return dict(data.get("tasks", {}))
        except (OSError, ValueError):
            pass
        return {}  # a damaged or foreign manifest only costs a re-run

    def is_up_to_date(self, task: Task) -> bool:
        entry = self.tasks.get(task.id)
        if task.error or not entry or entry.get("key") != task.key:
            return False
        outputs = entry.get("outputs", {})
        if set(outputs) != {self._rel(p) for p in task.outputs.values()}:
            return False
        for rel, digest in outputs.items():
            p = self.path.parent / rel
            if not p.is_file() or sha256_of(p) != digest:
                return False
        return True

    def record(self, task: Task, convergence: dict | None = None, stats: dict | None = None) -> None:
        """Record a finished task.

        Parameters
        ----------
        convergence : {time: convergence record}, optional
            The task's per-frame records; stored as :func:`convergence_summary`.
        stats : {time: per-frame figures}, optional
            :func:`~refit_pipeline.pipeline.execute.refit_unit`'s figures; their fit quality
            is stored as :func:`~refit_pipeline.pipeline.quality.quality_summary` (not the
            seconds: an unchanged re-run must leave the manifest byte-identical).
        """
        entry = {
            "key": task.key,
            "unit": task.unit,
            "target": task.target,
            "outputs": {self._rel(p): sha256_of(p) for p in task.outputs.values()},
        }
        if convergence is not None:
            entry["convergence"] = convergence_summary(convergence)
        if stats:
            from refit_pipeline.pipeline.quality import quality_summary

            entry["quality"] = quality_summary(stats)
        self.tasks[task.id] = entry
        self._dirty.add(task.id)

    def forget(self, task: Task) -> None:
        self.tasks.pop(task.id, None)
        self._dirty.add(task.id)

    def _rel(self, p: str | Path) -> str:
        return Path(os.path.relpath(p, self.path.parent)).as_posix()

    def text(self) -> str:
        return json.dumps({"version": MANIFEST_VERSION, "tasks": self.tasks}, indent=2, sort_keys=True) + "\n"

    def save(self) -> None:
        """Merge this process's changes into the file on disk, atomically, under a lock.

        Also refreshes :attr:`tasks` with entries other processes recorded. The file is
        not rewritten when its bytes would not change.
        """
        ensure_dir(self.path.parent)
        with directory_lock(self.path.parent):
            merged = self._read()
            for tid in self._dirty:
                if tid in self.tasks:
                    merged[tid] = self.tasks[tid]
                else:
                    merged.pop(tid, None)
            self.tasks = merged
            self._dirty.clear()
            text = self.text()
            if self.path.is_file() and self.path.read_text() == text:
                return
            write_text_atomic(self.path, text)




# -- planning ----------------------------------------------------------------------------------

def _garment_job(cfg: LoadedConfig, name: str) -> GarmentJob:
    g = cfg.model.garments[name]
    prims = g.prims()
    return GarmentJob(
        name=name,
        stage=str(cfg.resolve(g.stage)),
        prims=tuple(prims) if prims else None,
        tightness_default=g.tightness.default,
        tightness_primvar=g.tightness.primvar,
        tightness_family=g.tightness.subset_family,
        tightness_subsets=tuple(sorted(g.tightness.subsets.items())),
        seams=g.seams.enabled,
        uv=g.seams.uv,
    )


def make_plan(cfg: LoadedConfig, *, garments: list[str] | None = None, targets: list[str] | None = None,
              frames: str | None = None, out_dir: str | None = None) -> Plan:
    """Expand ``cfg`` into tasks (with keys), filtered by garment / target names.

    Parameters
    ----------
    garments : names of garments or layer groups to run (a garment selects its whole group).
    targets : names of target characters to run.
    frames : a frame expression overriding the config's ``frames``.

    Raises
    ------
    ConfigError
        Unknown garment or target names, or a bad frame expression.
    """
    model = cfg.model
    try:
        frame_sel = parse_frames(frames if frames is not None else model.frames)
    except ConfigError as exc:
        raise ConfigError(f"--{exc}" if frames is not None else f"{cfg.path}: {exc}") from None
    units = _selected_units(cfg, garments)
    bad = [t for t in targets or () if t not in model.characters]
    if bad:
        raise ConfigError(f"--target: unknown character {bad[0]!r} (known: {', '.join(model.characters)})")
    if out_dir is not None:  # the config's own output.directory was checked when it loaded
        from refit_pipeline.pipeline.config import check_output_names

        check_output_names(cfg, out_dir)
    base_out = cfg.resolve(out_dir if out_dir is not None else model.output.directory)
    bodies = {n: BodyRef(n, str(cfg.resolve(c.stage)), c.prim) for n, c in model.characters.items()}
    plan = Plan(cfg, base_out, frame_sel, [], {}, bodies, {}, _solver_settings(model))
    from refit_pipeline.pipeline import preflight

    # every input stage read once, in one isolated process, before this one opens any
    preflight.check_stages([str(cfg.resolve(g.stage)) for g in model.garments.values()]
                           + [b.stage for b in bodies.values()])
    for unit, members in units:
        _add_unit_tasks(plan, cfg, unit, members, targets)
    _refuse_overwriting_inputs(plan, "output.directory" if out_dir is None else "--output-dir")
    plan.manifest = Manifest(base_out / MANIFEST_NAME)
    return plan


def _selected_units(cfg: LoadedConfig, garments: list[str] | None) -> list[tuple[str, list[str]]]:
    """The config's units (garments and layer groups) that ``garments`` selects (all without
    it); a garment selects its whole group. Unknown names are a ConfigError."""
    units = cfg.units()
    if not garments:
        return units
    known = set(cfg.model.garments) | {u for u, _ in units}
    bad = [g for g in garments if g not in known]
    if bad:
        raise ConfigError(f"--garment: unknown garment or layer group {bad[0]!r} "
                          f"(known: {', '.join(sorted(known))})")
    wanted = set(garments)
    return [(u, m) for u, m in units if u in wanted or wanted & set(m)]


def _solver_settings(model) -> dict:
    """The solver settings every job gets; the skinned output mode and transfer options
    travel with them, so workers see them and task keys include them."""
    solver = model.solver.model_dump()
    if model.output.skinning != "none":
        solver["skinning"] = {"mode": model.output.skinning, **model.output.skin_transfer.model_dump()}
    return solver


def _add_unit_tasks(plan: Plan, cfg: LoadedConfig, unit: str, members: list[str], targets: list[str] | None) -> None:
    """A task per target of the unit, with its key (an unreadable stage fails its tasks, not
    the whole plan). Tasks ``targets`` filters out stay in the plan unselected, so that the
    assembly layers still list their variants when they are done."""
    plan.sources[unit] = cfg.model.garments[members[0]].source
    for m in members:
        plan.garments[m] = _garment_job(cfg, m)
    for target in cfg.targets_of(members[0]):
        task = Task(unit, target, list(members), {m: str(plan.task_file(m, target)) for m in members},
                    selected=not targets or target in targets)
        try:
            task.key = task_key(plan, task)
        except InputError as exc:
            task.error = Failure.of(exc)
        plan.tasks.append(task)


#: Folders of the output directory where the tool writes files whose names it does not
#: know in advance: chunk files and records for whatever label ``run --task`` is given. No
#: input layer may live there. (Assemblies in ``garments/`` have known names: checked one by one.)
OUTPUT_SUBDIRS = ("tasks", "records")


def input_files(plan: Plan) -> set[str]:
    """Real paths of every stage the config names (used by the plan or not) and of their layers.

    The layers are the pre-flight's (:func:`_cached_layer_files`): no stage is read again.
    An unreadable stage contributes its own path only.
    """
    cfg = plan.config
    stages = {str(cfg.resolve(g.stage)) for g in cfg.model.garments.values()} | {b.stage for b in plan.bodies.values()}
    files = {os.path.realpath(s) for s in stages}
    for s in stages:
        try:
            files.update(os.path.realpath(f) for f in _cached_layer_files(s))
        except InputError:
            pass  # an unreadable stage fails its tasks; its own path is still protected
    return files


def _refuse_overwriting_inputs(plan: Plan, out_key: str) -> None:
    """No path the plan can write may be an input layer (sources are never changed).

    Checked: the manifest, every task file (selected or not), every assembly layer, and
    everything under :data:`OUTPUT_SUBDIRS` (chunk files and records of every chunk label).

    Raises
    ------
    ConfigError
        Naming ``out_key`` (``output.directory`` or ``--output-dir``) and the input layer.
    """
    out_dir = Path(os.path.realpath(plan.out_dir))
    owned = [out_dir / d for d in OUTPUT_SUBDIRS]
    outputs = {os.path.realpath(p) for t in plan.tasks for p in t.outputs.values()}
    outputs |= {os.path.realpath(plan.assembly_file(g)) for g in plan.garments}
    outputs.add(os.path.realpath(plan.out_dir / MANIFEST_NAME))
    inputs = sorted(input_files(plan))
    for f in inputs:
        if f in outputs:
            raise ConfigError(f"{plan.config.path}: {out_key}: output file {f} would overwrite an input layer")
    for f in inputs:
        inside = next((d for d in owned if Path(f).is_relative_to(d)), None)
        if inside is not None:
            raise ConfigError(f"{plan.config.path}: {out_key}: input layer {f} lies in the output folder "
                              f"{inside}, whose files this tool writes and replaces; move it or choose another "
                              f"output folder")


def task_key(plan: Plan, task: Task) -> str:
    """Hash of everything that determines a task's output bytes."""
    src = plan.bodies[plan.sources[task.unit]]
    tgt = plan.bodies[task.target]
    garments = [plan.garments[m] for m in task.garments]
    payload = {
        "task": task.id,
        "code": code_version(),
        "inputs": inputs_digest([g.stage for g in garments] + [src.stage, tgt.stage]),
        "garments": [{k: v for k, v in asdict(g).items() if k != "stage"} for g in garments],
        "source_prim": src.prim,
        "target_prim": tgt.prim,
        "frames": list(plan.frames) if plan.frames is not None else "all",
        "solver": plan.solver,
        "units": plan.config.model.units,
        "format": plan.config.model.output.task_format,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
