"""Validate one asset in this process and write the results as JSON.

Run as ``python -m refit_pipeline.validate.worker JOB.json OUT.json`` by the runner, one
process per asset: a malformed file that crashes the USD parser kills this process
only, and the runner reports the crash as a failure. Jobs are plain JSON (paths, prim
paths, frames, gates); results are lists of :class:`~.report.CheckResult` dicts plus a
few facts (units, connectivity fingerprints, frames) the runner compares across assets.

Job kinds: ``stage`` (built-in + project validators on one stage), ``fit`` (a garment's
distance to its source body), ``output`` (a refit garment on every target: variants,
frames, finiteness, quality gates and the refit's recorded convergence).
"""

from __future__ import annotations

import json
import os
import sys
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from refit_pipeline.faults import VALIDATE_FAULT_ENV, inject_failure
from refit_pipeline.validate.report import FAIL, PASS, SKIP, WARN, CheckResult
from refit_pipeline.text import frame_label, one_line

# checks the worker runs itself (not single-stage validators)
OPEN = "refitPipeline:OpenStage"
PRIMS = "refitPipeline:Prims"
BODY_DISTANCE = "refitPipeline:DistanceToBody"
VARIANT = "refitPipeline:OutputVariant"
OUTPUT_FRAME = "refitPipeline:OutputFrame"
EDGE_DISTORTION = "refitPipeline:EdgeDistortion"
INSIDE_BODY = "refitPipeline:InsideBody"
TIGHTNESS = "refitPipeline:TightnessDeviation"
CONVERGENCE = "refitPipeline:Convergence"
SKIN_WEIGHTS = "refitPipeline:SkinWeights"
SKIN_AGREEMENT = "refitPipeline:SkinPosedAgreement"
ROM_INSIDE = "refitPipeline:RangeOfMotionInside"
ROM_DEPTH = "refitPipeline:RangeOfMotionDepth"
ROM_STRETCH = "refitPipeline:RangeOfMotionStretch"


def _tc(t: float | None):
    from pxr import Usd

    return Usd.TimeCode.Default() if t is None else Usd.TimeCode(t)


MESSAGE_LIMIT = 400  # characters of a result's message (a USD error can run to pages)


def _one_line(text: object) -> str:
    return one_line(text, MESSAGE_LIMIT)


class _Ctx:
    """Collects results for one job."""

    def __init__(self, subject: str, asset: str):
        self.subject, self.asset = subject, asset
        self.results: list[CheckResult] = []

    def add(self, check: str, status: str, prim: str = "", frame: str = "", message: str = "",
            value: float | None = None, limit: float | None = None, asset: str | None = None) -> None:
        self.results.append(CheckResult(check, status, self.subject, asset or self.asset, prim, frame,
                                        message, None if value is None else float(value),
                                        None if limit is None else float(limit)))


def open_stage(path: str, ctx: _Ctx, session_layer=None):
    """Open a stage read-only (every layer locked); USD diagnostics become results.

    Returns None (and records a failure) when the stage cannot be opened.
    """
    from pxr import Sdf, Tf, Usd

    from refit_pipeline.usd.stage import lock_layers

    if not Path(path).is_file():
        ctx.add(OPEN, FAIL, message=f"file not found: {path}", asset=path)
        return None
    with Tf.DiagnosticTrap() as trap:
        try:
            if session_layer is None:
                stage = Usd.Stage.Open(path, Usd.Stage.LoadAll)
            else:
                root = Sdf.Layer.FindOrOpen(path)
                stage = Usd.Stage.Open(root, session_layer, Usd.Stage.LoadAll) if root else None
        except Tf.ErrorException as exc:
            trap.Clear()
            ctx.add(OPEN, FAIL, message=f"cannot open USD stage: {_one_line(exc)}", asset=path)
            return None
        diags = [("warning", d.commentary) for d in trap.GetWarnings()]
        diags += [("error", d.commentary) for d in trap.GetErrors()]
        trap.Clear()
    if stage is None:
        ctx.add(OPEN, FAIL, message="cannot open USD stage", asset=path)
        return None
    lock_layers(stage)
    if diags:
        for kind, text in diags:
            ctx.add(OPEN, WARN if kind == "warning" else FAIL, message=f"USD {kind}: {_one_line(text)}",
                    asset=path)
    else:
        ctx.add(OPEN, PASS, message="opened", asset=path)
    return stage


