"""Refit quality and speed on the sample assets, per method (not part of the tests).

For every sample garment (the t-shirt and hoodie refit together as layers), every pose and
every other character: the initial warp, relaxation without seam/cluster constraints, and
the full method, side by side. Metrics:

- rounds / converged / seconds per target (prepare is reported once per garment pose);
- non-affine distortion: per vertex, residual of the best affine map of the source
  one-ring onto the refit one-ring, relative to the ring size (mean and p95);
- gap error: | distance to target body - distance to source body | (cm, mean and p95);
- new inside %: garment vertices inside the target body that were outside the source;
- bending: |change of dihedral angle| (degrees, mean and p95);
- spikes: vertices standing out of the surface by more than one edge length more than
  modelled (metrics.laplacian_growth > 1; count, mean and max over refits);
- edge and area distortion: |l/l0 - 1| and |A/A0 - 1| (mean and p95);
- seam panels: RMS deviation of each UV panel from the best affine image of its source
  (relative to the panel size, mean over panels);
- layer order (t-shirt + hoodie): % of hoodie vertices over the shirt that sit below it, by
  their heights over the body ("layer viol.") and on the shirt's own surface ("under"; the
  post-pass's measure, reliable where the body folds);
- fold-over (jeans cuffs): % of stacked inner/outer cuff vertex pairs whose order swapped.

"full+post" is the full method followed by the intersection post-pass (geometry/collisions.py).

Usage::

    python bench/bench_sample_refits.py [--frames 1,4] [--targets child,heavy_adult] [--markdown docs/x.md]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from _report import add_set_option, finite_mean, parse_refit_options
from refit_pipeline import GarmentRefitter, Mesh, RefitOptions
from refit_pipeline.geometry import metrics
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.binding import closest_points
from refit_pipeline.geometry.rays import points_inside
from refit_pipeline.geometry.stencils import one_ring_stencils

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "sample_assets"
CHARACTERS = ["adult_male", "adult_female", "teen_male", "teen_female", "child", "heavy_adult", "elder"]
GROUPS = [  # (label, garments, source)
    ("tshirt+hoodie", ["tshirt", "hoodie"], "adult_male"),
    ("jeans", ["jeans"], "adult_male"),
    ("skirt", ["skirt"], "adult_female"),
    ("tshirt_lowpoly", ["tshirt_lowpoly"], "adult_male"),  # low-poly: 1.8k vertices, 1.9 cm edges
    ("skirt_lowpoly", ["skirt_lowpoly"], "adult_female"),  # 750 vertices, 2.9 cm edges (about the relax length)
]
MODES = ["warp", "relax", "full", "full+post"]


def read_mesh(path: Path, prim_path: str, frame: int, name: str):
    from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415

    return load_mesh(path, prim_path, frame)


def body(name: str, frame: int) -> Mesh:
    return read_mesh(ASSETS / "characters" / f"{name}_baked.usdc", "/Character/Body", frame, name)[0]


def garment(name: str, frame: int):
    return read_mesh(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame, name)


def layer_violation(tgt: Mesh, refitter: GarmentRefitter, points: np.ndarray) -> float:
    """% of outer-layer vertices lying over the inner layer (within 1 cm) but below it."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    inner, outer = refitter.split(points)
    gi, pi = metrics.signed_gaps(tgt, inner)
    go, po = metrics.signed_gaps(tgt, outer)
    dist, nn = cKDTree(pi).query(po)
    over = dist < 1.0
    return float((go[over] < gi[nn[over]]).mean() * 100) if over.any() else float("nan")


def layer_below(refitter: GarmentRefitter, points: np.ndarray) -> float:
    """% of outer-layer vertices lying across the inner layer's surface within 2 cm of their source
    partner point on it that are under it (geometry/layers.py); those under it in the source left out."""
    (layer,) = refitter.layer_stack()
    h = layer.heights(points)
    near = layer.paired & ~layer.tucked & (h.distance <= 2.0)
    return float((near & (h.height < 0)).sum() / max(int(near.sum()), 1) * 100)


