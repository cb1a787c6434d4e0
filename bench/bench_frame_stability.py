"""How much does a refit move when the target body moves a little? (not part of the tests)

An animation is refit frame by frame, each frame on its own: where the loop stops short of
its fixed point, neighbouring frames can land at different points of the same tolerance
ball, which shows as shimmer. This script measures it directly: each sample garment is refit
to a target body and to the same body with a smooth, non-affine perturbation of amplitude
``--epsilon`` (fraction of the body's bbox diagonal), for each loop tolerance asked; it
reports the change of the refit garment (p99 and max over vertices, in units of the body's
largest point move, so 1 means "moved as much as the body") and the rounds, and how far
each refit lies from a tight one (``--reference`` tolerance, 60 rounds at most), in mm.

Usage::

    python bench/bench_frame_stability.py [--tolerances 1e-4,5e-4] [--epsilon 1e-4] [--set lock_after=2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from _report import add_set_option, parse_refit_options
from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.usd.mesh import load_mesh

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"
SOURCE = {"skirt": "adult_female"}


def smooth_noise(body, amplitude: float, seed: int = 0, passes: int = 30) -> np.ndarray:
    """(n,3) float: random vertex noise smoothed over the body's adjacency, max length ``amplitude``."""
    rng = np.random.default_rng(seed)
    adj = body.topology.vertex_adjacency.tocsr()
    deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1)
    v = rng.normal(size=(body.n_vertices, 3))
    for _ in range(passes):
        v = 0.5 * v + 0.5 * (adj @ v) / deg[:, None]
    return v * (amplitude / np.linalg.norm(v, axis=1).max())


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garments", default="tshirt,hoodie,jeans,skirt")
    ap.add_argument("--frames", default="1,4")
    ap.add_argument("--targets", default="child,heavy_adult,elder")
    ap.add_argument("--tolerances", default="1e-4,5e-4")
    ap.add_argument("--epsilon", type=float, default=1e-4)
    ap.add_argument("--reference", type=float, default=1e-5, help="tolerance of the tight reference refit")
    add_set_option(ap, "a RefitOptions field for the refits compared (not the reference; repeatable)")
    args = ap.parse_args(argv)
    tols = [float(t) for t in args.tolerances.split(",")]
    extra = parse_refit_options(args.set)
    print(f"Body moved by a smooth field of max length {args.epsilon:g} x its bbox diagonal; reference: "
          f"tolerance {args.reference:g}{''.join(f'; {k}={v}' for k, v in extra.items())}.")
    print("| garment | tolerance | rounds mean | converged | refit change p99 / body move | max / body move | "
          "from reference p99 mm | max mm |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in args.garments.split(","):
        stats = {t: [] for t in tols}
        for frame in [int(f) for f in args.frames.split(",")]:
            g, w = load_mesh(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame)
            src = load_mesh(ASSETS / "characters" / f"{SOURCE.get(name, 'adult_male')}_baked.usdc",
                            "/Character/Body", frame)[0]
            # the reference keeps the default options: one fixed point every --set run is compared with
            tight = GarmentRefitter(g, src, RefitOptions(tolerance=args.reference, max_iterations=60), tightness=w)
            refs = {}
            for tol in tols:
                prepared = GarmentRefitter(g, src, RefitOptions(**{**extra, "tolerance": tol}), tightness=w)
                for k, tname in enumerate(args.targets.split(",")):
                    tgt = load_mesh(ASSETS / "characters" / f"{tname}_baked.usdc", "/Character/Body", frame)[0]
                    move = smooth_noise(tgt, args.epsilon * tgt.bbox_diagonal(), seed=k)
                    if tname not in refs:
                        refs[tname] = tight.refit(tgt).points
                    a = prepared.refit(tgt)
                    b = prepared.refit(tgt.with_points(tgt.points + move))
                    d = np.linalg.norm(a.points - b.points, axis=1) / np.linalg.norm(move, axis=1).max()
                    e = np.linalg.norm(a.points - refs[tname], axis=1) * 10.0  # cm -> mm
                    stats[tol].append((np.percentile(d, 99), d.max(), a.iterations + b.iterations,
                                       a.converged + b.converged, np.percentile(e, 99), e.max()))
        for tol in tols:
            s = np.array(stats[tol])
            print(f"| {name} | {tol:g} | {s[:, 2].sum() / (2 * len(s)):.1f} | {int(s[:, 3].sum())}/{2 * len(s)} | "
                  f"{np.mean(s[:, 0]):.2f} | {np.max(s[:, 1]):.1f} | {np.mean(s[:, 4]):.2f} | {np.max(s[:, 5]):.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
