"""Render the worst sample refits side by side: warp | full | full+post (not a test).

Reads docs/bench_sample_refits.json (written by bench_sample_refits.py), picks the full-method
refit with the most new body intersections and the one with the highest p95 non-affine
distortion, re-runs them, and writes docs/bench_worst_case.png.

    python bench/render_worst_case.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_sample_refits import GROUPS, body, garment  # noqa: E402
from refit_pipeline import GarmentRefitter, Mesh, RefitOptions  # noqa: E402
from refit_pipeline.render import contact_sheet, render_meshes, save_png  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SKIN = (0.87, 0.72, 0.6)
COLORS = [(0.93, 0.93, 0.9), (0.75, 0.12, 0.12)]


def render_case(row) -> tuple[list, list]:
    label, names, source = next(g for g in GROUPS if g[0] == row["garment"])
    frame, target = row["frame"], row["target"]
    parts = [garment(n, frame) for n in names]
    meshes = [p[0] for p in parts]
    weights = [p[1] for p in parts]
    src, tgt = body(source, frame), body(target, frame)
    arg_g = meshes if len(meshes) > 1 else meshes[0]
    arg_w = weights if len(meshes) > 1 else weights[0]
    full = GarmentRefitter(arg_g, src, RefitOptions(), tightness=arg_w)
    r_full = full.refit(tgt)
    r_post = GarmentRefitter(arg_g, src, RefitOptions(resolve_intersections=True), tightness=arg_w).refit(tgt)
    merged = Mesh.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    lo, hi = merged.points.min(0), merged.points.max(0)
    pad = 0.15 * (hi - lo)
    bounds = np.stack([lo - pad, hi + pad])
    images, labels = [], []
    for tag, pts in (("warp", r_full.warp_points), ("full", r_full.points), ("full+post", r_post.points)):
        split = full.split(pts)
        scene = [(tgt.points, tgt.triangles, SKIN)] + [
            (p, m.triangles, COLORS[i % len(COLORS)] if len(meshes) > 1 else (0.2, 0.3, 0.6))
            for i, (p, m) in enumerate(zip(split, meshes))]
        for view in ("front", "side"):
            images.append(render_meshes(scene, view=view, width=260, height=320, bounds=bounds))
            labels.append(f"{label} f{frame} -> {target}: {tag} ({view})")
    return images, labels


def main():
    info = json.loads((ROOT / "docs" / "bench_sample_refits.json").read_text())
    full = [r for r in info["rows"] if r["mode"] == "full"]
    worst_inside = max(full, key=lambda r: r["new_inside_pct"])
    worst_affine = max((r for r in full if r is not worst_inside), key=lambda r: r["nonaffine_p95"])
    rows, labels = [], []
    for case in (worst_inside, worst_affine):
        im, lb = render_case(case)
        rows.append(im)
        labels.append(lb)
        print(f"{case['garment']} f{case['frame']} -> {case['target']}: new inside {case['new_inside_pct']:.2f}%, "
              f"non-affine p95 {case['nonaffine_p95']:.4f}")
    out = ROOT / "docs" / "bench_worst_case.png"
    save_png(contact_sheet(rows, labels=labels), str(out))
    print("wrote", out)


if __name__ == "__main__":
    main()
