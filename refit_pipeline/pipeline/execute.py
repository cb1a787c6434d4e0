"""Worker side: refit one unit (garment or layer group) to a list of targets.

Runs in the main process (``--workers 1``) or in a worker process. Takes and returns
plain picklable data (paths, names, numpy arrays): USD stages cannot be pickled.

Each garment pose (frame) is prepared once (binding, stencils, factorisation: the
engine's :class:`~refit_pipeline.GarmentRefitter`) and reused for every target.
"""

from __future__ import annotations

import logging
import os
import threading
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from refit_pipeline.errors import ConfigError, ConnectivityMismatchError, Failure, InputError, OutputError
from refit_pipeline.faults import JOB_FAULT_ENV, inject_failure
from refit_pipeline.pipeline.frame_ranges import format_frames, select_times
from refit_pipeline.pipeline.plan import BodyRef, GarmentJob
from refit_pipeline.pipeline.quality import edge_distortion_p95
from refit_pipeline.text import frame_label, one_line

log = logging.getLogger(__name__)

#: one job's threads read USD (bodies posed by UsdSkel, garment points and transforms) one at a
#: time; the numeric work between the reads is what runs side by side
_USD_READS = threading.RLock()

ProgressFn = Callable[[str, float], None]  # (task id, fraction of that task done)


@dataclass
class JobSpec:
    """One unit and the targets to refit it to (picklable)."""

    unit: str
    garments: list[GarmentJob]
    source: BodyRef
    targets: list[BodyRef]
    outputs: dict[str, dict[str, str]]  # target -> garment -> output file
    frames: tuple[int, ...] | None
    solver: dict
    units_policy: str = "convert"
    task_format: str = "usdc"
    times: tuple[float | None, ...] | None = None  # this chunk's time codes; None = every selected frame
    n_times: int | None = None  # number of the unit's selected time codes (progress share of a chunk)
    task_suffix: str = ""  # progress ids are <unit>__<target><suffix> (farm chunks: "@<frames>")
    progress_scale: float = 1.0  # progress deltas are multiplied by this (a farm chunk is a whole task)


@dataclass
class JobResult:
    """What a job computed; the main process merges chunks and writes the files.

    ``samples[target][garment][prim path][time]`` is a (n, 3) float32 array of local points.
    ``convergence[target][time]`` is the engine's ``RefitResult.convergence()`` dict of the
    unit's refit to that target at that frame (one record for all of the unit's garments).
    ``stats[target][time]`` is :func:`refit_unit`'s per-frame figures (seconds, edge distortion).
    """

    unit: str
    samples: dict = field(default_factory=dict)
    convergence: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    failed: dict[str, Failure] = field(default_factory=dict)  # target -> why it failed
    meta: object = None  # LayerMetadata of the whole unit (identical for every chunk)
    skins: dict = field(default_factory=dict)  # target -> garment -> {prim path: usd.skinning.GarmentSkin}
    frames: int = 0
    seconds: float = 0.0


@dataclass
class _Body:
    ref: BodyRef
    evaluator: object
    fingerprint: str
    matrix: np.ndarray  # (3, 3) body units -> garment units
    time_scale: float  # body time code = garment time code * time_scale
    base_mesh: object = None  # engine Mesh with the body's connectivity; points replaced per frame
    stage: object = None  # keeps the stage (and its locked layers) alive
    poses: dict | None = None  # time -> Mesh, when the caller keeps every pose it asks for (validate, report)

    def mesh(self, time: float | None):
        """The body at garment time ``time``; None (a static garment): a skinned body's bind
        pose, the pose a garment with no time samples is modelled on, else its earliest points."""
        from pxr import Usd

        from refit_pipeline.usd.stage import usd_read_errors

        if self.poses is not None and time in self.poses:
            return self.poses[time]
        with _USD_READS, usd_read_errors(self.ref.stage):
            if time is None:
                pts = self.evaluator.bind_points() @ self.matrix
            else:
                pts = self.evaluator.points(Usd.TimeCode(time * self.time_scale)) @ self.matrix
        mesh = self.base_mesh.with_points(pts)
        if self.poses is not None:
            self.poses[time] = mesh
        return mesh


