"""Our refit against Blender's Surface Deform, side by side in one run (not part of the tests).

Blender is what many TDs would use instead: bind the garment to the source body with a
Surface Deform modifier, move the body to the target shape, read the deformed garment.
Both run here in one process (Blender through ``bpy``, the optional ``bench`` extra; bpy
5.0 pins numpy < 2, so ``make bench-blender`` installs it in a venv of its own,
``.venv-bench``) on the same sample meshes:

- ours: a one-off in-process ``refit()`` with the intersection post-pass (binding,
  factorisation, refit: everything a call does), and the cost of a further target for a
  prepared garment;
- Blender: the whole call (meshes built, modifier bound, target evaluated) and bind +
  evaluate alone.

Fit figures for both: non-affine distortion of the one-rings, bending (dihedral change),
gap error |distance to the target body - distance to the source body| and new inside %.

Usage::

    python bench/bench_vs_blender.py [--garments tshirt,hoodie,jeans,skirt,tshirt_lowpoly,skirt_lowpoly] [--frames 1,4]
        [--targets child,heavy_adult,elder] [--json out.json] [--benchmarks docs/BENCHMARKS.md --plot docs/x.png]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import lagrange  # noqa: F401 - load its TBB before bpy's (bpy first: lagrange fails with an undefined symbol)
import numpy as np

from refit_pipeline import GarmentRefitter, Mesh, RefitOptions, refit
from refit_pipeline.geometry import metrics
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.binding import closest_points
from refit_pipeline.geometry.rays import points_inside
from refit_pipeline.geometry.stencils import one_ring_stencils

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "sample_assets"
SOURCE = {"tshirt": "adult_male", "hoodie": "adult_male", "jeans": "adult_male", "skirt": "adult_female",
          "tshirt_lowpoly": "adult_male", "skirt_lowpoly": "adult_female"}


def load(path: Path, prim: str, frame: int):
    from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415

    return load_mesh(path, prim, frame)


def _blender_object(bpy, name: str, mesh: Mesh):
    """A Blender mesh object with ``mesh``'s points and polygons (bulk foreach_set)."""
    me = bpy.data.meshes.new(name)
    me.vertices.add(mesh.n_vertices)
    me.vertices.foreach_set("co", mesh.points.astype(np.float32).ravel())
    me.loops.add(mesh.face_vertex_indices.size)
    me.loops.foreach_set("vertex_index", mesh.face_vertex_indices.astype(np.int32))
    me.polygons.add(mesh.n_faces)
    me.polygons.foreach_set("loop_start", mesh.topology.face_offsets.astype(np.int32))
    me.polygons.foreach_set("loop_total", mesh.face_vertex_counts.astype(np.int32))
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def blender_surface_deform(garment: Mesh, source: Mesh, target: Mesh) -> tuple[np.ndarray, float, float]:
    """Surface Deform of ``garment`` bound to ``source``, evaluated with the body at ``target``.

    Returns (points (n,3), whole-call seconds, bind + evaluate seconds).
    """
    import bpy  # noqa: PLC0415 - optional bench dependency

    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    body = _blender_object(bpy, "body", source)
    cloth = _blender_object(bpy, "garment", garment)
    t1 = time.perf_counter()
    mod = cloth.modifiers.new("refit", "SURFACE_DEFORM")
    mod.target = body
    bpy.context.view_layer.objects.active = cloth
    with bpy.context.temp_override(object=cloth, active_object=cloth):
        bpy.ops.object.surfacedeform_bind(modifier=mod.name)
    body.data.vertices.foreach_set("co", target.points.astype(np.float32).ravel())
    body.data.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    evaluated = cloth.evaluated_get(depsgraph)
    co = np.empty(garment.n_vertices * 3, dtype=np.float32)
    evaluated.data.vertices.foreach_get("co", co)
    t2 = time.perf_counter()
    return co.reshape(-1, 3).astype(np.float64), t2 - t0, t2 - t1


def fit_figures(garment: Mesh, points: np.ndarray, ring, source: Mesh, target: Mesh, gap_src, inside_src) -> dict:
    gap = closest_points(target, points).distance
    return {
        "nonaffine": float(affine_residuals(garment.points, points, ring).mean()),
        "bending": float(metrics.dihedral_change(garment, points).mean()),
        "gap_err": float(np.abs(gap - gap_src).mean()),
        "new_inside": float((points_inside(target, points) & ~inside_src).mean() * 100),
    }


