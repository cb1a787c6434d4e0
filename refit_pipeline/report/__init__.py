"""Visual report of a run: ray-traced previews of every refit and one offline HTML page.

``refit-pipeline report CONFIG -o DIR`` (or :func:`build_report`) reads the outputs a run
wrote, compares every garment x target x frame with the garment as modelled, renders it
(:mod:`.pictures`) and writes ``DIR/index.html`` (:mod:`.page`), ``DIR/report.json`` and
``DIR/img/``. The folder is built next to ``DIR`` and swapped in at the end, so a reader
never sees half a report.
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

log = logging.getLogger(__name__)

VIEWS = ("front", "side", "back")  # the detail sheets' columns

__all__ = ["build_report", "ReportSummary"]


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


def _check_replaceable(final: Path) -> None:
    """Refuse to replace a folder that is not an earlier report (or empty)."""
    if final.exists() and not (final.is_dir() and ((final / "index.html").is_file() or not any(final.iterdir()))):
        raise InputError(f"{final}: exists and is not a report folder (no index.html); choose another -o")


def _replace_dir(tmp: Path, final: Path) -> None:
    """Swap the finished ``tmp`` folder in for ``final`` (kept intact until the swap)."""
    old = final.with_name(f".{final.name}.old-{os.getpid()}")
    if final.exists():
        _check_replaceable(final)
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def build_report(config: str | os.PathLike, out: str | os.PathLike, *, garments: list[str] | None = None,
                 targets: list[str] | None = None, frames: str | None = None, refits_dir: str | None = None,
                 heat: str = "distortion", worst: int = 6, tile_width: int = 140, detail_width: int = 200) -> ReportSummary:
    """Render every refit of ``config``'s outputs and write the report folder ``out``.

    Parameters
    ----------
    config : path of the YAML config the run used.
    out : report folder (created; an earlier report there is replaced).
    garments, targets, frames : the same selections as ``run``.
    refits_dir : where the run wrote (default: the config's ``output.directory``).
    heat : {'gap', 'distortion'}, the heat map shown on the grid tiles.
    worst : number of worst refits shown large at the top.
    tile_width, detail_width : pixels per view (heights are twice that).

    Raises
    ------
    ConfigError
        The config does not load or a selection is unknown.
    InputError
        No refit outputs at all, or an input stage cannot be read.
    """
    from refit_pipeline import __version__
    from refit_pipeline.files import write_text_atomic
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.render import save_png
    from refit_pipeline.report.collect import collect_unit, unit_tasks
    from refit_pipeline.report.page import METRICS, Cell, GarmentSection, write_page
    from refit_pipeline.report.pictures import GARMENT_COLORS, HEAT_METRICS, GarmentScene, detail_sheet, strip, tile

    if heat not in HEAT_METRICS:
        raise ValueError(f"heat must be one of {', '.join(HEAT_METRICS)}")
    t0 = time.perf_counter()
    cfg = load_config(config)
    plan = make_plan(cfg, garments=garments, targets=targets, frames=frames, out_dir=refits_dir)
    by_unit = unit_tasks(plan)
    if not any(plan.assembly_file(g).is_file() for ts in by_unit.values() for g in ts[0].garments):
        raise InputError(f"{plan.out_dir}: no refit outputs (no garments/*.{cfg.model.output.assembly_format}); "
                         f"run `refit-pipeline run {config}` first")
    out = Path(out).absolute()
    if out == plan.out_dir.absolute() or out in plan.out_dir.absolute().parents:
        raise InputError(f"{out}: the report folder must not be (or contain) the refit output folder")
    _check_replaceable(out)  # before any work
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "img").mkdir(parents=True)
    tile_h, detail_h = 2 * tile_width, 2 * detail_width
    garment_order = list(cfg.model.garments)
    sections: list[GarmentSection] = []
    images, render_s = 0, 0.0
    try:
        for unit, tasks in by_unit.items():
            try:
                data = collect_unit(plan, unit, tasks)
            except InputError as exc:  # an unreadable input: say so in the page, go on with the rest
                log.warning("report: %s: %s", unit, exc)
                for g in tasks[0].garments:
                    sections.append(GarmentSection(g, plan.sources[unit], unit, ["?"], [
                        Cell(g, t.target, "?", problem=f"cannot read the inputs: {exc}") for t in tasks]))
                continue
            up_to_date = {t.target: plan.manifest.is_up_to_date(t) for t in tasks}
            for g in data.garments:
                spec = cfg.model.garments[g]
                limits = {k: getattr(spec.quality, k) for k in METRICS}
                heat_max = {m: limits[gate] for m, (_, gate) in HEAT_METRICS.items()}
                color = GARMENT_COLORS[garment_order.index(g) % len(GARMENT_COLORS)]
                (tmp / "img" / g).mkdir(exist_ok=True)
                mine = [r for r in data.refits if r.garment == g]
                src0 = data.sources[(g, data.times[0])]
                section = GarmentSection(g, data.source, unit, [_frame_label(t) for t in data.times], [],
                                         vertices=len(src0.points))
                src_small, src_large = {}, {}  # per frame: the source pictures, shared by every target
                for r in mine:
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
                        if r.frame not in src_small:
                            scene = GarmentScene(src.body_points, data.body_triangles, src.points, src.triangles, color)
                            src_small[r.frame] = scene.shot("shaded", "front", tile_width, tile_h)
                            src_large[r.frame] = {v: scene.shot("shaded", v, detail_width, detail_h) for v in VIEWS}
                        scene = GarmentScene(r.body_points, data.body_triangles, r.points, src.triangles, color,
                                             quality=r.quality, heat_max=heat_max)
                        save_png(tile(src_small[r.frame], scene.shot("shaded", "front", tile_width, tile_h),
                                      scene.shot(heat, "front", tile_width, tile_h)),
                                 str(tmp / f"{stem}_tile.png"), optimize=False)
                        save_png(detail_sheet(src_large[r.frame], scene, views=VIEWS, width=detail_width,
                                              height=detail_h, source_name=data.source, target=r.target),
                                 str(tmp / f"{stem}.png"), optimize=False)
                        save_png(strip(src_large[r.frame]["front"], scene, width=detail_width, height=detail_h),
                                 str(tmp / f"{stem}_strip.png"), optimize=False)
                        render_s += time.perf_counter() - tr
                        images += 3
                        cell.tile, cell.detail, cell.strip = f"{stem}_tile.png", f"{stem}.png", f"{stem}_strip.png"
                    section.cells.append(cell)
                    log.info("report: %s on %s frame %s%s", g, r.target, label,
                             f": {r.problem}" if r.problem else "")
                sections.append(section)
            del data
        sections.sort(key=lambda s: -s.severity)
        cells = [c for s in sections for c in s.cells]
        worst_cells = sorted((c for c in cells if c.severity > 0), key=lambda c: -c.severity)[:worst]
        title = f"Refit report: {Path(config).stem}"
        write_page(tmp / "index.html", title=title, config=str(config), refits_dir=os.path.relpath(plan.out_dir, out),
                   sections=sections, worst=worst_cells, heat=heat, heat_label=HEAT_METRICS[heat][0],
                   tile_size=(3 * tile_width + 4, tile_h), strip_width=900, version=__version__)
        write_text_atomic(tmp / "report.json", json.dumps({
            "config": str(config), "refits_dir": str(plan.out_dir), "heat": heat,
            "garments": [{"name": s.name, "source": s.source, "unit": s.unit, "frames": s.frames,
                          "cells": [{"target": c.target, "frame": c.frame, "values": c.values, "limits": c.limits,
                                     "failed": c.failed, "problem": c.problem, "state": c.state, "tile": c.tile,
                                     "detail": c.detail, "strip": c.strip, "links": c.links} for c in s.cells]}
                         for s in sections]}, indent=2, default=_json_default) + "\n")
        _replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportSummary(out / "index.html", len(cells), sum(bool(c.failed) for c in cells),
                         sum(bool(c.problem) for c in cells), images, time.perf_counter() - t0, render_s)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)