def builtin_checks(stage, ctx: _Ctx) -> None:
    """pxr's own validators, once per stage (PASS per validator that finds nothing).

    Their USD diagnostics (e.g. the asset localizer repeating an unresolved reference)
    restate what the errors say, so they are dropped.
    """
    from pxr import Tf, UsdValidation

    from refit_pipeline.validate import usd_validators as uv

    for v in uv.builtin_validators():
        name = v.GetMetadata().name
        with Tf.DiagnosticTrap() as trap:
            try:
                errors = UsdValidation.ValidationContext([v]).Validate(stage)
            except Exception as exc:  # noqa: BLE001 - one broken built-in must not hide the rest
                errors = None
                ctx.add(name, FAIL, message=f"validator raised: {_one_line(exc)}")
            trap.Clear()
        if errors is not None and not _error_results(errors, ctx, "", set()):
            ctx.add(name, PASS)


def output_layer_checks(assembly: str, subject: str) -> list[CheckResult]:
    """pxr's validators on every layer a run wrote for one garment, each opened on its own.

    The assembly layer and every task or chunk file it brings in (through any variant or
    value clip): layers under the assembly's output folder, not the garment asset it
    references (the input checks cover that one). Subjects are ``<subject>.<path in the
    output folder>``, e.g. ``outputs.tshirt.tasks/tshirt/child.usdc``.
    """
    from pxr import UsdUtils

    out_dir = Path(assembly).resolve().parents[1]
    layers, _, _ = UsdUtils.ComputeAllDependencies(assembly)
    paths = sorted({Path(layer.realPath) for layer in layers if layer.realPath})
    results: list[CheckResult] = []
    for p in paths:
        if out_dir not in p.parents:
            continue
        ctx = _Ctx(f"{subject}.{p.relative_to(out_dir).as_posix()}", str(p))
        stage = open_stage(str(p), ctx)
        if stage is not None:
            builtin_checks(stage, ctx)
        results.extend(ctx.results)
    return results


# -- stage ------------------------------------------------------------------------------------

def _target_meshes(stage, job: dict, ctx: _Ctx) -> list:
    """The Mesh prims the job is about: garment prims, the body prim, or every Mesh."""
    from pxr import Usd, UsdGeom

    from refit_pipeline.errors import InputError
    from refit_pipeline.usd.garment import default_prim, garment_mesh_prims
    from refit_pipeline.usd.skel import resolve_body_prim
    from refit_pipeline.usd.stage import get_prim

    role = job.get("role", "stage")
    try:
        if role == "garment":
            _, meshes = garment_mesh_prims(stage, job.get("prims"))
        elif role == "body":
            prim = get_prim(stage, job["prim"]) if job.get("prim") else default_prim(stage)
            meshes = [resolve_body_prim(prim)]
        else:
            meshes = [p for p in Usd.PrimRange(stage.GetPseudoRoot()) if p.IsA(UsdGeom.Mesh)]
    except InputError as exc:
        ctx.add(PRIMS, FAIL, message=_one_line(exc))
        return []
    ctx.add(PRIMS, PASS, message=f"{len(meshes)} meshes")
    return meshes


def _error_results(errors, ctx: _Ctx, frame: str, escalate: set[str], soften: set[str] = frozenset()
                   ) -> dict[tuple[str, str], int]:
    """Record validation errors; returns {(validator, prim): count}.

    Warnings of validators in ``escalate`` fail; errors of those in ``soften`` only warn.
    """
    from pxr import UsdValidation

    seen: dict[tuple[str, str], int] = {}
    for e in errors:
        name = e.GetValidator().GetMetadata().name if e.GetValidator() else e.GetIdentifier()
        kind = e.GetType()
        status = FAIL if kind == UsdValidation.ValidationErrorType.Error else (
            WARN if kind == UsdValidation.ValidationErrorType.Warn else PASS)
        if status == WARN and name in escalate:
            status = FAIL
        elif status == FAIL and name in soften:
            status = WARN
        prims = [str(s.GetPrim().GetPath()) for s in e.GetSites() if s.IsValid() and s.IsPrim()]
        prim = prims[0] if prims else ""
        text = e.GetMessage()
        if frame and text.startswith(f"frame {frame}: "):
            text = text[len(f"frame {frame}: "):]  # the frame is a field of the result
        if not name.endswith(":" + e.GetName()):
            text = f"{e.GetName()}: {text}"
        ctx.add(name, status, prim=prim, frame=frame, message=_one_line(text))
        seen[(name, prim)] = seen.get((name, prim), 0) + 1
    return seen