class UnitData:
    """A unit's garments opened and read once: pieces, frames, layer metadata."""

    def __init__(self, garments: list[GarmentJob], frames: tuple[int, ...] | None,
                 times: tuple[float | None, ...] | None = None):
        from refit_pipeline.usd.stage import open_stage

        self.stages = {}
        self.pieces: dict[str, list] = {}  # garment name -> [usd.garment.GarmentPiece]
        self.roots: dict[str, str] = {}
        self.files: dict[str, str] = {}  # garment name -> stage file, for read errors
        for g in garments:
            self.stages[g.name] = open_stage(g.stage)
            self.files[g.name] = g.stage
            self.roots[g.name], self.pieces[g.name] = _garment_pieces(self.stages[g.name], g)
        first = garments[0]
        stage0 = self.stages[first.name]
        self.units = _shared_units(garments, self.stages)
        all_times = sorted({t for ps in self.pieces.values() for p in ps for t in p.times})
        # the garment's first pose, whatever the frames selected or the chunk: where
        # solver.binding first_pose binds every pose
        self.first_time: float | None = all_times[0] if all_times else None
        _warn_held_samples(first.name, self.flat_pieces())
        self.tcps = stage0.GetTimeCodesPerSecond()
        self.all_times = _selected_times(first, all_times, frames)  # every selected frame; metadata describes them all
        self.meta = _layer_metadata(stage0, self.units, self.all_times)
        wanted = set(self.all_times if times is None else times)  # a chunk of the frames (parallel runs)
        self.times = [t for t in self.all_times if t in wanted]

    @property
    def owners(self) -> list[tuple[str, object]]:
        """(garment name, GarmentPiece) of every piece, in the unit's order."""
        return [(g, p) for g, ps in self.pieces.items() for p in ps]

    def flat_pieces(self):
        return [p for _, p in self.owners]

    @staticmethod
    def usd_time(t: float | None):
        """Garment time code (None = the default value of a static garment)."""
        from pxr import Usd

        return Usd.TimeCode.Default() if t is None else Usd.TimeCode(t)


def _garment_pieces(stage, g: GarmentJob):
    """(root path, [GarmentPiece]) of garment ``g`` in its opened ``stage``."""
    from refit_pipeline.usd.garment import GarmentPiece, garment_mesh_prims
    from refit_pipeline.usd.stage import usd_read_errors

    root, prims = garment_mesh_prims(stage, g.prims)
    subsets = dict(g.tightness_subsets)
    with usd_read_errors(g.stage):
        pieces = [GarmentPiece(p, seams=g.seams, uv_name=g.uv, tightness_default=g.tightness_default,
                               tightness_primvar=g.tightness_primvar, tightness_family=g.tightness_family,
                               tightness_subsets=subsets) for p in prims]
    missing = set(subsets) - set().union(*(p.matched_subsets for p in pieces))
    if missing:
        raise InputError(f"{g.stage}: garment {g.name!r}: no GeomSubset named "
                         f"{', '.join(sorted(missing))} (tightness.subsets)")
    return root, pieces


def _shared_units(garments: list[GarmentJob], stages: dict):
    """The units of a unit's garments, which a layer group's members must share."""
    from refit_pipeline.usd.stage import stage_units

    first = garments[0]
    units = stage_units(stages[first.name])
    for g in garments[1:]:
        u = stage_units(stages[g.name])
        if u != units:
            raise InputError(f"{g.stage}: units/up axis ({u.meters_per_unit}, {u.up_axis}) differ from "
                             f"layer-group partner {first.stage} ({units.meters_per_unit}, {units.up_axis})")
    return units


def _warn_held_samples(name: str, pieces: list) -> None:
    """One warning when animated pieces have different time samples: a piece without a
    sample at some frame holds its nearest pose there."""
    animated = [p for p in pieces if p.times]
    if any(p.times != animated[0].times for p in animated[1:]):
        log.warning("%s: garment pieces have different time samples (%s); frames use held values",
                    name, "; ".join(f"{p.path}: {format_frames(p.times)}" for p in animated))


