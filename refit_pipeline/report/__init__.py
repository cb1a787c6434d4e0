"""Visual report of a run: ray-traced previews of every refit and one offline HTML page.

``refit-pipeline report CONFIG -o DIR`` (or :func:`build_report`) reads the outputs a run
wrote, compares every garment x target x frame with the garment as modelled, renders it
(:mod:`.pictures`) and writes ``DIR/index.html`` (:mod:`.page`), ``DIR/report.json``,
``DIR/img/`` and ``DIR/.refit-report``, the signature: a JSON file listing every file and
folder the report wrote. The folder is built next to ``DIR`` and swapped in at the end, so
a reader never sees half a report.

``DIR`` is replaced only when this tool can prove it wrote everything in it
(:mod:`.folder`); anything else is refused before any work.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refit_pipeline.errors import InputError
from refit_pipeline.report.folder import SIGNATURE, hidden_sibling, replace_dir, report_folder, write_signature

log = logging.getLogger(__name__)

VIEWS = ("front", "side", "back")  # the detail sheets' columns

__all__ = ["build_report", "ReportSummary", "SIGNATURE"]


@dataclass
class ReportSummary:
    """What :func:`build_report` wrote."""

    path: Path               # the index.html
    refits: int              # garment x target x frame cells
    failed: int              # cells over a quality gate
    missing: int             # cells without a refit
    images: int
    seconds: float
    render_seconds: float


def _frame_label(t: float | None) -> str:
    return "static" if t is None else f"{t:g}"


def build_report(config: str | os.PathLike, out: str | os.PathLike, *, garments: list[str] | None = None,
                 targets: list[str] | None = None, frames: str | None = None, refits_dir: str | None = None,
                 heat: str = "distortion", worst: int = 6, tile_width: int = 140, detail_width: int = 200,
                 workers: int = 1) -> ReportSummary:
    """Render every refit of ``config``'s outputs and write the report folder ``out``.

    Parameters
    ----------
    config : path of the YAML config the run used.
    out : report folder: created, or replaced if it is empty or a report this tool wrote
        (its ``.refit-report`` signature lists everything in it); anything else is refused.
    garments, targets, frames : the same selections as ``run``.
    refits_dir : where the run wrote (default: the config's ``output.directory``).
    heat : {'gap', 'distortion'}, the heat map shown on the grid tiles.
    worst : number of worst refits shown large at the top.
    tile_width, detail_width : pixels per view (heights are twice that).
    workers : processes rendering (garment unit x target) items side by side; the output
        is byte-identical to ``workers=1``.

    Raises
    ------
    ConfigError
        The config does not load or a selection is unknown; or ``out`` is refused: it
        holds the config, an input stage or the refit output folder, or it exists and is
        not a report folder this tool wrote (nothing is written or removed then).
    InputError
        No refit outputs at all, or an input stage cannot be read.
    """
    from refit_pipeline import __version__
    from refit_pipeline.files import write_text_atomic
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.report.collect import unit_tasks
    from refit_pipeline.report.page import VIEWER_SCRIPT, write_page
    from refit_pipeline.report.pictures import HEAT_METRICS

    if heat not in HEAT_METRICS:
        raise ValueError(f"heat must be one of {', '.join(HEAT_METRICS)}")
    t0 = time.perf_counter()
    cfg = load_config(config)
    plan = make_plan(cfg, garments=garments, targets=targets, frames=frames, out_dir=refits_dir)
    out = report_folder(out, plan, config)  # refused before any work
    by_unit = unit_tasks(plan)
    if not any(plan.assembly_file(g).is_file() for ts in by_unit.values() for g in ts[0].garments):
        raise InputError(f"{plan.out_dir}: no refit outputs (no garments/*.{cfg.model.output.assembly_format}); "
                         f"run `refit-pipeline run {config}` first")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = hidden_sibling(out, "tmp")
    (tmp / "img").mkdir(parents=True)
    job = _Job(str(config), garments, targets, frames, refits_dir, str(out), str(tmp), heat, tile_width,
               detail_width, worst)
    # one item per unit (its source pictures shared by every target), or per unit x target to
    # keep several workers busy
    items = ([(unit, (t.target,)) for unit, tasks in by_unit.items() for t in tasks] if workers > 1 else
             [(unit, tuple(t.target for t in tasks)) for unit, tasks in by_unit.items()])
    try:
        if workers > 1 and len(items) > 1:
            from refit_pipeline.pipeline.executors.local import ProcessExecutor

            done: dict[int, tuple] = {}

            def keep(pair, part, error):
                if error is not None:  # a worker died: as fatal as an exception in this process
                    raise error
                done[pair[0]] = part

            ProcessExecutor(workers, log_level=log.getEffectiveLevel()).run(
                _report_work, [(i, job, item) for i, item in enumerate(items)], keep)
            parts = [done[i] for i in range(len(items))]  # item order: same bytes as one worker
        else:
            parts = [_report_item(job, item, plan) for item in items]
        sections = _merge_sections(parts)
        images = sum(p[1] for p in parts)
        render_s = sum(p[2] for p in parts)
        sections.sort(key=lambda s: -s.severity)
        cells = [c for s in sections for c in s.cells]
        worst_cells = sorted((c for c in cells if c.severity > 0), key=lambda c: -c.severity)[:worst]
        shown = {id(c) for c in worst_cells}
        for c in cells:  # a strip is the worst cases' picture: each item saved its own worst, keep the report's
            if c.strip and id(c) not in shown:
                (tmp / c.strip).unlink()
                c.strip = ""
                images -= 1
        title = f"Refit report: {Path(config).stem}"
        if any(c.view3d for c in cells):
            shutil.copyfile(Path(__file__).with_name("viewer.js"), tmp / VIEWER_SCRIPT)
            _write_bodies(tmp, [p[3] for p in parts])
        write_page(tmp / "index.html", title=title, config=str(config), refits_dir=os.path.relpath(plan.out_dir, out),
                   sections=sections, worst=worst_cells, heat=heat, heat_label=HEAT_METRICS[heat][0],
                   tile_size=(3 * tile_width + 4, 2 * tile_width), strip_width=900, version=__version__)
        write_text_atomic(tmp / "report.json", json.dumps({
            "config": str(config), "refits_dir": str(plan.out_dir), "heat": heat,
            "garments": [{"name": s.name, "source": s.source, "unit": s.unit, "frames": s.frames,
                          "motion": [{"target": m.target, "image": m.image, "text": m.text} for m in s.motion],
                          "playback": [{"target": p.target, "image": p.image, "pop_p99_percent": p.pop_p99,
                                        "pop_max_percent": p.pop_max, "worst_frames": list(p.worst)}
                                       for p in s.playback],
                          "cells": [{"target": c.target, "frame": c.frame, "values": c.values, "limits": c.limits,
                                     "failed": c.failed, "severity": None if c.problem else c.severity, "problem": c.problem, "state": c.state, "tile": c.tile,
                                     "detail": c.detail, "strip": c.strip, "links": c.links, "view3d": c.view3d}
                                    for c in s.cells]}
                         for s in sections]}, indent=2, default=_json_default) + "\n")
        write_signature(tmp, __version__)
        replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportSummary(out / "index.html", len(cells), sum(bool(c.failed) for c in cells),
                         sum(bool(c.problem) for c in cells), images, time.perf_counter() - t0, render_s)


@dataclass(frozen=True)
class _Job:
    """What every work item needs (plain data: it crosses to spawned workers)."""

    config: str
    garments: list[str] | None
    targets: list[str] | None
    frames: str | None
    refits_dir: str | None
    out: str
    tmp: str
    heat: str
    tile_width: int
    detail_width: int
    worst: int  # worst cells shown large, with their strips


def _report_work(work: tuple, report=None):
    """One work item in a worker process: (index, job, item) -> :func:`_report_item`'s result."""
    _, job, item = work
    return _report_item(job, item)


def _report_item(job: _Job, item: tuple[str, tuple[str, ...]], plan=None):
    """Pictures and cells of one unit's targets: ([GarmentSection], images, render seconds)."""
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.render import contact_sheet, save_png
    from refit_pipeline.report.collect import collect_unit, unit_tasks
    from refit_pipeline.report.gltf import Shape
    from refit_pipeline.report.page import METRICS, VIEWS_3D, Cell, GarmentSection
    from refit_pipeline.report.pictures import (GARMENT_COLORS, HEAT_METRICS, GarmentScene, detail_sheet,
                                                skinned_sheet, strip, tile)

    if plan is None:  # in a worker process
        plan = make_plan(load_config(job.config), garments=job.garments, targets=job.targets, frames=job.frames,
                         out_dir=job.refits_dir)
    unit, targets = item
    tasks = [t for t in unit_tasks(plan)[unit] if t.target in targets]
    cfg = plan.config
    out, tmp = Path(job.out), Path(job.tmp)
    tw, tile_h = job.tile_width, 2 * job.tile_width
    dw, detail_h = job.detail_width, 2 * job.detail_width
    try:
        data = collect_unit(plan, unit, tasks)
    except InputError as exc:  # an unreadable input: say so in the page, go on with the rest
        log.warning("report: %s: %s", unit, exc)
        return [GarmentSection(g, plan.sources[unit], unit, ["?"], [
            Cell(g, t.target, "?", problem=f"cannot read the inputs: {exc}") for t in tasks])
            for g in tasks[0].garments], 0, 0.0, {}
    up_to_date = {t.target: plan.manifest.is_up_to_date(t) for t in tasks}
    garment_order = list(cfg.model.garments)
    sections, images, render_s = [], 0, 0.0
    bodies: dict = {}  # character -> (triangles, {frame: points}) for the 3D views' body files
    strips: list = []  # (cell, file, picture): saved for this item's worst cells only, below
    for g in data.garments:
        spec = cfg.model.garments[g]
        limits = {k: getattr(spec.quality, k) for k in METRICS}
        heat_max = {m: limits[gate] for m, (_, gate) in HEAT_METRICS.items()}
        color = GARMENT_COLORS[garment_order.index(g) % len(GARMENT_COLORS)]
        (tmp / "img" / g).mkdir(parents=True, exist_ok=True)
        section = GarmentSection(g, data.source, unit, [_frame_label(t) for t in data.times], [],
                                 vertices=len(data.sources[(g, data.times[0])].points))
        source_shots: dict = {}  # frame -> (tile view, {view: sheet view}), shared by every target
        tiles: dict = {}  # target -> {frame: tile picture}, for the animations
        refit_shapes: dict = {}  # target -> [Shape per frame] of the 3D views
        for r in (r for r in data.refits if r.garment == g):
            label = _frame_label(r.frame)
            links = {"assembly": os.path.relpath(plan.assembly_file(g), out),
                     "task file": os.path.relpath(plan.task_file(g, r.target), out)}
            cell = Cell(g, r.target, label, limits=limits, links=links, problem=r.problem)
            if not r.problem:
                cell.values = r.quality.summary()
                cell.state = "up to date" if up_to_date[r.target] else "stale: inputs changed since"
                src = data.sources[(g, r.frame)]
                stem = f"img/{g}/{r.target}_f{label}"
                tr = time.perf_counter()
                if r.frame not in source_shots:
                    source = GarmentScene(src.body_points, data.body_triangles, src.points, src.triangles, color)
                    source_shots[r.frame] = (source.shot("shaded", "front", tw, tile_h),
                                             {v: source.shot("shaded", v, dw, detail_h) for v in VIEWS})
                src_small, src_large = source_shots[r.frame]
                scene = GarmentScene(r.body_points, data.body_triangles, r.points, src.triangles, color,
                                     quality=r.quality, heat_max=heat_max)
                picture = tile(src_small, scene.shot("shaded", "front", tw, tile_h), scene.shot(job.heat, "front", tw, tile_h))
                tiles.setdefault(r.target, {})[r.frame] = picture
                save_png(picture, str(tmp / f"{stem}_tile.png"), optimize=False)
                save_png(detail_sheet(src_large, scene, views=VIEWS, width=dw, height=detail_h,
                                      source_name=data.source, target=r.target), str(tmp / f"{stem}.png"),
                         optimize=False)
                strips.append((cell, f"{stem}_strip.png", strip(src_large["front"], scene, width=dw, height=detail_h)))
                if r.skinned is not None:  # skinned refits: the per-pose refit next to the skinned rest shape
                    skin_scene = GarmentScene(r.body_points, data.body_triangles, r.skinned, src.triangles, color)
                    save_png(skinned_sheet(scene, skin_scene, views=("front", "side"), width=dw, height=detail_h,
                                           target=r.target, frame=label), str(tmp / f"{stem}_skinned.png"),
                             optimize=False)
                    cell.links["skinned vs refit"] = f"{stem}_skinned.png"
                    images += 1
                render_s += time.perf_counter() - tr
                images += 2
                cell.tile, cell.detail = f"{stem}_tile.png", f"{stem}.png"
                tr = time.perf_counter()
                refit_shapes.setdefault(r.target, []).append(Shape(label, r.points, scene.heat_colors(job.heat)))
                for character, points in ((r.target, r.body_points), (data.source, src.body_points)):
                    bodies.setdefault(character, (data.body_triangles, {}))[1][r.frame] = points
                cell.view3d = {
                    "refit": f"{VIEWS_3D}/{g}/{r.target}.js", "body": f"{VIEWS_3D}/bodies/{r.target}.js",
                    "source": f"{VIEWS_3D}/{g}/source.js", "source-body": f"{VIEWS_3D}/bodies/{data.source}.js",
                    "shape": label, "title": f"{g} on {r.target}, frame {label}",
                    "color": " ".join(f"{c:.3f}" for c in color)}
                render_s += time.perf_counter() - tr
            section.cells.append(cell)
            log.info("report: %s on %s frame %s%s", g, r.target, label, f": {r.problem}" if r.problem else "")
        tr = time.perf_counter()
        # the 3D views' garment meshes: every frame of a target in one file, and the source's
        triangles = data.sources[(g, data.times[0])].triangles
        for target, shapes in refit_shapes.items():
            _write_mesh(tmp, f"{VIEWS_3D}/{g}/{target}.js", triangles, shapes)
        if refit_shapes:
            _write_mesh(tmp, f"{VIEWS_3D}/{g}/source.js", triangles,
                        [Shape(_frame_label(t), data.sources[(g, t)].points) for t in data.times])
        for target, pictures in tiles.items():
            pb = _playback(data, g, target, pictures, tmp, contact_sheet)
            if pb is not None:
                section.playback.append(pb)
                images += 1
            mv = _motion_view(data, g, target, color, tw, tile_h, tmp, contact_sheet)
            if mv is not None:
                section.motion.append(mv)
                images += 1
        render_s += time.perf_counter() - tr
        sections.append(section)
    images += _save_worst_strips(strips, job.worst, tmp)
    return sections, images, render_s, bodies


def _save_worst_strips(strips: list, worst: int, tmp: Path) -> int:
    """Save the strips of the item's cells that can be among the report's ``worst``: severity
    above 0 and fewer than ``worst`` of the item's cells more severe (ties at the cut kept), a
    superset of the report's own choice, which :func:`build_report` trims to. Returns the count."""
    from refit_pipeline.render import save_png

    severities = [cell.severity for cell, _, _ in strips]
    saved = 0
    for cell, name, picture in strips:
        if cell.severity > 0 and sum(s > cell.severity for s in severities) < worst:
            save_png(picture, str(tmp / name), optimize=False)
            cell.strip = name
            saved += 1
    return saved


def _write_mesh(tmp: Path, rel: str, triangles, shapes: list) -> None:
    """Write the payload script ``rel`` (glb of ``shapes``) under ``tmp``.

    A source garment is shared by the work items of its unit (in several processes): an
    existing file is kept, as its bytes would be the same.
    """
    from refit_pipeline.files import write_text_atomic
    from refit_pipeline.report.gltf import glb, payload_script

    path = tmp / rel
    if not path.is_file():
        write_text_atomic(path, payload_script(rel, glb(triangles, shapes)))


def _write_bodies(tmp: Path, parts: list[dict]) -> None:
    """One body file per character, every frame any work item showed it in, in time order (one
    index buffer for all of them), from the items' ``{character: (triangles, {frame: points})}``
    (frame None: a static garment's bind pose, last)."""
    from refit_pipeline.report.gltf import Shape
    from refit_pipeline.report.page import VIEWS_3D

    merged: dict = {}
    for bodies in parts:
        for character, (triangles, frames) in bodies.items():
            merged.setdefault(character, (triangles, {}))[1].update(frames)
    for character, (triangles, frames) in sorted(merged.items()):
        times = sorted(frames, key=lambda t: (t is None, t or 0.0))
        _write_mesh(tmp, f"{VIEWS_3D}/bodies/{character}.js", triangles,
                    [Shape(_frame_label(t), frames[t]) for t in times])


def _motion_view(data, garment: str, target: str, color, width: int, height: int, tmp: Path, contact_sheet):
    """The skinned refit at its character's worst animation frame (most vertices inside the posed
    body), front and side, beside the refit of the nearest garment frame; or None."""
    from refit_pipeline.render import save_png
    from refit_pipeline.report.page import MotionView
    from refit_pipeline.report.pictures import GarmentScene

    motion = data.motion.get((garment, target))
    refits = {r.frame: r for r in data.refits if r.garment == garment and r.target == target and not r.problem}
    if motion is None or not motion.frames or not refits:
        return None
    worst = motion.worst("inside")
    src = data.sources[(garment, next(iter(refits)))]
    posed = GarmentScene(motion.body.mesh(worst.time).points, data.body_triangles, motion.posed[worst.time],
                         src.triangles, color)
    timed = [t for t in refits if t is not None]
    nearest = min(timed, key=lambda t: abs(t - worst.time)) if timed else next(iter(refits))
    r = refits[nearest]
    refit = GarmentScene(r.body_points, data.body_triangles, r.points, src.triangles, color)
    sheet = contact_sheet([[posed.shot("shaded", "front", width, height), posed.shot("shaded", "side", width, height),
                            refit.shot("shaded", "front", width, height)]],
                          labels=[[f"skinned, frame {_frame_label(worst.time)}", "side",
                                   f"refit, frame {_frame_label(nearest)}"]])
    image = f"img/{garment}/{target}_motion.png"
    save_png(sheet, str(tmp / image), optimize=False)
    figures = {m: motion.worst(m) for m in ("inside", "depth", "stretch")}
    text = (f"over {len(motion.frames)} animation frames, worst: {figures['inside'].inside:.2f} % inside the body "
            f"(frame {_frame_label(figures['inside'].time)}), {figures['depth'].depth:.2f} % of the height deep "
            f"(frame {_frame_label(figures['depth'].time)}), edge stretch p95 {figures['stretch'].stretch:.3f} "
            f"(frame {_frame_label(figures['stretch'].time)})")
    return MotionView(target, image, text)


PLAYBACK_MIN_FRAMES = 3  # a unit with this many frames or more is an animation: it gets a player


def _playback(data, garment: str, target: str, pictures: dict, tmp: Path, contact_sheet):
    """The animated picture of one garment on one target and its popping figures, or None.

    Only for an animation (:data:`PLAYBACK_MIN_FRAMES` timed frames or more, every one refit).
    Frames are shown for their time-code spacing at the garment stage's rate.
    """
    from refit_pipeline.geometry.metrics import popping
    from refit_pipeline.render import save_animated_png
    from refit_pipeline.report.page import Playback

    times = [t for t in data.times if t is not None]
    refits = {r.frame: r for r in data.refits if r.garment == garment and r.target == target and not r.problem}
    if len(times) < PLAYBACK_MIN_FRAMES or any(t not in refits or t not in pictures for t in times):
        return None
    src = [data.sources[(garment, t)] for t in times]
    height = float(np.ptp(refits[times[0]].body_points, axis=0).max())  # the bbox's largest extent
    pops = [popping(np.stack([refits[a].points, refits[b].points]), np.stack([src[k].points, src[k + 1].points]),
                    src[k].binding, np.stack([src[k].body_points, src[k + 1].body_points]),
                    np.stack([refits[a].body_points, refits[b].body_points]), data.body_triangles)
            for k, (a, b) in enumerate(zip(times, times[1:]))]
    k = int(np.argmax([d.max() for d in pops]))  # the first pair with the largest jump
    worst = (times[k], times[k + 1])
    pops = np.concatenate(pops) / height * 100
    frames = [contact_sheet([[pictures[t]]], labels=[[f"{target}, frame {_frame_label(t)}"]]) for t in times]
    tcps = data.tcps or 24.0
    durations = [max(20, round(1000 * (b - a) / tcps)) for a, b in zip(times, times[1:])] + [500]
    image = f"img/{garment}/{target}_play.png"
    save_animated_png(frames, str(tmp / image), durations)
    return Playback(target, image, float(np.percentile(pops, 99)), float(pops.max()),
                    (_frame_label(worst[0]), _frame_label(worst[1])))


def _merge_sections(parts) -> list:
    """One section per garment, cells of every target in plan order."""
    merged: dict = {}
    for sections, *_ in parts:
        for s in sections:
            if s.name not in merged:
                merged[s.name] = s
            else:
                known = merged[s.name]
                if known.frames == ["?"] and s.frames != ["?"]:  # a readable item knows the frames
                    known.frames, known.vertices = s.frames, s.vertices
                known.cells.extend(s.cells)
                known.playback.extend(s.playback)
                known.motion.extend(s.motion)
    return list(merged.values())


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)