def stage_job(job: dict) -> tuple[list[CheckResult], dict]:
    """Built-in and project validators on one stage, per frame for the time-dependent ones."""
    from refit_pipeline.usd.stage import stage_units
    from refit_pipeline.validate import usd_validators as uv

    path = job["path"]
    ctx = _Ctx(job["subject"], path)
    info: dict = {"ok": False}
    uv.forget_time_samples()
    stage = open_stage(path, ctx)
    if stage is None:
        return ctx.results, info
    units = stage_units(stage)
    info.update(meters_per_unit=units.meters_per_unit, up_axis=units.up_axis,
                time_codes_per_second=stage.GetTimeCodesPerSecond())
    builtin_checks(stage, ctx)
    meshes = _target_meshes(stage, job, ctx)
    if not meshes:
        return ctx.results, info
    role = job.get("role", "stage")
    # a body is the surface everything binds to: what is a warning on a garment fails here
    escalate = {uv.NONMANIFOLD, uv.DEGENERATE} if role == "body" else set()
    soften = set(job.get("soften", ()))
    existing = _existing_times(meshes, role)
    frames = [float(f) for f in job["frames"]] if job.get("frames") is not None else list(existing) or [None]
    _project_checks(ctx, meshes, frames, escalate, soften)
    info["meshes"] = _mesh_info(meshes)
    # the frames that exist among those checked: what bodies and outputs are checked at
    info["frames"] = [t for t in frames if t is not None and t in set(existing)]
    info["ok"] = not any(r.status == FAIL for r in ctx.results)
    return ctx.results, info


def _existing_times(meshes: list, role: str) -> list[float]:
    """The time samples that pose the meshes: a body's skeleton animation (or points), else
    every mesh's points."""
    from refit_pipeline.usd.mesh import points_time_samples

    if role != "body":
        return sorted({t for m in meshes for t in points_time_samples(m)})
    from refit_pipeline.usd.skel import BodyEvaluator

    try:
        return list(BodyEvaluator(meshes[0]).time_samples())
    except Exception:  # noqa: BLE001 - a broken skel binding: the skel validators report it
        return points_time_samples(meshes[0])


def _project_checks(ctx: _Ctx, meshes: list, frames: list, escalate: set[str], soften: set[str]) -> None:
    """Our validators on the meshes: the static ones once, the time-dependent ones per
    frame; a validator that reports nothing on a mesh passes there."""
    from pxr import Usd, UsdValidation

    from refit_pipeline.validate import usd_validators as uv

    mesh_paths = [str(m.GetPath()) for m in meshes]

    def passes(found, names, frame=""):
        for name in names:
            for p in mesh_paths:
                if (name, p) not in found:
                    ctx.add(name, PASS, prim=p, frame=frame)

    static = UsdValidation.ValidationContext(uv.project_validators(time_dependent=False))
    passes(_error_results(static.Validate(meshes), ctx, "", escalate, soften),
           [n for n, (_, timed) in uv.VALIDATORS.items() if not timed])
    timed = UsdValidation.ValidationContext(uv.project_validators(time_dependent=True))
    timed_names = [n for n, (_, t) in uv.VALIDATORS.items() if t]
    for t in frames:
        when = UsdValidation.ValidationTimeRange(Usd.TimeCode.Default()) if t is None else [Usd.TimeCode(t)]
        passes(_error_results(timed.Validate(meshes, when), ctx, frame_label(t), escalate, soften), timed_names,
               frame_label(t))


def _mesh_info(meshes: list) -> dict:
    """{mesh path: {"fingerprint", "points"}} (fingerprint None and the error when unreadable)."""
    from refit_pipeline.usd.mesh import read_topology

    info = {}
    for m in meshes:
        try:
            topo = read_topology(m)
            info[str(m.GetPath())] = {"fingerprint": topo.fingerprint, "points": topo.num_points}
        except Exception as exc:  # noqa: BLE001 - MeshTopology already reported it
            info[str(m.GetPath())] = {"fingerprint": None, "error": _one_line(exc)}
    return info