def stacked_cuff_pairs(jeans: Mesh, src: Mesh):
    """The jeans cuffs' vertices and their (inner, outer) stacked pairs (see metrics.stacked_pairs)."""
    from refit_pipeline.usd.mesh import subset_vertices  # noqa: PLC0415
    from refit_pipeline.usd.stage import open_stage  # noqa: PLC0415

    stage = open_stage(ASSETS / "garments" / "jeans.usdc")
    subsets = subset_vertices(stage.GetPrimAtPath("/Garment/Jeans"))
    cuff = np.unique(np.concatenate([v for k, v in subsets.items() if k.startswith("cuff")]))
    return cuff, metrics.stacked_pairs(jeans, src, cuff, radius=0.5, min_height=0.3, min_hops=6)


def fold_swapped(tgt: Mesh, points: np.ndarray, cuff_pairs) -> float:
    cuff, pairs = cuff_pairs
    if len(pairs) == 0:
        return float("nan")
    g, _ = metrics.signed_gaps(tgt, points[cuff])
    return float((g[pairs[:, 1]] <= g[pairs[:, 0]]).mean() * 100)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", default="1,2,3,4")
    ap.add_argument("--targets", default=None, help="comma list (default: every other character)")
    ap.add_argument("--markdown", default=None, help="also write the table to this file")
    ap.add_argument("--benchmarks", default=None, help="update the '## Refit quality' section of this file")
    ap.add_argument("--plot", default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--modes", default=",".join(MODES), help="comma list of " + ", ".join(MODES))
    ap.add_argument("--groups", default=None, help="comma list of " + ", ".join(g[0] for g in GROUPS) + " (default: all)")
    add_set_option(ap, "a RefitOptions field for every method, e.g. --set relax_length=0.03 (repeatable)")
    args = ap.parse_args(argv)
    modes = args.modes.split(",")
    extra_opts = parse_refit_options(args.set)
    frames = [int(f) for f in args.frames.split(",")]
    rows = []
    groups = [g for g in GROUPS if args.groups is None or g[0] in args.groups.split(",")]
    for label, names, source in groups:
        targets = args.targets.split(",") if args.targets else [c for c in CHARACTERS if c != source]
        for frame in frames:
            parts = [garment(n, frame) for n in names]
            meshes, weights = [p[0] for p in parts], [p[1] for p in parts]
            merged = Mesh.concatenate(meshes) if len(meshes) > 1 else meshes[0]
            src = body(source, frame)
            ring = one_ring_stencils(merged)
            gap_src = closest_points(src, merged.points).distance
            inside_src = points_inside(src, merged.points)
            cuff_pairs = stacked_cuff_pairs(merged, src) if label == "jeans" else None
            for mode in modes:
                t0 = time.perf_counter()
                opts = RefitOptions(mode="full", resolve_intersections=True, **extra_opts) if mode == "full+post" \
                    else RefitOptions(mode=mode, resolve_intersections=False, **extra_opts)  # the post-pass is on by default
                refitter = GarmentRefitter(meshes if len(meshes) > 1 else meshes[0], src,
                                           opts, tightness=weights if len(meshes) > 1 else weights[0])
                prep = time.perf_counter() - t0
                refitter.refit(src)  # warm the frame-field cache of this source pose
                for target in targets:
                    tgt = body(target, frame)
                    t1 = time.perf_counter()
                    r = refitter.refit(tgt)
                    secs = time.perf_counter() - t1
                    res = affine_residuals(merged.points, r.points, ring)
                    gap_err = np.abs(closest_points(tgt, r.points).distance - gap_src)
                    inside = points_inside(tgt, r.points)
                    bend = metrics.dihedral_change(merged, r.points)
                    edge = metrics.edge_length_distortion(merged, r.points)
                    area = metrics.area_distortion(merged, r.points)
                    panels = metrics.panel_affine_deviation(merged, r.points)
                    growth = metrics.laplacian_growth(merged, r.points)
                    extra = {
                        "spikes": int((growth > 1.0).sum()), "spike_max": float(growth.max()),
                        "bend_mean": float(bend.mean()), "bend_p95": float(np.percentile(bend, 95)),
                        "edge_mean": float(edge.mean()), "edge_p95": float(np.percentile(edge, 95)),
                        "area_mean": float(area.mean()), "area_p95": float(np.percentile(area, 95)),
                        "panel_dev": float(panels.mean()) if panels.size else float("nan"),
                        "layer_violation_pct": layer_violation(tgt, refitter, r.points) if len(meshes) > 1 else float("nan"),
                        "layer_below_pct": layer_below(refitter, r.points) if len(meshes) > 1 else float("nan"),
                        "fold_swapped_pct": fold_swapped(tgt, r.points, cuff_pairs) if cuff_pairs is not None else float("nan"),
                    }
                    if len(meshes) > 1:  # each layer's own figures: a tight shirt under a loose hoodie
                        cuts = np.cumsum([0] + [m_.n_vertices for m_ in meshes])
                        extra["parts"] = {
                            n_: {"nonaffine_p95": float(np.percentile(res[a:b], 95)),
                                 "bend_p95": float(np.percentile(metrics.dihedral_change(m_, r.points[a:b]), 95)),
                                 "gap_err_mean": float(gap_err[a:b].mean()),
                                 "gap_err_p95": float(np.percentile(gap_err[a:b], 95)),
                                 "new_inside_pct": float((inside[a:b] & ~inside_src[a:b]).mean() * 100)}
                            for n_, m_, a, b in zip(names, meshes, cuts[:-1], cuts[1:])}
                    rows.append({
                        "garment": label, "frame": frame, "target": target, "mode": mode,
                        "vertices": merged.n_vertices, "rounds": r.iterations, "converged": bool(r.converged),
                        "residual_ratio": r.residual / r.tolerance if r.tolerance > 0 else 0.0,
                        "refused": r.refused,
                        "prepare_s": round(prep, 3), "refit_s": round(secs, 3),
                        "nonaffine_mean": float(res.mean()), "nonaffine_p95": float(np.percentile(res, 95)),
                        "gap_err_mean": float(gap_err.mean()), "gap_err_p95": float(np.percentile(gap_err, 95)),
                        "new_inside_pct": float((inside & ~inside_src).mean() * 100),
                        **extra,
                    })
                    print(f"{label:14s} f{frame} {target:12s} {mode:5s} rounds {r.iterations:2d} "
                          f"{'conv' if r.converged else 'CAP '} {secs:5.2f}s  nonaff {res.mean():.4f}/{np.percentile(res, 95):.4f}"
                          f"  gap {gap_err.mean():.3f}/{np.percentile(gap_err, 95):.3f} cm"
                          f"  new inside {rows[-1]['new_inside_pct']:.2f}%", flush=True)
    info = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "options": extra_opts, "rows": rows}
    table = summary_table(info)
    print(table)
    if args.markdown:
        Path(args.markdown).write_text(table + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(info, indent=1))
    if args.plot:
        plot_quality(info, args.plot)
    if args.benchmarks:
        from _report import update_section  # noqa: PLC0415

        legend = ("Metrics (bench/bench_sample_refits.py): non-affine = residual of the best affine map of each "
                  "source one-ring onto its refit one-ring, relative to the ring size; bending = change of "
                  "dihedral angles; spikes = vertices standing out of the surface by more than one edge length "
                  "more than modelled (metrics.laplacian_growth > 1), per refit; edge/area = |l/l0 - 1|, |A/A0 - 1| (these include the body's own change of "
                  "size); gap err = |distance to target body - distance to source body|; new inside = garment "
                  "vertices inside the target body that were outside the source body (Embree ray parity); "
                  "panel dev = RMS deviation of each UV panel from an affine image of its source; layer viol. = "
                  "hoodie vertices over the t-shirt that sit below it; cuff swapped = stacked inner/outer jeans "
                  "cuff pairs whose order flipped. full+post = the full method plus the intersection post-pass.")
        update_section(Path(args.benchmarks), "Refit quality",
                       table + "\n\n" + legend + "\n\n![refit quality](bench_quality.png)")
        if any(r["mode"] == "full+post" for r in rows):
            update_section(Path(args.benchmarks), "Intersection post-pass", postpass_table(info))


