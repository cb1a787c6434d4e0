"""Refit quality and speed on the sample assets, per method (not part of the tests).

For every sample garment (the t-shirt and hoodie refit together as layers), every pose and
every other character: the initial warp, relaxation without seam/cluster constraints, and
the full method, side by side. Metrics:

- rounds / converged / seconds per target (prepare is reported once per garment pose);
- non-affine distortion: per vertex, residual of the best affine map of the source
  one-ring onto the refit one-ring, relative to the ring size (mean and p95);
- gap error: | distance to target body - distance to source body | (cm, mean and p95);
- new inside %: garment vertices inside the target body that were outside the source.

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

from refit_pipeline import GarmentRefitter, Mesh, RefitOptions
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.binding import closest_points
from refit_pipeline.geometry.rays import points_inside
from refit_pipeline.geometry.stencils import build_stencils

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "sample_assets"
CHARACTERS = ["adult_male", "adult_female", "teen_male", "teen_female", "child", "heavy_adult", "elder"]
GROUPS = [  # (label, garments, source)
    ("tshirt+hoodie", ["tshirt", "hoodie"], "adult_male"),
    ("jeans", ["jeans"], "adult_male"),
    ("skirt", ["skirt"], "adult_female"),
]
MODES = ["warp", "relax", "full"]


def read_mesh(path: Path, prim_path: str, frame: int, name: str):
    from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415

    return load_mesh(path, prim_path, frame)


def body(name: str, frame: int) -> Mesh:
    return read_mesh(ASSETS / "characters" / f"{name}_baked.usdc", "/Character/Body", frame, name)[0]


def garment(name: str, frame: int):
    return read_mesh(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame, name)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", default="1,2,3,4")
    ap.add_argument("--targets", default=None, help="comma list (default: every other character)")
    ap.add_argument("--markdown", default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    frames = [int(f) for f in args.frames.split(",")]
    rows = []
    for label, names, source in GROUPS:
        targets = args.targets.split(",") if args.targets else [c for c in CHARACTERS if c != source]
        for frame in frames:
            parts = [garment(n, frame) for n in names]
            meshes, weights = [p[0] for p in parts], [p[1] for p in parts]
            merged = Mesh.concatenate(meshes) if len(meshes) > 1 else meshes[0]
            src = body(source, frame)
            ring = build_stencils(merged, seams=False)
            gap_src = closest_points(src, merged.points).distance
            inside_src = points_inside(src, merged.points)
            for mode in MODES:
                t0 = time.perf_counter()
                refitter = GarmentRefitter(meshes if len(meshes) > 1 else meshes[0], src,
                                           RefitOptions(mode=mode), tightness=weights if len(meshes) > 1 else weights[0])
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
                    rows.append({
                        "garment": label, "frame": frame, "target": target, "mode": mode,
                        "vertices": merged.n_vertices, "rounds": r.iterations, "converged": bool(r.converged),
                        "prepare_s": round(prep, 3), "refit_s": round(secs, 3),
                        "nonaffine_mean": float(res.mean()), "nonaffine_p95": float(np.percentile(res, 95)),
                        "gap_err_mean": float(gap_err.mean()), "gap_err_p95": float(np.percentile(gap_err, 95)),
                        "new_inside_pct": float((inside & ~inside_src).mean() * 100),
                    })
                    print(f"{label:14s} f{frame} {target:12s} {mode:5s} rounds {r.iterations:2d} "
                          f"{'conv' if r.converged else 'CAP '} {secs:5.2f}s  nonaff {res.mean():.4f}/{np.percentile(res, 95):.4f}"
                          f"  gap {gap_err.mean():.3f}/{np.percentile(gap_err, 95):.3f} cm"
                          f"  new inside {rows[-1]['new_inside_pct']:.2f}%", flush=True)
    info = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores", "rows": rows}
    table = summary_table(info)
    print(table)
    if args.markdown:
        Path(args.markdown).write_text(table + "\n")
    if args.json:
        Path(args.json).write_text(json.dumps(info, indent=1))


def summary_table(info) -> str:
    rows = info["rows"]
    out = [f"Sample-asset refits, {info['date']}, {info['machine']} (means over poses and targets).", "",
           "| garment | method | refits | converged | rounds (mean/max) | refit s (mean) | non-affine mean | non-affine p95 | gap err mean (cm) | gap err p95 (cm) | new inside % (mean/max) |",
           "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for label, _, _ in GROUPS:
        for mode in MODES:
            sel = [r for r in rows if r["garment"] == label and r["mode"] == mode]
            if not sel:
                continue
            f = lambda k: np.array([r[k] for r in sel], float)  # noqa: E731
            out.append(
                f"| {label} | {mode} | {len(sel)} | {int(f('converged').sum())} | {f('rounds').mean():.1f}/{f('rounds').max():.0f} | "
                f"{f('refit_s').mean():.2f} | {f('nonaffine_mean').mean():.4f} | {f('nonaffine_p95').mean():.4f} | "
                f"{f('gap_err_mean').mean():.3f} | {f('gap_err_p95').mean():.3f} | "
                f"{f('new_inside_pct').mean():.2f}/{f('new_inside_pct').max():.2f} |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
