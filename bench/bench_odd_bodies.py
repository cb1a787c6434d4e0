"""Bodies as studios ship them: refit quality and inside-test speed per body defect.

    .venv/bin/python bench/bench_odd_bodies.py [GARMENT]   # default tshirt

For every edit of tests/odd_bodies.py (applied to the source adult_male and the target
child alike) refits the sample garment at frame 1 with the post-pass on and prints the
mean gap error and edge distortion next to the clean bodies', the 99th percentile and
largest distance to the clean refit (fraction of the garment's bbox diagonal), the
inside test the body gets and its time on the garment's vertices, and the refit time.
Timings on a shared machine are under contention.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))


def main() -> None:
    from odd_bodies import EDITS

    from refit_pipeline import GarmentRefitter, RefitOptions
    from refit_pipeline.errors import InputError
    from refit_pipeline.geometry.metrics import edge_length_distortion, gap_change
    from refit_pipeline.geometry.rays import BodyRays
    from refit_pipeline.usd.mesh import load_mesh

    name = sys.argv[1] if len(sys.argv) > 1 else "tshirt"
    a = REPO / "sample_assets"
    g, w = load_mesh(a / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", 1)
    src = load_mesh(a / "characters/adult_male_baked.usdc", "/Character/Body", 1)[0]
    tgt = load_mesh(a / "characters/child_baked.usdc", "/Character/Body", 1)[0]
    opts = RefitOptions(resolve_intersections=True)

    def quality(r):
        return (float(np.mean(np.abs(gap_change(g, r.points, src, tgt)))),
                float(np.mean(np.abs(edge_length_distortion(g, r.points)))))

    def inside_time(body):
        rays = BodyRays(body)
        t0 = time.perf_counter()
        rays.inside(g.points)
        return rays.method, time.perf_counter() - t0

    clean = GarmentRefitter(g, src, opts, tightness=w).refit(tgt)
    gap0, edge0 = quality(clean)
    method, ti = inside_time(tgt)
    print(f"| body | gap error | edge distortion | p99 / max distance to clean | inside test | "
          f"inside s ({g.n_vertices} points) | refit s |")
    print("| --- | ---: | ---: | ---: | --- | ---: | ---: |")
    print(f"| clean | {gap0:.4f} | {edge0:.4f} | – | {method} | {ti:.3f} | {clean.timings['total']:.2f} |")
    for edit, fn in EDITS.items():
        s, t = fn(src, tgt)
        try:
            r = GarmentRefitter(g, s, opts, tightness=w).refit(t)
        except InputError as exc:
            print(f"| {edit} | refused: {exc} | | | | | |")
            continue
        gap, edge = quality(r)
        dev = np.linalg.norm(r.points - clean.points, axis=1) / g.bbox_diagonal()
        method, ti = inside_time(t)
        print(f"| {edit} | {gap:.4f} ({gap / gap0:.2f}x) | {edge:.4f} ({edge / edge0:.3f}x) | "
              f"{np.percentile(dev, 99):.1e} / {dev.max():.1e} | {method} | {ti:.3f} | {r.timings['total']:.2f} |",
              flush=True)


if __name__ == "__main__":
    main()