def _stats(sel, key):
    return finite_mean(r[key] for r in sel)


def summary_table(info) -> str:
    rows = info["rows"]
    out = [f"Sample-asset refits, {info['date']}, {info['machine']}: means over poses and targets "
           f"({len(rows)} refits).", "",
           "| garment | method | refits | converged | rounds mean/max | refit s | non-affine mean / p95 | bending ° mean / p95 | spikes mean / max | edge mean / p95 | area mean / p95 | gap err cm mean / p95 | new inside % mean / max | panel dev | layer viol. % | cuff swapped % |",
           "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for label, _, _ in GROUPS:
        for mode in MODES:
            sel = [r for r in rows if r["garment"] == label and r["mode"] == mode]
            if not sel:
                continue
            m = lambda k: _stats(sel, k)  # noqa: E731
            mx = lambda k: max(r[k] for r in sel)  # noqa: E731
            fmt = lambda v, p=3: "–" if not np.isfinite(v) else f"{v:.{p}f}"  # noqa: E731
            out.append(
                f"| {label} | {mode} | {len(sel)} | {sum(r['converged'] for r in sel)} | "
                f"{m('rounds'):.1f}/{mx('rounds'):.0f} | {m('refit_s'):.2f} | "
                f"{m('nonaffine_mean'):.4f} / {m('nonaffine_p95'):.4f} | {m('bend_mean'):.2f} / {m('bend_p95'):.2f} | "
                f"{m('spikes'):.1f} / {mx('spikes'):.0f} | "
                f"{m('edge_mean'):.3f} / {m('edge_p95'):.3f} | {m('area_mean'):.3f} / {m('area_p95'):.3f} | "
                f"{m('gap_err_mean'):.3f} / {m('gap_err_p95'):.3f} | {m('new_inside_pct'):.2f} / {mx('new_inside_pct'):.2f} | "
                f"{fmt(m('panel_dev'), 4)} | {fmt(m('layer_violation_pct'), 2)} / {fmt(m('layer_below_pct'), 2)} | "
                f"{fmt(m('fold_swapped_pct'), 2)} |")
    return "\n".join(out)


def postpass_table(info) -> str:
    """Per refit: the full method without and with the intersection post-pass."""
    rows = info["rows"]
    key = lambda r: (r["garment"], r["frame"], r["target"])  # noqa: E731
    full = {key(r): r for r in rows if r["mode"] == "full"}
    post = {key(r): r for r in rows if r["mode"] == "full+post"}
    keys = sorted(set(full) & set(post))
    clean = [k for k in keys if post[k]["new_inside_pct"] == 0.0]
    left = [k for k in keys if post[k]["new_inside_pct"] > 0.0]
    fmt = lambda v, p=2: "–" if not np.isfinite(v) else f"{v:.{p}f}"  # noqa: E731
    out = [f"Every sample refit of the quality run ({info['date']}), full method without and with the post-pass "
           "(`solver.resolve_intersections`, on by default in configs). New inside = % of garment vertices inside "
           "the target body that were outside the source body.", "",
           f"After the post-pass **{len(clean)} of {len(keys)}** refits have no new intersection. Left: "
           + (", ".join(f"{g} pose {f} to {t} ({post[(g, f, t)]['new_inside_pct']:.2f} %)" for g, f, t in left)
              or "none") + ".", "",
           "| garment | pose | target | new inside % before | after | non-affine mean before | after | bending ° before "
           "| after | layer viol. % before | after | post-pass s |",
           "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for k in keys:
        a, b = full[k], post[k]
        out.append(f"| {k[0]} | {k[1]} | {k[2]} | {a['new_inside_pct']:.2f} | {b['new_inside_pct']:.2f} | "
                   f"{a['nonaffine_mean']:.4f} | {b['nonaffine_mean']:.4f} | {a['bend_mean']:.2f} | {b['bend_mean']:.2f} | "
                   f"{fmt(a['layer_violation_pct'])} | {fmt(b['layer_violation_pct'])} | "
                   f"{max(b['refit_s'] - a['refit_s'], 0.0):.1f} |")
    return "\n".join(out)


def plot_quality(info, path) -> None:
    from _report import pyplot  # noqa: PLC0415

    plt = pyplot()

    keys = [("nonaffine_mean", "non-affine distortion"), ("bend_mean", "bending (deg)"),
            ("gap_err_p95", "gap error p95 (cm)"), ("new_inside_pct", "new inside (%)")]
    labels = [g[0] for g in GROUPS]
    fig, axes = plt.subplots(1, len(keys), figsize=(13, 3.2), dpi=110)
    colors = {"warp": "#bbbbbb", "relax": "#7aa6d6", "full": "#d9534f", "full+post": "#5cb85c"}
    for ax, (key, title) in zip(axes, keys):
        for k, mode in enumerate(MODES):
            vals = [_stats([r for r in info["rows"] if r["garment"] == g and r["mode"] == mode], key) for g in labels]
            ax.bar(np.arange(len(labels)) + (k - 1.5) * 0.2, vals, 0.2, label=mode, color=colors[mode])
        ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
        ax.set_title(title, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"refit quality on the sample assets ({info['date']})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
