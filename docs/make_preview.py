"""Render docs/refit_preview.png: the sample outfit refit from adult_male to every character.

Row 1: the initial warp; row 2: the full method (what refit_pipeline writes); both in one
pose, with the same camera scale, so sizes compare. Run from the repo root:

    python docs/make_preview.py [--frame 1] [-o docs/refit_preview.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import numpy as np  # noqa: E402

from bench_sample_refits import CHARACTERS, body, garment  # noqa: E402
from refit_pipeline import GarmentRefitter, RefitOptions  # noqa: E402
from refit_pipeline.render import contact_sheet, render_meshes, save_png  # noqa: E402

SKIN, SHIRT, HOODIE, JEANS, SKIRT = (0.87, 0.72, 0.6), (0.93, 0.93, 0.9), (0.75, 0.12, 0.12), (0.2, 0.3, 0.6), (0.5, 0.3, 0.6)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--frame", type=int, default=1)
    ap.add_argument("-o", "--output", default=str(ROOT / "docs" / "refit_preview.png"))
    args = ap.parse_args(argv)
    f = args.frame
    src = body("adult_male", f)
    (shirt, ws), (hood, wh), (jeans, wj) = (garment(n, f) for n in ("tshirt", "hoodie", "jeans"))
    upper = GarmentRefitter([shirt, hood], src, RefitOptions(), tightness=[ws, wh])
    lower = GarmentRefitter(jeans, src, RefitOptions(), tightness=wj)
    src_f = body("adult_female", f)
    skirt, wsk = garment("skirt", f)
    skirt_r = GarmentRefitter(skirt, src_f, RefitOptions(), tightness=wsk)
    targets = CHARACTERS
    bodies = {name: body(name, f) for name in targets}
    lo = np.min([b.points.min(0) for b in bodies.values()], axis=0)
    hi = np.max([b.points.max(0) for b in bodies.values()], axis=0)
    rows, labels = [[], [], []], [[], [], []]
    for name in targets:
        tb = bodies[name]
        up, lw, sk = upper.refit(tb), lower.refit(tb), skirt_r.refit(tb)
        for row, (pts_up, pts_lo, pts_sk, tag) in enumerate([
            (up.warp_points, lw.warp_points, None, "warp"),
            (up.points, lw.points, None, "refit"),
            (None, None, sk.points, "refit"),
        ]):
            meshes = [(tb.points, tb.triangles, SKIN)]
            if pts_up is not None:
                s_pts, h_pts = upper.split(pts_up)
                meshes += [(pts_lo, jeans.triangles, JEANS), (h_pts, hood.triangles, HOODIE)]
            if pts_sk is not None:
                meshes += [(pts_sk, skirt.triangles, SKIRT)]
            bounds = np.stack([lo, hi]) if name else None
            rows[row].append(render_meshes(meshes, view="front", width=220, height=420, bounds=bounds))
            labels[row].append(f"{name} ({tag})")
        print(f"{name}: upper {up.iterations} rounds, jeans {lw.iterations}, skirt {sk.iterations}", flush=True)
    sheet = contact_sheet(rows, labels=labels)
    save_png(sheet, args.output)
    print("wrote", args.output)


if __name__ == "__main__":
    main()