class _Proximity:
    """The closest-point index a job moves through a body's poses (:meth:`BodyProximity.follow`)."""

    def __init__(self):
        self.index = None

    def to(self, body):
        from refit_pipeline.geometry.binding import BodyProximity

        self.index = BodyProximity.follow(self.index, body)
        return self.index


# -- fit: garment vertices far from the source body -----------------------------------------------

def _body(ref: dict, units, tcps: float, ctx: _Ctx):
    from refit_pipeline.errors import InputError
    from refit_pipeline.pipeline.execute import open_body
    from refit_pipeline.pipeline.plan import BodyRef

    try:
        return open_body(BodyRef(ref["name"], ref["stage"], ref.get("prim")), units, tcps, "convert")
    except InputError as exc:
        ctx.add(OPEN, FAIL, message=_one_line(exc), asset=ref["stage"])
        return None


def _garment(job: dict, ctx: _Ctx, session_layer=None):
    """(stage, root path, mesh prims, units) of the garment, or None."""
    from refit_pipeline.errors import InputError
    from refit_pipeline.usd.garment import garment_mesh_prims
    from refit_pipeline.usd.stage import stage_units

    stage = open_stage(job["garment"]["stage"], ctx)
    if stage is None:
        return None
    try:
        root, meshes = garment_mesh_prims(stage, job["garment"].get("prims"))
    except InputError as exc:
        ctx.add(PRIMS, FAIL, message=_one_line(exc))
        return None
    return stage, root, meshes, stage_units(stage)


def _world(prim, t):
    from refit_pipeline.usd.mesh import world_points

    return world_points(prim, _tc(t))


def fit_job(job: dict) -> tuple[list[CheckResult], dict]:
    """Garment vertices farther than ``max_distance`` from the source body, per mesh × frame."""
    ctx = _Ctx(job["subject"], job["garment"]["stage"])
    g = _garment(job, ctx)
    if g is None:
        return ctx.results, {}
    stage, _, meshes, units = g
    body = _body(job["source"], units, stage.GetTimeCodesPerSecond(), ctx)
    if body is None:
        return ctx.results, {}
    proximity = _Proximity()
    limit = job.get("max_distance")
    for t in job["frames"] or [None]:
        frame = frame_label(t)
        try:
            bmesh = body.mesh(t)
        except Exception as exc:  # noqa: BLE001 - a body that cannot be evaluated is a finding
            ctx.add(BODY_DISTANCE, FAIL, frame=frame, message=f"source body: {_one_line(exc)}",
                    asset=job["source"]["stage"])
            continue
        prox = proximity.to(bmesh)
        gate = limit if limit is not None else 0.2 * bmesh.bbox_diagonal()
        for m in meshes:
            p = str(m.GetPath())
            try:
                pts = _world(m, t)
            except Exception as exc:  # noqa: BLE001
                ctx.add(BODY_DISTANCE, FAIL, prim=p, frame=frame, message=_one_line(exc))
                continue
            d = prox.query(pts).distance
            far = int((d > gate).sum())
            status = FAIL if far else PASS
            msg = (f"{far} of {len(d)} vertices are more than {gate:.3g} from the source body "
                   f"(farthest {d.max():.3g})" if far else f"farthest vertex {d.max():.3g} from the body")
            ctx.add(BODY_DISTANCE, status, prim=p, frame=frame, message=msg, value=d.max(), limit=gate)
    return ctx.results, {}


# -- outputs: refit garment on every target ------------------------------------------------------

def _recorded_convergence(a_stage, root: str, mesh_paths: list[str]) -> dict[str, dict]:
    """{frame key: convergence record} of the refit the selected variant shows.

    Read from the composed mesh prims' customData (the task file the variant references),
    plus, for farm chunks joined with value clips, from each clip file: clips carry time
    samples only, so the other chunks' customData never composes.
    """
    from pxr import Sdf, Usd

    from refit_pipeline.usd.layers import read_convergence

    records: dict[str, dict] = {}
    for p in mesh_paths:
        prim = a_stage.GetPrimAtPath(p)
        if prim:
            for k, v in read_convergence(prim).items():
                records.setdefault(k, v)
    clips = Usd.ClipsAPI(a_stage.GetPrimAtPath(root)) if a_stage.GetPrimAtPath(root) else None
    sets = sorted(clips.GetClips()) if clips else []  # {clip set name: its metadata}
    for asset in [a for name in sets for a in clips.ComputeClipAssetPaths(name)]:
        layer = Sdf.Layer.FindOrOpen(asset.resolvedPath) if asset.resolvedPath else None
        for p in mesh_paths if layer else []:
            spec = layer.GetPrimAtPath(p)
            if spec:
                for k, v in read_convergence(spec).items():
                    records.setdefault(k, v)
    return records


