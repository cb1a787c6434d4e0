"""Skinned refits: weight-transfer time per garment and posed agreement per garment.

Usage::

    .venv/bin/python bench/bench_skinning.py [--output out/sample] [--json docs/bench_skinning.json]

1. Transfer seconds (in process, best of 3): every sample garment at frame 1 (the bind
   pose) on its source body, the tshirt + hoodie layer group as one transfer, and a
   synthetic ~50k-vertex garment (the jeans midpoint-subdivided twice) on adult_male.
2. Posed agreement: for a finished skinned run of configs/sample.yaml in ``--output``
   (``make demo`` writes out/sample), every garment x target x frame skinned by UsdSkel
   against that frame's per-pose refit, mean / p95 in % of the target body's height;
   and the jeans' left/right bleed (mean weight of the left-leg panels on right-side
   joints, and the reverse).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "sample_assets"
GARMENTS = {"tshirt": ("Tshirt", "adult_male"), "hoodie": ("Hoodie", "adult_male"),
            "jeans": ("Jeans", "adult_male"), "skirt": ("Skirt", "adult_female")}


def _best(fn, repeat=3) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def transfer_times() -> list[dict]:
    from refit_pipeline.geometry.binding import BodyProximity
    from refit_pipeline.geometry.skinning import transfer_weights
    from refit_pipeline.geometry.subdivision import subdivide
    from refit_pipeline.usd.mesh import load_mesh
    from refit_pipeline.usd.skinning import read_body_skin

    rows = []
    bodies, skins = {}, {}
    for name in ("adult_male", "adult_female"):
        bodies[name], _ = load_mesh(str(ASSETS / f"characters/{name}_baked.usdc"), "/Character/Body", time=1)
        skins[name], _ = read_body_skin(str(ASSETS / f"characters/{name}.usdc"), "/Character/Body")
    meshes = {g: load_mesh(str(ASSETS / f"garments/{g}.usdc"), f"/Garment/{p}", time=1)[0]
              for g, (p, _) in GARMENTS.items()}
    cases = [(g, [meshes[g]], src) for g, (_, src) in GARMENTS.items()]
    cases.append(("tshirt+hoodie (layer group)", [meshes["tshirt"], meshes["hoodie"]], "adult_male"))
    big = meshes["jeans"]
    while big.n_vertices < 50_000:
        big, _ = subdivide(big)
    cases.append((f"jeans subdivided ({big.n_vertices // 1000}k)", [big], "adult_male"))
    for label, ms, src in cases:
        prox = BodyProximity(bodies[src])
        seconds, res = _best(lambda: transfer_weights(ms if len(ms) > 1 else ms[0], bodies[src], skins[src],
                                                      proximity=prox))
        rows.append({"garment": label, "vertices": int(sum(m.n_vertices for m in ms)), "seconds": round(seconds, 3),
                     "matched_percent": round(float(res.matched.mean() * 100), 2),
                     "filled_pieces": len(res.filled_pieces)})
        print(f"transfer {label}: {rows[-1]}", flush=True)
    return rows


def posed_agreement_rows(out: Path) -> tuple[list[dict], dict]:
    from pxr import Sdf, Usd, UsdGeom

    from refit_pipeline.geometry.skinning import SkinWeights, opposite_side_weight, posed_agreement
    from refit_pipeline.usd.layers import variant_selection_layer
    from refit_pipeline.usd.mesh import local_to_world, subset_vertices
    from refit_pipeline.usd.skinning import joint_sides, posed_points_attr, skinned_world_points

    rows, bleed = [], {}
    characters = ["adult_male", "adult_female", "teen_male", "teen_female", "child", "heavy_adult", "elder"]
    heights = {}
    for c in characters:
        st = Usd.Stage.Open(str(ASSETS / f"characters/{c}_baked.usdc"))
        pts = UsdGeom.Mesh(st.GetPrimAtPath("/Character/Body")).GetPointsAttr()
        heights[c] = {t: float(np.ptp(np.asarray(pts.Get(t))[:, 1])) for t in (1, 2, 3, 4)}
    src_jeans = Usd.Stage.Open(str(ASSETS / "garments/jeans.usdc"))
    regions = subset_vertices(src_jeans.GetPrimAtPath("/Garment/Jeans"), "region")
    left = np.unique(np.concatenate([regions[n] for n in ("front_L", "back_L", "cuff_L")]))
    right = np.unique(np.concatenate([regions[n] for n in ("front_R", "back_R", "cuff_R")]))
    for g, (p, src) in GARMENTS.items():
        path = f"/Garment/{p}"
        for c in characters:
            if c == src:
                continue
            stage = Usd.Stage.Open(Sdf.Layer.FindOrOpen(str(out / f"garments/{g}.usda")),
                                   variant_selection_layer("/Garment", "fit", c))
            prim = stage.GetPrimAtPath(path)
            skinned = skinned_world_points(stage, path, [1.0, 2.0, 3.0, 4.0])
            for t, pts in skinned.items():
                m = local_to_world(prim, Usd.TimeCode(t))
                refit = np.asarray(posed_points_attr(prim).Get(t), dtype=np.float64) @ m[:3, :3] + m[3, :3]
                a = posed_agreement(pts, refit, heights[c][int(t)])
                rows.append({"garment": g, "target": c, "frame": t, **{k: round(v, 4) for k, v in a.items()}})
            if g == "jeans":
                skin = SkinWeights(np.asarray(prim.GetAttribute("primvars:skel:jointIndices").Get()).reshape(-1, 8),
                                   np.asarray(prim.GetAttribute("primvars:skel:jointWeights").Get()).reshape(-1, 8))
                sides = joint_sides(list(prim.GetAttribute("skel:joints").Get()))
                bleed[c] = {"left_leg_on_right": round(opposite_side_weight(skin, sides, left, +1) * 100, 4),
                            "right_leg_on_left": round(opposite_side_weight(skin, sides, right, -1) * 100, 4)}
        print(f"agreement {g}: done", flush=True)
    return rows, bleed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output", default=str(REPO / "out/sample"), help="a finished skinned run of configs/sample.yaml")
    ap.add_argument("--json", default=str(REPO / "docs/bench_skinning.json"))
    args = ap.parse_args()
    load_before = os.getloadavg()
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d"),
              "transfer": transfer_times()}
    out = Path(args.output)
    if (out / "garments/jeans.usda").is_file():
        result["agreement"], result["jeans_bleed_percent"] = posed_agreement_rows(out)
    else:
        print(f"{out}: no skinned sample run there (make demo); posed agreement skipped")
    result["load_average"] = [round(x, 2) for x in (*load_before, *os.getloadavg())]
    Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if "agreement" in result:
        print("\n| garment | frame | targets | mean % (max over targets) | p95 % (median) | p95 % (max) |")
        print("| --- | ---: | ---: | ---: | ---: | ---: |")
        by = {}
        for r in result["agreement"]:
            by.setdefault((r["garment"], r["frame"]), []).append(r)
        for (g, t), rs in by.items():
            p95 = sorted(r["p95_percent"] for r in rs)
            print(f"| {g} | {t:g} | {len(rs)} | {max(r['mean_percent'] for r in rs):.3f} | "
                  f"{p95[len(p95) // 2]:.3f} | {p95[-1]:.3f} |")
        print("\njeans bleed (% of weight on the other side's joints):", result["jeans_bleed_percent"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