def _selected_times(first: GarmentJob, all_times: list[float], frames: tuple[int, ...] | None) -> list[float | None]:
    """The garment's time codes among ``frames`` ([None]: a static garment, one pose at the
    default value); frames the garment lacks are skipped with a warning, none at all is an error."""
    if not all_times:
        return [None]
    times = select_times(all_times, frames)
    if not times:
        raise InputError(f"{first.stage}: none of the selected frames {format_frames(frames)} "
                         f"exist in the garment (it has {format_frames(all_times)})")
    absent = sorted(set(frames) - {int(t) for t in times}) if frames is not None else []
    if absent:
        log.warning("%s: frames %s are not in the garment; skipped", first.name, format_frames(absent))
    return times


def _layer_metadata(stage, units, times: list[float | None]):
    """The output layers' metadata: the garment's units and time codes, the selected range."""
    from refit_pipeline.usd.layers import LayerMetadata

    timed = [t for t in times if t is not None]
    return LayerMetadata(
        meters_per_unit=units.meters_per_unit, up_axis=units.up_axis,
        time_codes_per_second=stage.GetTimeCodesPerSecond(), frames_per_second=stage.GetFramesPerSecond(),
        start_time_code=min(timed) if timed else None, end_time_code=max(timed) if timed else None)


def open_body(ref: BodyRef, garment_units, garment_tcps: float, policy: str) -> _Body:
    """Open a character stage, find its body mesh and the conversions into garment space."""
    from refit_pipeline import Mesh
    from refit_pipeline.usd.garment import default_prim
    from refit_pipeline.usd.mesh import read_topology
    from refit_pipeline.usd.skel import BodyEvaluator, resolve_body_prim
    from refit_pipeline.usd.stage import (conversion_matrix, get_prim, open_stage, stage_units, units_differ,
                                          usd_read_errors)

    stage = open_stage(ref.stage)
    prim = resolve_body_prim(get_prim(stage, ref.prim) if ref.prim else default_prim(stage))
    with usd_read_errors(ref.stage):
        topo = read_topology(prim)
    units = stage_units(stage)
    if units_differ(units, garment_units):
        msg = (f"{ref.stage}: character {ref.name!r} is in metersPerUnit={units.meters_per_unit:g}, "
               f"upAxis={units.up_axis}; the garment is in metersPerUnit={garment_units.meters_per_unit:g}, "
               f"upAxis={garment_units.up_axis}")
        if policy == "error":
            raise InputError(msg + " (units: error)")
        log.info("%s; converting the body", msg)
    tcps = stage.GetTimeCodesPerSecond()
    body = _Body(ref, BodyEvaluator(prim), topo.fingerprint, conversion_matrix(units, garment_units),
                 tcps / garment_tcps)
    body.base_mesh = Mesh(np.zeros((topo.num_points, 3)), topo.counts, topo.indices, name=f"{ref.stage}:{prim.GetPath()}")
    body.stage = stage
    return body


@dataclass
class TargetOutcome:
    """A unit's refit to one target over a job's frames.

    ``samples[garment][prim path][time]`` is a (n, 3) float32 array of local points (time
    None: a static garment's default value, or the default readers get the first frame's
    refit at). ``convergence[time]`` is the engine's ``RefitResult.convergence()`` record of
    the unit's refit at that frame; ``stats[time]`` holds ``seconds`` (the refit to this
    target; the frame's preparation is shared and not counted) and ``edge_distortion_p95``
    per garment (:func:`~refit_pipeline.pipeline.quality.edge_distortion_p95`, the figure
    ``validate`` gates). ``skins[garment][prim path]`` is the garment's
    :class:`~refit_pipeline.usd.skinning.GarmentSkin` on this target, for the job holding its
    rest frame when the output is skinned.
    """

    samples: dict
    convergence: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    skins: dict = field(default_factory=dict)


@dataclass
class UnitOutcome:
    """:func:`refit_unit`'s result: an outcome per target that refit, a failure per target that did not."""

    targets: dict[str, TargetOutcome]
    failed: dict[str, Failure]


def engine_options(solver: dict, seams: bool):
    """The engine's :class:`~refit_pipeline.RefitOptions` from a job's ``solver`` settings;
    a key that is unset (None) or not an engine option keeps the engine's default."""
    from refit_pipeline import RefitOptions
    from refit_pipeline.pipeline.solver_defaults import options_from

    return options_from(RefitOptions, solver, seams=seams)


