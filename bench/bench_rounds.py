"""When can a round's fixed-point residual be below tolerance? (not part of the tests)

The refit loop solves for the residual (one more round without damping or annealing)
only once the last step is below ``refitter.RESIDUAL_AFTER_STEP`` tolerances. This
script checks that threshold: it refits the sample garments with the residual solved in
EVERY round and reports, for thresholds C, the share of residual solves a threshold C
would skip and how many rounds it would have skipped with a residual already below
tolerance (a stop delayed by a round).

Usage::

    python bench/bench_rounds.py [--garments tshirt,jeans,skirt,hoodie] [--frames 1,4]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.geometry import refitter as refitter_module
from refit_pipeline.usd.mesh import load_mesh

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"
SOURCE = {"skirt": "adult_female"}


def rounds(garments, frames, targets) -> np.ndarray:
    """(r,2) float: per round, the last step and the residual, both in tolerances."""
    refitter_module.RESIDUAL_AFTER_STEP = np.inf  # solve the residual in every round
    rows = []
    for name in garments:
        for frame in frames:
            g, w = load_mesh(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame)
            src = load_mesh(ASSETS / "characters" / f"{SOURCE.get(name, 'adult_male')}_baked.usdc",
                            "/Character/Body", frame)[0]
            prepared = GarmentRefitter(g, src, RefitOptions(), tightness=w)
            for t in targets:
                tgt = load_mesh(ASSETS / "characters" / f"{t}_baked.usdc", "/Character/Body", frame)[0]
                r = prepared.refit(tgt)
                # round k's residual follows step k-1 (the first round follows the warp's relax)
                for step, res in zip(r.max_step, r.round_residuals):
                    rows.append((step / r.tolerance, res / r.tolerance))
    return np.array(rows)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garments", default="tshirt,jeans,skirt,hoodie")
    ap.add_argument("--frames", default="1,4")
    ap.add_argument("--targets", default="child,heavy_adult,elder")
    args = ap.parse_args(argv)
    a = rounds(args.garments.split(","), [int(f) for f in args.frames.split(",")], args.targets.split(","))
    print(f"{len(a)} rounds; residual solves skipped and stops delayed, by threshold C (tolerances):")
    print("| C | residual solves skipped | rounds skipped with residual < tolerance |")
    print("| ---: | ---: | ---: |")
    for c in (1, 2, 3, 4, 5, 10):
        skip = a[:, 0] > c
        print(f"| {c} | {skip.mean():.0%} | {int(np.sum(skip & (a[:, 1] < 1)))} |")
    big = a[:, 0] > 1
    print(f"largest step / residual where the step exceeds 1 tolerance: {np.max(a[big, 0] / a[big, 1]):.1f}")


if __name__ == "__main__":
    main()