def run(garments, frames, targets):
    import bpy  # noqa: F401, PLC0415 - fail early with a clear ImportError

    rows = []
    options = RefitOptions(resolve_intersections=True)
    for name in garments:
        for frame in frames:
            g, w = load(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame)
            src = load(ASSETS / "characters" / f"{SOURCE[name]}_baked.usdc", "/Character/Body", frame)[0]
            ring = one_ring_stencils(g)
            gap_src = closest_points(src, g.points).distance
            inside_src = points_inside(src, g.points)
            prepared = GarmentRefitter(g, src, options, tightness=w)
            for tname in targets:
                tgt = load(ASSETS / "characters" / f"{tname}_baked.usdc", "/Character/Body", frame)[0]
                t0 = time.perf_counter()
                ours = refit(g, src, tgt, options, tightness=w)
                ours_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                prepared.refit(tgt)
                further_s = time.perf_counter() - t0
                bl_points, bl_whole, bl_bind = blender_surface_deform(g, src, tgt)
                row = {"garment": name, "frame": frame, "target": tname, "vertices": g.n_vertices,
                       "ours_s": ours_s, "ours_further_s": further_s, "blender_s": bl_whole,
                       "blender_bind_eval_s": bl_bind, "converged": bool(ours.converged),
                       "ours": fit_figures(g, ours.points, ring, src, tgt, gap_src, inside_src),
                       "blender": fit_figures(g, bl_points, ring, src, tgt, gap_src, inside_src),
                       "warp": fit_figures(g, ours.warp_points, ring, src, tgt, gap_src, inside_src)}
                rows.append(row)
                print(f"{name:7s} f{frame} {tname:12s} ours {ours_s:.2f}s (further {further_s:.2f}s) "
                      f"blender {bl_whole:.2f}s (bind+eval {bl_bind:.2f}s)  nonaff {row['ours']['nonaffine']:.4f} "
                      f"vs {row['blender']['nonaffine']:.4f}  gap {row['ours']['gap_err']:.3f} vs "
                      f"{row['blender']['gap_err']:.3f} cm  inside {row['ours']['new_inside']:.2f} vs "
                      f"{row['blender']['new_inside']:.2f} %", flush=True)
    return rows


def table(info) -> str:
    rows = info["rows"]
    out = [f"Ours against Blender {info['blender']} Surface Deform, {info['date']}, {info['machine']}, one process, "
           f"same meshes ({len(rows)} refits: sample garments, frames {info['frames']}, to {info['targets']}). "
           "Ours = one-off `refit()` with the post-pass; further = another target of a prepared garment. "
           "Fit figures are means; gap err in cm.", "",
           "| garment | vertices | ours s | further target s | Blender whole s | Blender bind+eval s | ours / whole | "
           "ours / bind+eval | non-affine ours / Blender / warp | bending ° ours / Blender | gap err ours / Blender | "
           "new inside % ours / Blender |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name in dict.fromkeys(r["garment"] for r in rows):
        sel = [r for r in rows if r["garment"] == name]
        m = lambda k: float(np.mean([r[k] for r in sel]))  # noqa: E731
        f = lambda who, k: float(np.mean([r[who][k] for r in sel]))  # noqa: E731
        out.append(f"| {name} | {sel[0]['vertices']:,} | {m('ours_s'):.2f} | {m('ours_further_s'):.2f} | "
                   f"{m('blender_s'):.2f} | {m('blender_bind_eval_s'):.2f} | {m('ours_s') / m('blender_s'):.1f}x | "
                   f"{m('ours_s') / m('blender_bind_eval_s'):.1f}x | {f('ours', 'nonaffine'):.4f} / "
                   f"{f('blender', 'nonaffine'):.4f} / {f('warp', 'nonaffine'):.4f} | {f('ours', 'bending'):.2f} / "
                   f"{f('blender', 'bending'):.2f} | {f('ours', 'gap_err'):.3f} / {f('blender', 'gap_err'):.3f} | "
                   f"{f('ours', 'new_inside'):.2f} / {f('blender', 'new_inside'):.2f} |")
    return "\n".join(out)


def plot(info, path) -> None:
    from _report import pyplot  # noqa: PLC0415

    plt = pyplot()

    names = list(dict.fromkeys(r["garment"] for r in info["rows"]))
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2), dpi=110)
    x = np.arange(len(names))
    series = [("ours_s", "ours (one-off)", "#d9534f"), ("ours_further_s", "ours (further target)", "#f0ad4e"),
              ("blender_s", "Blender whole call", "#7aa6d6"), ("blender_bind_eval_s", "Blender bind+eval", "#bbbbbb")]
    for k, (key, label, color) in enumerate(series):
        vals = [np.mean([r[key] for r in info["rows"] if r["garment"] == n]) for n in names]
        axes[0].bar(x + (k - 1.5) * 0.2, vals, 0.2, label=label, color=color)
    axes[0].set_title("seconds per refit", fontsize=9)
    axes[0].legend(fontsize=7)
    for ax, key, title in [(axes[1], "nonaffine", "non-affine distortion"), (axes[2], "gap_err", "gap error (cm)")]:
        for k, (who, color) in enumerate([("ours", "#d9534f"), ("blender", "#7aa6d6"), ("warp", "#bbbbbb")]):
            vals = [np.mean([r[who][key] for r in info["rows"] if r["garment"] == n]) for n in names]
            ax.bar(x + (k - 1) * 0.27, vals, 0.27, label=who, color=color)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    for ax in axes:
        ax.set_xticks(x, names, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garments", default=",".join(SOURCE))
    ap.add_argument("--frames", default="1,4")
    ap.add_argument("--targets", default="child,heavy_adult,elder")
    ap.add_argument("--json", default=None)
    ap.add_argument("--benchmarks", default=None, help="update the '## Against Blender Surface Deform' section")
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    import bpy  # noqa: PLC0415

    rows = run(args.garments.split(","), [int(f) for f in args.frames.split(",")], args.targets.split(","))
    info = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "blender": bpy.app.version_string, "frames": args.frames, "targets": args.targets, "rows": rows}
    text = table(info)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(info, indent=1))
    if args.plot:
        plot(info, args.plot)
    if args.benchmarks:
        from _report import update_section  # noqa: PLC0415

        body = text + (f"\n\n![ours vs Blender]({Path(args.plot).name})" if args.plot else "")
        update_section(Path(args.benchmarks), "Against Blender Surface Deform", body)


if __name__ == "__main__":
    main()