def refit_unit(data: UnitData, source: BodyRef, targets: list[BodyRef], solver: dict, policy: str,
               progress: Callable[[str, float], None] | None = None, unit: str | None = None) -> UnitOutcome:
    """Refit every garment piece of ``data`` to every target, frame by frame.

    Each frame is prepared once (:class:`~refit_pipeline.GarmentRefitter`) and refit to every
    target still standing. ``progress(target, delta)`` is called after each frame of each
    target with the fraction of that target's task it completed (1 / number of the unit's
    frames). In mode ``"full"`` every refit that did not converge is logged as a warning
    naming ``unit`` (default: the garment names joined by ``+``), the target and the frame.
    With ``solver["skinning"]`` set, the job holding a target's rest frame
    (:mod:`refit_pipeline.pipeline.skinning`) also fills that target's ``skins``.
    """
    from refit_pipeline import GarmentRefitter

    opts = engine_options(solver, seams=any(p.uv is not None for p in data.flat_pieces()))
    unit_name = unit or "+".join(data.pieces)
    src = open_body(source, data.units, data.tcps, policy)
    bodies, failed, rest_frames = _open_targets(data, src, targets, solver, policy, unit_name)
    _refuse_unsampled(data, src, bodies, failed, solver.get("binding", "per_pose") == "first_pose")
    outcomes = {name: _empty_outcome(data) for name in bodies}
    frames = _GarmentFrames(data)
    binding = _first_pose_binding(data, src, frames, solver) if bodies else None
    pieces = data.flat_pieces()

    def prepare(t) -> tuple[list, GarmentRefitter]:
        """Frame ``t``'s garment meshes, and the pose prepared (bound, assembled, factored) for every target."""
        meshes = frames.meshes(t)
        return meshes, GarmentRefitter(
            meshes if len(meshes) > 1 else meshes[0], src.mesh(t), opts, binding=binding,
            tightness=[p.tightness for p in pieces] if len(pieces) > 1 else pieces[0].tightness)

    def refit_frame(t, prepared: tuple[list, GarmentRefitter], names: list[str], side_by_side: int) -> dict:
        """Refit frame ``t`` (``prepare(t)``) to ``names``: {name: TargetOutcome of this frame,
        or the InputError that target raised}."""
        meshes, refitter = prepared
        done: dict = {name: _empty_outcome(data) for name in names}

        def refit_to(name: str) -> None:
            _refit_frame(data, refitter, meshes, t, bodies[name], rest_frames.get(name), solver, done[name])

        for name, exc in _each_target(refit_to, names, side_by_side):
            if exc is not None:
                done[name] = exc
        return done

    for t, done in _each_frame(prepare, refit_frame, data.times, lambda: [n for n in bodies if n not in failed]):
        for name, got in done.items():
            if name in failed:  # failed at an earlier frame (refit beside it, its later frames are dropped)
                continue
            if isinstance(got, InputError):
                failed[name] = Failure.of(got, f"frame {frame_label(t)}: {got}")
                del outcomes[name]
                continue
            _merge_frame(outcomes[name], got)
            _warn_unconverged(got.convergence[t], solver["mode"], unit_name, name, t)
            if progress:
                progress(name, 1.0 / len(data.all_times))
    return UnitOutcome(outcomes, failed)


def _empty_outcome(data: UnitData) -> TargetOutcome:
    return TargetOutcome({g: {p.path: {} for p in ps} for g, ps in data.pieces.items()})


def _merge_frame(into: TargetOutcome, frame: TargetOutcome) -> None:
    """Add one frame's outcome (:func:`_refit_frame`'s) to a target's."""
    for g, prims in frame.samples.items():
        for prim, times in prims.items():
            into.samples[g][prim].update(times)
    into.convergence.update(frame.convergence)
    into.stats.update(frame.stats)
    if frame.skins:
        into.skins = frame.skins