def _convergence_check(ctx: _Ctx, records: dict[str, dict], root: str, frames: list) -> None:
    """The convergence gate: per frame, the refit's recorded fixed-point residual.

    Not converged warns (fails with ``--strict``); an output without any record (written
    before records existed) is one skip, not a failure.
    """
    from refit_pipeline.usd.layers import frame_key

    if not records:
        ctx.add(CONVERGENCE, SKIP, prim=root, message="no convergence record in the output (written before "
                "refit_pipeline recorded convergence; a re-run records it)")
        return
    for t in frames:
        rec = records.get(frame_key(t))
        if not isinstance(rec, dict) or not isinstance(rec.get("converged"), bool):
            ctx.add(CONVERGENCE, SKIP, prim=root, frame=frame_label(t), message="no convergence record for this frame")
            continue
        ratio = float(rec.get("residual_ratio", 0.0))
        detail = (f"{rec.get('rounds', '?')} rounds, residual {float(rec.get('residual', 0.0)):.3g} = {ratio:.3g}x "
                  f"the tolerance {float(rec.get('tolerance', 0.0)):.3g}, {rec.get('refused_rebindings', 0)} "
                  f"refused rebindings, {rec.get('transport_fallbacks', 0)} transport fallbacks")
        ctx.add(CONVERGENCE, PASS if rec["converged"] else WARN, prim=root, frame=frame_label(t),
                message=("converged: " if rec["converged"] else "not converged: ") + detail, value=ratio, limit=1.0)


@dataclass(frozen=True)
class QualityGate:
    """One quality gate on a refit frame: a figure of :class:`~refit_pipeline.validate.checks.FitQuality`
    (``figure``, also the ``gates`` key of its limit) fails above its limit."""

    name: str
    figure: str
    describe: Callable[[float, float], str]  # (value, limit) -> the result's message

    def check(self, ctx: _Ctx, quality, gates: dict, root: str, frame: str) -> None:
        value, limit = getattr(quality, self.figure), gates[self.figure]
        ctx.add(self.name, FAIL if value > limit else PASS, prim=root, frame=frame,
                message=self.describe(value, limit), value=value, limit=limit)


QUALITY_GATES = (
    QualityGate(EDGE_DISTORTION, "edge_distortion_p95",
                lambda v, lim: f"p95 edge-length distortion {v:.4f} (limit {lim:g})"),
    QualityGate(INSIDE_BODY, "inside_percent",
                lambda v, lim: f"{v:.3f} % of garment vertices inside the target body (limit {lim:g} %)"),
    QualityGate(TIGHTNESS, "tightness_deviation_p95",
                lambda v, lim: f"p95 change of the distance to the body {v:.4g} (limit {lim:g})"),
)


@dataclass
class _SourceFit:
    """The modelled garment on its source body, per frame: what every target's refit is compared with."""

    root: str
    meshes: list  # Usd prims of the garment's meshes
    units: object
    tcps: float
    rest: dict  # time -> (n, 3) world points of all meshes, concatenated
    gap: dict  # time -> (n,) distance to the source body
    topo: dict  # mesh path -> MeshTopology
    mesh_edges: dict  # mesh path -> (e, 2) int edges
    edges: np.ndarray  # (e, 2) int edges of the concatenated meshes

    def __post_init__(self):
        self.paths = [str(m.GetPath()) for m in self.meshes]
        self.offsets = np.cumsum([0] + [self.topo[p].num_points for p in self.paths])

    def rest_points(self, i: int, t) -> np.ndarray:
        """The modelled points of mesh ``i`` at frame ``t``."""
        return self.rest[t][self.offsets[i]:self.offsets[i + 1]]


