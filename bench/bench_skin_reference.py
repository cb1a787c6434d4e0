"""Skin weights against the authors': transferred weights vs MakeHuman's hand-made ones.

Usage::

    .venv/bin/python bench/bench_skin_reference.py [--json docs/bench_skin_reference.json]

``sample_assets/references/<character>.usdc`` holds, on every sample character, MakeHuman's
helper skirt (720 vertices, ankle length) and tights (2,674) with the weights its rig authors
gave them. Per character, garment and transfer method: weights transferred from the
character's body in the bind pose onto the reference's own rest shape, then the garment
posed by linear blend skinning in the character's walk, arms-raised and seated poses with
those weights and with the authors'. The figure is the distance between the two posings, in
% of the character's height: p95 and max over the vertices, worst and median over the 7
characters. Issue #28's goal: skirt p95 <= 1 %, max <= 3 %; tights no worse than a plain
closest-point transfer.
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
REFERENCES = REPO / "sample_assets" / "references"
CHARACTERS = ["adult_male", "adult_female", "teen_male", "teen_female", "child", "heavy_adult", "elder"]
GARMENTS = {"skirt": "/Character/HelperSkirt", "tights": "/Character/HelperTights"}
DENSE = "skirt subdivided twice"  # the same skirt at 16x the faces: the figures must not move
POSES = {2.0: "walk", 3.0: "arms raised", 4.0: "seated"}


def methods():
    from refit_pipeline.geometry.skinning import TransferOptions

    return {
        "closest point": TransferOptions(max_distance=float("inf"), max_angle_deg=90.0, smoothing_ratio=0.0),
        "no smoothing (before)": TransferOptions(smoothing_ratio=0.0),
        "ratio 0.5, offset 0": TransferOptions(smoothing_ratio=0.5, smoothing_offset_ratio=0.0),
        "ratio 1, offset 0.005": TransferOptions(smoothing_offset_ratio=0.005),
        "ratio 1, offset 0.01 (default)": TransferOptions(),
        "ratio 0.75, offset 0.01": TransferOptions(smoothing_ratio=0.75),
        "ratio 1.5, offset 0.01": TransferOptions(smoothing_ratio=1.5),
        "ratio 1, offset 0.02": TransferOptions(smoothing_offset_ratio=0.02),
        "20°, ratio 1, offset 0.01": TransferOptions(max_angle_deg=20.0),
    }


def reference_case(character: str) -> dict:
    """The character's bind-pose body, skin, pose transforms and reference garments."""
    from pxr import Usd

    from refit_pipeline.geometry.skinning import limit_influences
    from refit_pipeline.geometry.subdivision import subdivide
    from refit_pipeline.usd.mesh import load_mesh
    from refit_pipeline.usd.skinning import skinned_body
    from refit_pipeline.usd.stage import open_stage

    path = str(REFERENCES / f"{character}.usdc")
    stage = open_stage(path)
    body_sb = skinned_body(stage.GetPrimAtPath("/Character/Body"))
    body = load_mesh(path, "/Character/Body", time=1)[0].with_points(body_sb.bind_points_world())
    case = {"body": body, "skin": body_sb.skin, "height": float(np.ptp(body.points[:, 1])),
            "transforms": {t: body_sb.skinning_transforms(Usd.TimeCode(t)) for t in POSES}, "garments": {}}
    for g, prim in GARMENTS.items():
        sb = skinned_body(stage.GetPrimAtPath(prim))
        case["garments"][g] = (load_mesh(path, prim, time=None)[0].with_points(sb.bind_points_world()), sb.skin)
    skirt, authors = case["garments"]["skirt"]
    fine, blend = subdivide(skirt, levels=2)  # the authors' weights interpolated as the points are
    case["garments"][DENSE] = (fine, limit_influences(blend @ authors.matrix(),
                                                      authors.element_size))
    return case


def score(case: dict, garment: str, options) -> tuple[dict, float]:
    """Per pose p95 / max posed distance (% of height) of the transfer against the authors'."""
    from refit_pipeline.geometry.skinning import linear_blend_skinning, transfer_weights

    mesh, authors = case["garments"][garment]
    t0 = time.perf_counter()
    ours = transfer_weights(mesh, case["body"], case["skin"], options).skin
    seconds = time.perf_counter() - t0
    out = {}
    for t, xf in case["transforms"].items():
        d = np.linalg.norm(linear_blend_skinning(mesh.points, ours, xf) - linear_blend_skinning(mesh.points, authors, xf),
                           axis=1) / case["height"] * 100
        out[t] = (float(np.percentile(d, 95)), float(d.max()))
    return out, seconds


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(REPO / "docs/bench_skin_reference.json"))
    args = ap.parse_args()
    load_before = os.getloadavg()
    cases = {c: reference_case(c) for c in CHARACTERS}
    rows = []
    for label, options in methods().items():
        for g in (*GARMENTS, DENSE):
            per_char = {c: score(cases[c], g, options) for c in CHARACTERS}
            for t, pose in POSES.items():
                p95 = np.array([per_char[c][0][t][0] for c in CHARACTERS])
                mx = np.array([per_char[c][0][t][1] for c in CHARACTERS])
                rows.append({"method": label, "garment": g, "pose": pose,
                             "p95_worst": round(float(p95.max()), 3), "p95_median": round(float(np.median(p95)), 3),
                             "max_worst": round(float(mx.max()), 3),
                             "worst_character": CHARACTERS[int(np.argmax(p95))],
                             "transfer_seconds_median": round(float(np.median([per_char[c][1] for c in CHARACTERS])), 4)})
        print(f"{label}: done", flush=True)
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d"),
              "rows": rows, "load_average": [round(x, 2) for x in (*load_before, *os.getloadavg())]}
    Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    print("\n| garment | method | p95 % worst (median) walk / arms raised / seated | max % worst walk / arms / seated |")
    print("| --- | --- | --- | --- |")
    for g in (*GARMENTS, DENSE):
        for label in methods():
            rs = [r for r in rows if r["garment"] == g and r["method"] == label]
            p95 = " / ".join(f"{r['p95_worst']:.2f} ({r['p95_median']:.2f})" for r in rs)
            mx = " / ".join(f"{r['max_worst']:.2f}" for r in rs)
            print(f"| {g} | {label} | {p95} | {mx} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
