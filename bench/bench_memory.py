"""Peak memory of one refit with the intersection post-pass, garment sizes 5k to 500k+.

    .venv/bin/python bench/bench_memory.py [--json docs/bench_memory.json] [--only N]

Each size runs in a fresh process (``--one``) that reads a sample garment and bodies,
subdivides the garment (midpoint subdivision: 4x the vertices per level, same shape),
prepares the refitter, refits to the target with ``resolve_intersections=True`` and reports
its peak resident set size (``ru_maxrss``, whole process: Python, pxr, numpy included),
the wall time and what the post-pass did. The sizes pair garments with poses that leave
vertices inside the target (the seated jeans: about 2 %), so the pinned-vertex solves
run, past ``MAX_LOW_RANK`` at the larger sizes. Timings on a shared machine are under
contention; the memory figures are not.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: (garment, frame, levels of subdivision, target)
SIZES = [("skirt", 2, 0, "heavy_adult"), ("jeans", 4, 0, "heavy_adult"), ("jeans", 4, 1, "heavy_adult"),
         ("jeans", 4, 2, "heavy_adult"), ("tshirt", 1, 3, "heavy_adult"), ("tshirt", 1, 3, "elder")]
SOURCE = {"skirt": "adult_female", "jeans": "adult_male", "tshirt": "adult_male"}


def one(garment: str, frame: int, levels: int, target: str) -> dict:
    from refit_pipeline import GarmentRefitter, RefitOptions
    from refit_pipeline.geometry.subdivision import subdivide
    from refit_pipeline.usd.mesh import load_mesh

    a = REPO / "sample_assets"
    g, w = load_mesh(a / "garments" / f"{garment}.usdc", f"/Garment/{garment.capitalize()}", frame)
    src = load_mesh(a / "characters" / f"{SOURCE[garment]}_baked.usdc", "/Character/Body", frame)[0]
    tgt = load_mesh(a / "characters" / f"{target}_baked.usdc", "/Character/Body", frame)[0]
    if levels:
        g, s = subdivide(g, levels)
        w = None if w is None else s @ w
    rss_read = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    refitter = GarmentRefitter(g, src, RefitOptions(resolve_intersections=True), tightness=w)
    t1 = time.perf_counter()
    r = refitter.refit(tgt)
    t2 = time.perf_counter()
    rep = r.intersections
    return {"garment": garment, "frame": frame, "levels": levels, "target": target, "vertices": g.n_vertices,
            "body_vertices": tgt.n_vertices, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "rss_after_reading_mb": rss_read, "prepare_s": t1 - t0, "refit_s": t2 - t1,
            "post_pass_s": r.timings.get("intersections", 0.0), "inside_before": rep.inside_before,
            "inside_after": rep.inside_after, "pinned": rep.moved, "rounds": rep.rounds}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(REPO / "docs/bench_memory.json"))
    ap.add_argument("--one", nargs=4, metavar=("GARMENT", "FRAME", "LEVELS", "TARGET"))
    ap.add_argument("--only", type=int, help="run only this index of SIZES")
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], int(args.one[1]), int(args.one[2]), args.one[3])))
        return 0
    rows = []
    for i, (garment, frame, levels, target) in enumerate(SIZES):
        if args.only is not None and i != args.only:
            continue
        res = subprocess.run([sys.executable, __file__, "--one", garment, str(frame), str(levels), target],
                             capture_output=True, text=True, check=True, env=dict(os.environ, PYTHONPATH=str(REPO)))
        row = json.loads(res.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"{row['vertices']:>8d} vertices ({garment} x{4 ** levels} -> {target}): peak RSS {row['peak_rss_mb']:7.0f} MB "
              f"(after reading {row['rss_after_reading_mb']:.0f} MB), prepare {row['prepare_s']:.1f} s, "
              f"refit {row['refit_s']:.1f} s (post-pass {row['post_pass_s']:.1f} s), inside "
              f"{row['inside_before']} -> {row['inside_after']}, {row['pinned']} pinned", flush=True)
    if args.only is not None:  # one row: merged into the JSON file's rows
        old = json.loads(Path(args.json).read_text())["rows"] if Path(args.json).is_file() else []
        key = lambda r: (r["garment"], r["frame"], r["levels"], r.get("target", "heavy_adult"))  # noqa: E731
        rows = [r for r in old if key(r) != key(rows[0])] + rows
    if True:
        Path(args.json).write_text(json.dumps({"rows": rows, "load_average": os.getloadavg()}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