def output_job(job: dict) -> tuple[list[CheckResult], dict]:
    """Every target's variant and frames present and finite, and the quality gates, per frame."""
    src_ctx = _Ctx(job["subject"] + ".source", job["garment"]["stage"])
    fit = _source_fit(job, src_ctx)
    if fit is None:
        return src_ctx.results, {}
    results = list(src_ctx.results)
    if Path(job["assembly"]).is_file():
        results.extend(output_layer_checks(job["assembly"], job["subject"]))
    proximity = _Proximity()  # one index for every target body's poses
    for target in job["targets"]:
        results.extend(_target_output_checks(job, fit, target, proximity))
    return results, {}


def _source_fit(job: dict, ctx: _Ctx) -> _SourceFit | None:
    """The garment as modelled on its source body at the job's frames, or None (reported in ``ctx``)."""
    from refit_pipeline.errors import InputError
    from refit_pipeline.usd.mesh import read_topology
    from refit_pipeline.validate import checks

    g = _garment(job, ctx)
    if g is None:
        return None
    stage, root, meshes, units = g
    tcps = stage.GetTimeCodesPerSecond()
    source = _body(job["source"], units, tcps, ctx)
    if source is None:
        return None
    rest, gap, proximity = {}, {}, _Proximity()
    try:
        topo = {str(m.GetPath()): read_topology(m) for m in meshes}
        for t in job["frames"] or [None]:
            pts = np.concatenate([_world(m, t) for m in meshes])
            rest[t], gap[t] = pts, proximity.to(source.mesh(t)).query(pts).distance
    except InputError as exc:  # the input checks name the problem; outputs cannot be compared
        ctx.add(PRIMS, FAIL, message=f"cannot read the modelled garment on its source body: {_one_line(exc)}")
        return None
    mesh_edges = {p: checks.unique_edges(t.counts, t.indices) for p, t in topo.items()}
    edges = _joined_edges([str(m.GetPath()) for m in meshes], topo, mesh_edges)
    return _SourceFit(root, meshes, units, tcps, rest, gap, topo, mesh_edges, edges)


def _target_output_checks(job: dict, fit: _SourceFit, target: dict, proximity: _Proximity) -> list:
    """One target's variant: present, its convergence records, its skin, and per frame its
    points (present, finite, refit) and the quality gates."""
    from refit_pipeline.geometry.rays import points_inside
    from refit_pipeline.usd.layers import variant_selection_layer
    from refit_pipeline.validate import checks

    name, root, assembly = target["name"], fit.root, job["assembly"]
    ctx = _Ctx(f"{job['subject']}.{name}", assembly)
    a_stage = open_stage(assembly, ctx, variant_selection_layer(root, job["variant_set"], name))
    if a_stage is None:
        return ctx.results
    vset = a_stage.GetPrimAtPath(root).GetVariantSets().GetVariantSet(job["variant_set"]) \
        if a_stage.GetPrimAtPath(root) else None
    if not vset or name not in vset.GetVariantNames():
        ctx.add(VARIANT, FAIL, prim=root, message=f"no variant {name!r} in variant set {job['variant_set']!r} "
                                                  f"(task file {job['task_files'].get(name, '?')})")
        return ctx.results
    ctx.add(VARIANT, PASS, prim=root, message=f"variant {job['variant_set']}={name}")
    frames = job["frames"] or [None]
    _convergence_check(ctx, _recorded_convergence(a_stage, root, fit.paths), root, frames)
    body = _body(target, fit.units, fit.tcps, ctx)
    if body is not None:
        body.poses = {}  # each pose once: the skin checks, the range of motion and the gates ask for the same
    _skin_checks(ctx, a_stage, root, fit.paths, frames, body, fit.units, job["gates"], fit.topo, fit.mesh_edges)
    for t in frames:
        refit = _output_frame_points(ctx, a_stage, fit, t)
        if refit is None or body is None:
            continue
        tmesh = body.mesh(t)
        q = checks.fit_quality(fit.rest[t], refit, fit.edges, fit.gap[t], proximity.to(tmesh).query(refit).distance,
                               points_inside(tmesh, refit))
        for gate in QUALITY_GATES:
            gate.check(ctx, q, job["gates"], root, frame_label(t))
    return ctx.results