def _each_frame(prepare: Callable, refit_frame: Callable, times: list, alive: Callable[[], list[str]]):
    """Yield (t, ``refit_frame(t, prepare(t), names, side_by_side)``) in ``times``' order.

    With a thread budget of 2 or more, the targets of each frame refit side by side
    (:func:`_each_target`) when they divide evenly among the threads: they share the
    prepared frame's factor, which measured faster than two frames' factors at once. The
    next frame is then prepared beside them (:func:`_frames_prepared_ahead`). Otherwise, with
    as many frames as threads, that many frames are prepared and refit at once, each to its
    targets one after the other. One frame at a time, each frame refits only the targets
    still standing (``alive()``); frames side by side all get the targets standing at the
    start, and the caller drops a target's frames after its first failure.
    """
    from refit_pipeline.geometry.concurrency import thread_budget

    budget = thread_budget()
    targets = len(alive())
    if budget < 2 or len(times) < 2:
        for t in times:
            yield t, refit_frame(t, prepare(t), alive(), budget)
        return
    if targets >= budget and targets % budget == 0:
        yield from _frames_prepared_ahead(prepare, refit_frame, times, alive, budget)
        return
    from concurrent.futures import ThreadPoolExecutor

    names = alive()
    # an error or Ctrl-C while waiting cancels the frames not started yet (Executor.map's iterator)
    with ThreadPoolExecutor(min(budget, len(times)), thread_name_prefix="refit-frame") as pool:
        yield from zip(times, pool.map(lambda t: refit_frame(t, prepare(t), names, 1), times))


def _frames_prepared_ahead(prepare, refit_frame, times, alive, budget: int):
    """:func:`_each_frame` one frame at a time, frame t + 1 prepared in a thread while t refits
    (a preparation keeps one core busy most of the time: the other is the refits'). Never more
    than one preparation ahead, none left running when the frames stop, and a preparation's
    error raised at its frame's turn."""
    from refit_pipeline.geometry.concurrency import in_thread

    prepared, ahead = prepare(times[0]), None
    try:
        for i, t in enumerate(times):
            if i + 1 < len(times):
                ahead = in_thread(lambda nxt=times[i + 1]: prepare(nxt), "refit-prepare")
            done = refit_frame(t, prepared, alive(), budget)
            prepared = None  # frame t's factors are not kept while frame t + 1 refits
            yield t, done
            if ahead is not None:
                prepared, ahead = ahead.result(), None
    finally:
        if ahead is not None:  # an error, or a consumer that stopped early: let it finish, drop it
            try:
                ahead.result()
            except BaseException:  # noqa: BLE001 - its frame is not refit, so its error is moot
                pass


def _each_target(refit_to: Callable[[str], None], names: list[str], side_by_side: int):
    """Run ``refit_to(name)`` for every target, up to ``side_by_side`` at once (the refits of
    one prepared frame share nothing they write; a layered garment's refit keeps one core
    busy only about half the time), and yield (name, the InputError it raised or None) in
    ``names``' order, so logs, progress and outputs do not depend on which finished first.
    Any other exception is raised here."""

    def attempt(name: str):
        try:
            refit_to(name)
        except InputError as exc:
            return exc
        return None

    n = min(side_by_side, len(names))
    if n <= 1:
        for name in names:
            yield name, attempt(name)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n, thread_name_prefix="refit-target") as pool:
        for name, error in zip(names, pool.map(attempt, names)):
            yield name, error


def _open_targets(data: UnitData, src: _Body, targets: list[BodyRef], solver: dict, policy: str, unit: str):
    """The targets' bodies that open and share the source's connectivity.

    Returns ({target: _Body}, {target: Failure} of the others, {target: (SkinnedBody, rest
    frame)} of those whose output is skinned).
    """
    bodies: dict[str, _Body] = {}
    failed: dict[str, Failure] = {}
    rest_frames: dict[str, tuple] = {}
    skinning = _skinning_wanted(data, solver, unit)
    for t in targets:
        try:
            b = open_body(t, data.units, data.tcps, policy)
            chosen = skinning(b) if skinning else None
        except InputError as exc:
            failed[t.name] = Failure.of(exc)
            continue
        if b.fingerprint != src.fingerprint:
            failed[t.name] = Failure.of(ConnectivityMismatchError(
                f"{t.stage}: body of {t.name!r} does not share connectivity with source {src.ref.name!r} "
                f"({b.fingerprint} vs {src.fingerprint})"))
            continue
        bodies[t.name] = b
        if chosen is not None:
            rest_frames[t.name] = chosen
    return bodies, failed, rest_frames


