"""Read what a run wrote: every garment x target x frame, next to the garment as modelled.

For each refit unit of a plan this opens the garment stages once (:class:`UnitData`, as
the runner does), the source and target bodies (:func:`open_body`), and each garment's
assembly layer with the target's ``fit`` variant selected in a session layer, so the
report shows exactly what a user of the assembly sees. Quality numbers come from
:func:`refit_pipeline.validate.checks.fit_quality`, the function ``validate`` gates on.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from refit_pipeline.errors import InputError
from refit_pipeline.pipeline.plan import Plan, Task

log = logging.getLogger(__name__)

__all__ = ["GarmentFrame", "RefitFrame", "UnitRefits", "collect_unit", "unit_tasks"]


@dataclass
class GarmentFrame:
    """One garment on its source body at one frame (what the refit is compared with)."""

    points: np.ndarray        # (n, 3) float garment points, garment scene units
    triangles: np.ndarray     # (t, 3) int
    body_points: np.ndarray   # (b, 3) float source body
    body_triangles: np.ndarray
    gap: np.ndarray           # (n,) distance of each garment vertex to the source body
    binding: object = None    # SurfacePoints: each garment vertex's closest source-body point


@dataclass
class RefitFrame:
    """One garment refit to one target at one frame, or why it is not there."""

    garment: str
    target: str
    frame: float | None
    points: np.ndarray | None = None     # (n, 3) float refit garment; None when missing
    body_points: np.ndarray | None = None
    quality: object = None               # validate.checks.FitQuality
    problem: str = ""                    # why there is no refit to show
    skinned: np.ndarray | None = None    # (n, 3) skinned refits: the rest shape skinned by UsdSkel at this frame


@dataclass
class UnitRefits:
    """Everything the report needs about one refit unit (a garment or a layer group)."""

    unit: str
    source: str
    garments: list[str]
    times: list[float | None]
    sources: dict[tuple[str, float | None], GarmentFrame] = field(default_factory=dict)
    refits: list[RefitFrame] = field(default_factory=list)
    body_triangles: np.ndarray | None = None
    tcps: float = 24.0  # the garment stages' time codes per second
    motion: dict = field(default_factory=dict)  # (garment, target) -> validate.motion.RangeOfMotion (skinned refits)


def unit_tasks(plan: Plan) -> dict[str, list[Task]]:
    """Selected tasks grouped by unit, in plan order."""
    out: dict[str, list[Task]] = {}
    for t in plan.tasks:
        if t.selected:
            out.setdefault(t.unit, []).append(t)
    return out


def _read_variant_points(assembly: Path, root: str, variant_set: str, variant: str, prims: list[str],
                         times: list[float | None]) -> tuple[dict, str]:
    """{time: ((n, 3) points, (n, 3) UsdSkel-skinned points or None)} of the garment prims with
    ``variant`` selected, or ({}, problem)."""
    from pxr import Usd

    from refit_pipeline.usd.layers import variant_selection_layer
    from refit_pipeline.usd.skinning import posed_points_attr
    from refit_pipeline.usd.stage import open_stage

    if not assembly.is_file():
        return {}, f"no assembly layer {assembly.name} (not refit yet)"
    stage = open_stage(assembly, variant_selection_layer(root, variant_set, variant))
    root_prim = stage.GetPrimAtPath(root)
    vset = root_prim.GetVariantSets().GetVariantSet(variant_set) if root_prim else None
    if not vset or variant not in vset.GetVariantNames():
        return {}, f"no variant {variant_set}={variant} in {assembly.name} (not refit yet)"
    found = [stage.GetPrimAtPath(p) for p in prims]
    skinned = _skinned(stage, prims, found, times)
    for p, prim in zip(prims, found):
        if not prim:
            return {}, f"{assembly.name}: no prim {p}"
        # a skinned refit keeps its per-pose points in refit:posedPoints (points = rest shape)
        samples = posed_points_attr(prim).GetTimeSamples()
        missing = [t for t in times if t is not None and not np.isclose(samples, t).any()]
        if missing:
            return {}, f"{assembly.name}: {p} has no refit sample at frame {missing[0]:g}"
    posed = {t: np.concatenate([_posed_world(prim, Usd.TimeCode.Default() if t is None else Usd.TimeCode(t))
                                for prim in found]) for t in times}
    return {t: (pts, skinned.get(t)) for t, pts in posed.items()}, ""


def _motion(assembly: Path, data, garment: str, variant_set: str, variant: str, info, body, posed: dict):
    """The skinned refit posed through the target's animation (:mod:`refit_pipeline.validate.motion`;
    ``posed``: {time: points} UsdSkel gave at the refit frames), or None when UsdSkel cannot pose
    it (validate reports why)."""
    from refit_pipeline.usd.layers import variant_selection_layer
    from refit_pipeline.usd.stage import open_stage
    from refit_pipeline.validate.motion import range_of_motion

    stage = open_stage(assembly, variant_selection_layer(data.roots[garment], variant_set, variant))
    try:
        return range_of_motion(stage, info[0], body, 2 if data.units.up_axis == "Z" else 1, info[2], posed)
    except InputError as exc:
        log.warning("report: %s on %s: %s", garment, variant, exc)
        return None


def _skinned(stage, prims: list[str], found: list, times: list) -> dict:
    """{time: (n, 3) UsdSkel-skinned points} when every prim is a skinned refit, else {}."""
    from refit_pipeline.usd.skinning import POSED_POINTS, skinned_world_points

    timed = [t for t in times if t is not None]
    if not timed or not all(prim and prim.GetAttribute(POSED_POINTS) for prim in found):
        return {}
    try:
        per_prim = [skinned_world_points(stage, p, timed) for p in prims]
    except InputError as exc:  # validate reports it (SkinWeights); the report shows the refit
        log.warning("report: %s", exc)
        return {}
    return {t: np.concatenate([pp[t] for pp in per_prim]) for t in timed}


def _posed_world(prim, tc) -> np.ndarray:
    from refit_pipeline.usd.mesh import apply_matrix, local_to_world, world_points
    from refit_pipeline.usd.skinning import posed_points_attr

    attr = posed_points_attr(prim)
    if attr.GetName() == "points":
        return world_points(prim, tc)
    return apply_matrix(np.asarray(attr.Get(tc), dtype=np.float64), local_to_world(prim, tc))


def collect_unit(plan: Plan, unit: str, tasks: list[Task]) -> UnitRefits:
    """Source fits and refit outputs (with their quality) of one unit's selected tasks.

    Raises
    ------
    InputError
        A garment or body stage of the config cannot be read (the message names it).
    """
    from refit_pipeline.geometry.binding import BodyProximity
    from refit_pipeline.geometry.rays import points_inside
    from refit_pipeline.pipeline.execute import UnitData, open_body
    from refit_pipeline.render import triangulate
    from refit_pipeline.validate.checks import fit_quality, unique_edges

    names = tasks[0].garments
    model = plan.config.model
    data = UnitData([plan.garments[g] for g in names], plan.frames)
    policy = model.units
    source = open_body(plan.bodies[plan.sources[unit]], data.units, data.tcps, policy)
    result = UnitRefits(unit, plan.sources[unit], list(names), list(data.times),
                        body_triangles=source.base_mesh.triangles, tcps=data.tcps)
    # per garment: prim paths, triangles, edges; the source fit per frame
    info = {}
    for g in names:
        pieces = data.pieces[g]
        offsets = np.cumsum([0] + [p.topology.num_points for p in pieces])
        tris = np.concatenate([triangulate(p.topology.counts, p.topology.indices) + o
                               for p, o in zip(pieces, offsets[:-1])])
        edges = np.concatenate([unique_edges(p.topology.counts, p.topology.indices) + o
                                for p, o in zip(pieces, offsets[:-1])])
        info[g] = ([p.path for p in pieces], tris, edges)
    prox = None
    for t in data.times:
        body = source.mesh(t)
        prox = BodyProximity.follow(prox, body)  # same connectivity every frame: refit the BVH, keep the index
        for g in names:
            pts = np.concatenate([p.world_points(data.usd_time(t)) for p in data.pieces[g]])
            bound = prox.query(pts)
            result.sources[(g, t)] = GarmentFrame(pts, info[g][1], body.points, body.triangles, bound.distance,
                                                  bound)
    variant_set = model.output.variant_set
    for task in tasks:
        try:
            target = open_body(plan.bodies[task.target], data.units, data.tcps, policy)
            target.poses = {}  # each pose once: the refit frames, the range of motion, the worst frame's scene
        except InputError as exc:
            for g in names:
                result.refits += [RefitFrame(g, task.target, t, problem=str(exc)) for t in data.times]
            continue
        read = {g: _read_variant_points(plan.assembly_file(g), data.roots[g], variant_set, task.target,
                                        info[g][0], data.times) for g in names}
        for g in names:
            frames, problem = read[g]
            posed = {t: skinned for t, (_, skinned) in frames.items() if skinned is not None}
            if not problem and posed:
                result.motion[(g, task.target)] = _motion(plan.assembly_file(g), data, g, variant_set, task.target,
                                                          info[g], target, posed)
        tprox = None
        for t in data.times:
            body = target.mesh(t)
            tprox = BodyProximity.follow(tprox, body)
            for g in names:
                frames, problem = read[g]
                if problem:
                    result.refits.append(RefitFrame(g, task.target, t, problem=problem))
                    continue
                (pts, skinned), src = frames[t], result.sources[(g, t)]
                if len(pts) != len(src.points):
                    result.refits.append(RefitFrame(g, task.target, t, problem=(
                        f"{len(pts)} refit points, the garment has {len(src.points)}")))
                    continue
                q = fit_quality(src.points, pts, info[g][2], src.gap, tprox.query(pts).distance,
                                points_inside(body, pts))
                result.refits.append(RefitFrame(g, task.target, t, pts, body.points, q, skinned=skinned))
    return result