def _output_frame_points(ctx: _Ctx, a_stage, fit: _SourceFit, t) -> np.ndarray | None:
    """The refit's world points of every mesh at frame ``t``, concatenated; None when a mesh
    has no sample there, unreadable or non-finite points, the wrong count, or the unrefit
    garment's points (each an OutputFrame failure)."""
    from refit_pipeline.usd.skinning import posed_points_attr

    frame, parts, ok = frame_label(t), [], True
    for i, p in enumerate(fit.paths):
        prim = a_stage.GetPrimAtPath(p)
        attr = posed_points_attr(prim) if prim else None
        problem, pts = None, None
        if t is not None and attr is not None and not any(np.isclose(attr.GetTimeSamples(), t)):
            problem = "no refit time sample at this frame"
        else:
            try:
                pts = _world_of(prim, attr, t) if prim else None
            except Exception as exc:  # noqa: BLE001 - non-finite or missing points
                problem = _one_line(exc)
        n = fit.topo[p].num_points
        if problem is None and (pts is None or len(pts) != n):
            problem = f"{0 if pts is None else len(pts)} points, the garment has {n}"
        if problem is None and np.allclose(pts, fit.rest_points(i, t)):
            problem = "points equal the unrefit garment (the variant shows no refit)"
        ctx.add(OUTPUT_FRAME, FAIL if problem else PASS, prim=p, frame=frame, message=problem or "")
        ok = ok and problem is None
        parts.append(pts)
    return np.concatenate(parts) if ok else None


def _world_of(prim, attr, t):
    """World points of ``attr`` (points or refit:posedPoints) of a mesh prim at frame ``t``."""
    from refit_pipeline.errors import InputError
    from refit_pipeline.usd.mesh import apply_matrix, local_to_world

    value = attr.Get(_tc(t))
    if value is None:
        raise InputError(f"{prim.GetPath()}: no {attr.GetName()} at frame {frame_label(t)}")
    pts = np.asarray(value, dtype=np.float64)
    if pts.ndim != 2 or not np.isfinite(pts).all():
        raise InputError(f"{prim.GetPath()}: {attr.GetName()} at frame {frame_label(t)} are not finite 3-vectors")
    return apply_matrix(pts, local_to_world(prim, _tc(t)))


def _joined_edges(paths: list[str], topo: dict, mesh_edges: dict) -> np.ndarray:
    """(e, 2) int edges of the meshes ``paths`` concatenated in that order."""
    offsets = np.cumsum([0] + [topo[p].num_points for p in paths])
    return np.concatenate([mesh_edges[p] + off for p, off in zip(paths, offsets[:-1])])


def _skin_checks(ctx: _Ctx, a_stage, root: str, mesh_paths: list[str], frames: list, body, units, gates,
                 topo: dict, mesh_edges: dict) -> None:
    """Skinned refits only (meshes with refit:posedPoints): UsdSkel reads the skin back
    (skinning query valid, joint indices in range, weights finite, >= 0, summing to 1), the
    skinned garment in each pose lands near that pose's refit (% of the body height), and
    it holds up through the character's own animation (:func:`_range_of_motion`)."""
    from refit_pipeline.errors import InputError
    from refit_pipeline.geometry.skinning import posed_agreement
    from refit_pipeline.usd.skinning import POSED_POINTS, skinned_world_points, validate_joint_influences
    from refit_pipeline.validate.motion import animation_times

    skinned = [p for p in mesh_paths if a_stage.GetPrimAtPath(p) and a_stage.GetPrimAtPath(p).GetAttribute(POSED_POINTS)]
    if not skinned:
        return
    timed = [t for t in frames if t is not None]
    # UsdSkel poses each prim once, at the refit frames and at the animation's (range of motion)
    posing = sorted(set(timed) | set(animation_times(body))) if body is not None else timed
    skin_pts, refit_pts = {t: [] for t in posing}, {t: [] for t in timed}
    for p in skinned:
        prim = a_stage.GetPrimAtPath(p)
        problems = validate_joint_influences(prim)
        try:
            evaluated = skinned_world_points(a_stage, p, posing) if not problems else {}
        except InputError as exc:
            problems.append(_one_line(exc))
        if problems:
            ctx.add(SKIN_WEIGHTS, FAIL, prim=p, message="; ".join(problems))
            return
        k = prim.GetAttribute("primvars:skel:jointWeights").GetMetadata("elementSize")
        ctx.add(SKIN_WEIGHTS, PASS, prim=p, message=f"UsdSkel skinning query valid, {k} influences per vertex")
        attr = prim.GetAttribute(POSED_POINTS)
        for t in posing:
            skin_pts[t].append(evaluated[t])
        for t in timed:
            refit_pts[t].append(_world_of(prim, attr, t))
    if body is None:
        return
    skin_pts = {t: np.concatenate(parts) for t, parts in skin_pts.items()}
    up = 2 if units.up_axis == "Z" else 1
    lim = gates["skin_agreement_p95_percent"]
    for t in timed:
        height = float(np.ptp(body.mesh(t).points[:, up]))
        a = posed_agreement(skin_pts[t], np.concatenate(refit_pts[t]), height)
        ctx.add(SKIN_AGREEMENT, FAIL if a["p95_percent"] > lim else PASS, prim=root, frame=frame_label(t),
                message=f"skinned vs per-pose refit: mean {a['mean_percent']:.3f} %, p95 {a['p95_percent']:.3f} % "
                        f"of the body height (limit {lim:g} %)", value=a["p95_percent"], limit=lim)
    _range_of_motion(ctx, a_stage, root, skinned, body, up, gates, _joined_edges(skinned, topo, mesh_edges),
                     skin_pts)