def _refuse_unsampled(data: UnitData, src: _Body, bodies: dict[str, _Body], failed: dict[str, Failure],
                      first_pose: bool) -> None:
    """Fail the targets (all of them, for the source) whose animated body has no time sample
    at one of this job's garment frames: USD would hold or interpolate a pose the garment was
    never in, silently. With ``first_pose`` binding the source also needs the first pose."""
    timed = [t for t in data.times if t is not None]
    src_timed = sorted({*timed, data.first_time}) if first_pose and data.first_time is not None else timed
    for b in [src, *bodies.values()]:
        lacking = _frames_lacking(b, src_timed if b is src else timed)
        if not lacking:
            continue
        error = InputError(f"{b.ref.stage}: body of {b.ref.name!r} has no time sample at frames "
                           f"{format_frames(lacking)} of the garment (it has "
                           f"{format_frames(sorted(b.evaluator.time_samples()))}); USD would hold or "
                           "interpolate its pose")
        if b is src:
            failed.update({name: Failure.of(error) for name in bodies})
            bodies.clear()
            return
        failed[b.ref.name] = Failure.of(error)
        del bodies[b.ref.name]


class _GarmentFrames:
    """The unit's garment meshes at one time, read once and kept until another time is asked."""

    def __init__(self, data: UnitData):
        self.data = data
        self.time: object = ()
        self.read: list = []

    def meshes(self, t: float | None) -> list:
        from refit_pipeline.usd.stage import usd_read_errors

        with _USD_READS:
            if t != self.time:
                read = []
                for g, p in self.data.owners:
                    with usd_read_errors(self.data.files[g]):
                        read.append(p.engine_mesh(p.world_points(self.data.usd_time(t))))
                self.read, self.time = read, t
            return self.read


def _first_pose_binding(data: UnitData, src: _Body, frames: _GarmentFrames, solver: dict):
    """With ``solver.binding: first_pose``, the closest-point binding of the garment's first
    pose to the source there, which binds every pose; else None (each pose binds itself)."""
    if solver.get("binding", "per_pose") != "first_pose" or data.first_time is None:
        return None
    from refit_pipeline.geometry.refitter import closest_binding

    first = frames.meshes(data.first_time)
    return closest_binding(np.concatenate([m.points for m in first]), src.mesh(data.first_time))


def _refit_frame(data: UnitData, refitter, meshes: list, t: float | None, body: _Body, rest_frame, solver: dict,
                 outcome: TargetOutcome) -> None:
    """Refit the prepared frame ``t`` to ``body`` and record it in ``outcome``: the points as
    written, the convergence record, the seconds and the edge distortion, and the skin when
    ``t`` is the target's rest frame (``rest_frame``: (SkinnedBody, time) or None)."""
    owner = data.owners
    pieces = [p for _, p in owner]
    tc = data.usd_time(t)
    started = _time.perf_counter()
    posed = body.mesh(t)
    res = refitter.refit(posed)
    parts = res.garment_points if len(pieces) > 1 else [res.points]  # finite: refit() refuses others
    if rest_frame is not None and rest_frame[1] == t:
        from refit_pipeline.pipeline.skinning import garment_skins

        with _USD_READS:
            by_prim = garment_skins(pieces, tc, [np.asarray(w, dtype=np.float64) for w in parts], posed,
                                    body, rest_frame[0], t, solver["skinning"])
        outcome.skins = {g: {p.path: by_prim[p.path] for p in ps} for g, ps in data.pieces.items()}
    seconds = _time.perf_counter() - started
    written = []  # the points as written (float32, local) read back into world space, as validate does
    for (g, p), world in zip(owner, parts):
        with _USD_READS:
            local, read_back = p.written_points(np.asarray(world, dtype=np.float64), tc)
        outcome.samples[g][p.path][t] = local
        written.append(read_back)
        if p.has_default and t == data.all_times[0]:
            # the asset's default value is unrefit; readers at the default time code get
            # the refit of the first frame instead
            outcome.samples[g][p.path][None] = local
    outcome.convergence[t] = res.convergence()

    def of(g, values):
        return [v for v, (g2, _) in zip(values, owner) if g2 == g]

    outcome.stats[t] = {"seconds": seconds, "edge_distortion_p95": {
        g: edge_distortion_p95([m.points for m in of(g, meshes)], of(g, written),
                               [m.topology.edges for m in of(g, meshes)]) for g in data.pieces}}


def _warn_unconverged(record: dict, mode: str, unit: str, target: str, t: float | None) -> None:
    if not record["converged"] and mode == "full":
        log.warning("%s -> %s frame %s: not converged (%d rounds, residual %.3g vs tolerance %.3g = %.2fx, "
                    "%d refused rebindings)", unit, target, frame_label(t), record["rounds"], record["residual"],
                    record["tolerance"], record["residual_ratio"], record["refused_rebindings"])


def run_job(spec: JobSpec, progress: ProgressFn | None = None) -> JobResult:
    """Refit one unit (or a chunk of its frames) to its targets; return the points.

    Each frame is prepared once and refit to every target. A target that fails (bad
    body, connectivity mismatch, non-finite points) is reported and the others go on.
    Nothing is written here: the main process writes a task file once every chunk of
    its unit is done (:func:`write_task_files`).
    """
    t0 = _time.perf_counter()
    inject_failure(JOB_FAULT_ENV, spec.unit, exact=True)  # test hook: a crash mid-refit, as native code can
    result = JobResult(spec.unit)
    try:
        data = UnitData(spec.garments, spec.frames, spec.times)
        cb = (lambda target, delta: progress(f"{spec.unit}__{target}{spec.task_suffix}",
                                             delta * spec.progress_scale)) if progress else None
        outcome = refit_unit(data, spec.source, spec.targets, spec.solver, spec.units_policy, cb, unit=spec.unit)
    except Exception as exc:  # noqa: BLE001 - one broken unit must not stop the others
        if not isinstance(exc, InputError):
            log.debug("unit %s failed", spec.unit, exc_info=True)
        for t in spec.targets:
            result.failed[t.name] = Failure.of(exc, _describe(exc))
        return result
    result.failed.update(outcome.failed)
    for name, target in outcome.targets.items():
        result.samples[name], result.convergence[name], result.stats[name] = \
            target.samples, target.convergence, target.stats
        if target.skins:
            result.skins[name] = target.skins
    result.meta = data.meta
    result.frames = len(data.times)
    result.seconds = _time.perf_counter() - t0
    return result


def merge_results(into: JobResult, other: JobResult) -> None:
    """Fold a chunk's result into ``into`` (frames are disjoint between chunks)."""
    into.failed.update(other.failed)
    into.meta = into.meta or other.meta
    into.frames += other.frames
    for target, garments in other.skins.items():
        into.skins.setdefault(target, {}).update(garments)
    into.seconds += other.seconds
    for target, records in other.convergence.items():
        into.convergence.setdefault(target, {}).update(records)
    for target, records in other.stats.items():
        into.stats.setdefault(target, {}).update(records)
    for target, garments in other.samples.items():
        tgt = into.samples.setdefault(target, {})
        for g, prims in garments.items():
            for prim, times in prims.items():
                tgt.setdefault(g, {}).setdefault(prim, {}).update(times)


def write_task_files(result: JobResult, outputs: dict[str, dict[str, str]], task_format: str
                     ) -> tuple[list[str], dict[str, tuple[str, str]]]:
    """Write one task file per garment for every target that did not fail.

    Returns
    -------
    (targets written, {target: Failure} for targets whose write failed)
    """
    from refit_pipeline.usd.layers import build_task_layer, export_atomic

    done, failed = [], {}
    for target in outputs:
        if target in result.failed or target not in result.samples:
            continue
        try:
            for g, samples in result.samples[target].items():
                export_atomic(build_task_layer(samples, result.meta, task_format,
                                               convergence=result.convergence.get(target),
                                               skins=result.skins.get(target, {}).get(g),
                                               task_file=Path(outputs[target][g])), outputs[target][g])
        except Exception as exc:  # noqa: BLE001 - reported per task; export_atomic left no partial file
            log.debug("writing %s -> %s failed", result.unit, target, exc_info=True)
            failed[target] = Failure.of(exc, _describe(exc))
            continue
        done.append(target)
    return done, failed


def _skinning_wanted(data: UnitData, solver: dict, unit: str):
    """``skinning_target`` when this job writes skinned output (``solver["skinning"]``), else
    None; a garment mesh that is its own root prim cannot sit under a SkelRoot, so it keeps
    point caches (one log line)."""
    if not solver.get("skinning"):
        return None
    if any(str(p.prim.GetPath()) == data.roots[g] for g, p in data.owners):
        log.info("%s: a garment mesh is its own root prim (no SkelRoot possible); refits stay point caches", unit)
        return None
    from refit_pipeline.pipeline.skinning import skinning_target

    return lambda body: skinning_target(body, data.all_times)