def _range_of_motion(ctx: _Ctx, a_stage, root: str, skinned: list[str], body, up: int, gates, edges: np.ndarray,
                     posed: dict) -> None:
    """The skinned garment posed through the target's own animation (:mod:`.motion`; ``posed``:
    {time: points} UsdSkel already gave), the worst frame of each figure gated: new inside
    vertices, their depth, the edge stretch."""
    from refit_pipeline.validate.motion import range_of_motion

    motion = range_of_motion(a_stage, skinned, body, up, edges, posed)
    if not motion.frames:
        ctx.add(ROM_INSIDE, SKIP, prim=root, message="the target body has no animation to pose the garment through")
        return
    n = f"worst of {len(motion.frames)} animation frames"
    for check, key, gate, text in (
            (ROM_INSIDE, "inside", "rom_inside_percent", "{:.3f} % of garment vertices inside the posed body"),
            (ROM_DEPTH, "depth", "rom_inside_depth_percent", "deepest vertex inside the posed body {:.3f} % of its "
                                                             "height"),
            (ROM_STRETCH, "stretch", "rom_stretch_p95", "p95 edge stretch against the rest shape {:.3f}")):
        worst = motion.worst(key)
        value, lim = getattr(worst, key), gates[gate]
        ctx.add(check, FAIL if value > lim else PASS, prim=root, frame=frame_label(worst.time),
                message=f"{text.format(value)} ({n}; limit {lim:g})", value=value, limit=lim)


JOBS = {"stage": stage_job, "fit": fit_job, "output": output_job}


def run(job: dict) -> dict:
    """Run one job; returns ``{"results": [...], "info": {...}}`` (plain JSON)."""
    from refit_pipeline.validate.usd_validators import register

    register()
    results, info = JOBS[job["kind"]](job)
    return {"results": [asdict(r) for r in results], "info": info}


def _apply_thread_limit() -> None:
    threads = os.environ.get("REFIT_PIPELINE_USD_THREADS")
    if threads:
        from pxr import Work

        Work.SetConcurrencyLimit(int(threads))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m refit_pipeline.validate.worker JOB.json OUT.json", file=sys.stderr)
        return 2
    job = json.loads(Path(args[0]).read_text())
    # test hook: REFIT_PIPELINE_VALIDATE_FAULT=[abort:|hang:]TEXT makes a worker whose job mentions
    # TEXT really crash (SIGSEGV, as a malformed file can in the parser), abort or hang
    inject_failure(VALIDATE_FAULT_ENV, json.dumps(job))
    _apply_thread_limit()
    try:
        out = run(job)
    except Exception as exc:  # noqa: BLE001 - reported as one failure by the runner
        out = {"error": f"{type(exc).__name__}: {_one_line(exc)}", "traceback": traceback.format_exc()}
    from refit_pipeline.files import write_text_atomic

    write_text_atomic(args[1], json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