def unit_times(garments: list[GarmentJob], frames: tuple[int, ...] | None) -> list[float | None]:
    """The time codes a unit will be refit at (opens the garment stages)."""
    return UnitData(garments, frames).all_times


def _frames_lacking(body: _Body, times: list[float]) -> list[float]:
    """Garment frames an animated body has no time sample for (empty for a static body)."""
    have = {round(t / body.time_scale, 6) for t in body.evaluator.time_samples()}
    return [t for t in times if have and round(t, 6) not in have]


def _describe(exc: BaseException) -> str:
    text = one_line(exc)
    return text if isinstance(exc, (InputError, OutputError)) else f"{type(exc).__name__}: {text}"


def parse_stage_prim(text: str, option: str) -> tuple[str, str | None]:
    """``STAGE.usd:/Prim/Path`` -> (stage, prim path); ``STAGE.usd`` -> (stage, None)."""
    stage, sep, prim = text.rpartition(":/")
    if not sep:
        return text, None
    prim = "/" + prim
    if not stage:
        raise ConfigError(f"{option}: expected STAGE.usd:/Prim/Path, got {text!r}")
    return stage, prim


def refit_one(*, garment: tuple[str, str | None], source: tuple[str, str | None],
              target: tuple[str, str | None], out: str, frames: tuple[int, ...] | None,
              tightness: float = 1.0, tightness_primvar: str | None = "refit:tightness",
              seams: bool | str = "auto", solver: dict | None = None, units_policy: str = "convert",
              progress: Callable[[float], None] | None = None) -> dict:
    """One-off refit without a config: write ``out`` holding the garment at its own prim
    path (the asset referenced) with the refit points for every selected frame over it.

    The output's mesh prims carry the convergence record per frame in their customData,
    as task files do.

    Returns
    -------
    dict with ``frames`` (count), ``output`` (path), ``convergence`` (the summary of
    :func:`~refit_pipeline.pipeline.plan.convergence_summary`), ``quality`` (the worst
    frame's edge distortion, :func:`~refit_pipeline.pipeline.quality.quality_summary`)
    and ``seconds`` (in the refits, over all frames).
    """
    from refit_pipeline.pipeline.plan import convergence_summary
    from refit_pipeline.pipeline.quality import quality_summary, refit_seconds
    from refit_pipeline.pipeline.solver_defaults import SOLVER_DEFAULTS
    from refit_pipeline.usd.layers import build_refit_layer, export_atomic

    solver = solver or dict(SOLVER_DEFAULTS)
    gjob = GarmentJob(name="garment", stage=garment[0], prims=(garment[1],) if garment[1] else None,
                      tightness_default=tightness, tightness_primvar=tightness_primvar, tightness_family=None,
                      tightness_subsets=(), seams=seams, uv="st")
    data = UnitData([gjob], frames)
    out_path = Path(out)
    inputs = {os.path.realpath(p) for p in (garment[0], source[0], target[0])}
    inputs |= {os.path.realpath(layer.realPath) for st in data.stages.values() for layer in st.GetUsedLayers()
               if layer.realPath}
    if os.path.realpath(out_path) in inputs:
        raise ConfigError(f"-o/--output: {out} is an input layer; sources are never overwritten")
    src = BodyRef("source", source[0], source[1])
    tgt = BodyRef("target", target[0], target[1])
    cb = (lambda _t, frac: progress(frac)) if progress else None
    outcome = refit_unit(data, src, [tgt], solver, units_policy, cb,
                         unit=f"{garment[0]}{':' + garment[1] if garment[1] else ''}")
    if outcome.failed:
        raise outcome.failed["target"].error()
    done = outcome.targets["target"]
    layer = build_refit_layer(out_path, root_path=data.roots["garment"], garment_file=Path(garment[0]),
                              samples=done.samples["garment"], meta=data.meta, convergence=done.convergence,
                              skins=done.skins.get("garment"))
    export_atomic(layer, out_path)
    return {"frames": len(data.times), "output": str(out_path), "convergence": convergence_summary(done.convergence),
            "quality": quality_summary(done.stats).get("garment", {}), "seconds": refit_seconds(done.stats)}
