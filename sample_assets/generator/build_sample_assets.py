#!/usr/bin/env python
"""Rebuild every file under sample_assets/ (characters, baked characters, garments, manifest)
and the contact sheet docs/sample_assets.png from MakeHuman CC0 data in the anny 0.6.2 wheel.

    python sample_assets/generator/build_sample_assets.py [--no-sheet] [--garments NAME,...]

Needs numpy, scipy, usd-core, embreex, adobe-lagrange and pillow (all in the dev venv). The wheel
is downloaded with ``pip download --no-deps anny==0.6.2`` into sample_assets/_cache/ if missing
(torch is never installed or imported). Output is deterministic: same bytes on every run on one
machine (another CPU may round differently: see --garments).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ASSETS = os.path.dirname(HERE)
REPO = os.path.dirname(ASSETS)
sys.path.insert(0, HERE)
sys.path.insert(0, REPO)
os.environ.setdefault("PXR_WORK_THREAD_LIMIT", "2")

import numpy as np  # noqa: E402

from characters import CHARACTER_NAMES, CHARACTERS, Character, usd_joint_name  # noqa: E402
from garment_specs import (build_hoodie, build_jeans, build_skirt, build_skirt_lowpoly, build_tshirt,  # noqa: E402
                           build_tshirt_lowpoly)
from garments import BodyInfo  # noqa: E402
from mh_data import ANNY_VERSION, MakeHumanData, ensure_wheel  # noqa: E402
from posing import (_body_frame, count_crossings, layer_gap, percent_inside, pose_garment,  # noqa: E402
                    resolve_outfit, separate_inner_layer)
from skel import POSE_DESCRIPTIONS, POSE_NAMES  # noqa: E402
import usd_write  # noqa: E402

POSE_TIMES = {i + 1: n for i, n in enumerate(POSE_NAMES)}
GARMENTS = [  # name, prim, source, builder, worn over (posed first, innermost first)
    ("jeans", "Jeans", "adult_male", build_jeans, []),
    ("tshirt", "Tshirt", "adult_male", build_tshirt, []),
    ("hoodie", "Hoodie", "adult_male", build_hoodie, ["tshirt"]),
    ("skirt", "Skirt", "adult_female", build_skirt, []),
    ("tshirt_lowpoly", "Tshirt_lowpoly", "adult_male", build_tshirt_lowpoly, []),
    ("skirt_lowpoly", "Skirt_lowpoly", "adult_female", build_skirt_lowpoly, []),
]
DATA_FILES = [
    "anny/data/mpfb2/3dobjs/base.obj (group 'body')",
    "anny/data/mpfb2/targets/macrodetails/*.target.gz, height/*.target.gz, proportions/*.target.gz",
    "anny/data/mpfb2/targets/macrodetails/macro.json (blending rules)",
    "anny/data/mpfb2/mesh_metadata/basemesh_vertex_groups.json (joint cubes)",
    "anny/data/mpfb2/rigs/standard/rig.default.json, weights.default.json",
    "anny/data/mpfb2/LICENSE.md (CC0 1.0)",
]


def log(*a):
    print(*a, flush=True)


def _keep(old, new):
    """``old``'s values in ``new``'s key order (recursively), plus the keys only ``new`` has."""
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return old
    out = {k: _keep(old[k], v) if k in old else v for k, v in new.items()}
    out.update({k: v for k, v in old.items() if k not in out})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-sheet", action="store_true", help="skip docs/sample_assets.png")
    ap.add_argument("--garments", metavar="NAME,...",
                    help="write only these garments' files (and their manifest.json entries and layer groups); "
                         "characters and the other garments' files and manifest entries stay as they are. "
                         "Everything is still built in memory (the contact sheet shows that rebuild). Use it "
                         "to add or refresh garments on a machine whose floating point differs from the one "
                         "that made the committed files")
    args = ap.parse_args(argv)
    names = [n for n, *_ in GARMENTS]
    only = None
    old_manifest = None
    if args.garments:
        only = [n.strip() for n in args.garments.split(",") if n.strip()]
        bad = [n for n in only if n not in names]
        if bad:
            ap.error(f"unknown garment(s) {', '.join(bad)} (known: {', '.join(names)})")
        with open(os.path.join(ASSETS, "manifest.json")) as f:
            old_manifest = json.load(f)
        missing = [n for n in names if n not in only and (
            n not in old_manifest["garments"] or not os.path.exists(os.path.join(ASSETS, "garments", f"{n}.usdc")))]
        if missing:
            ap.error(f"--garments: {', '.join(missing)} not on disk / in manifest.json yet: list them too")
    t0 = time.time()
    wheel = ensure_wheel(os.path.join(ASSETS, "_cache"))
    with open(wheel, "rb") as f:
        wheel_sha = hashlib.sha256(f.read()).hexdigest()
    data = MakeHumanData(wheel)
    lic_dir = os.path.join(ASSETS, "LICENSES")
    os.makedirs(lic_dir, exist_ok=True)
    with open(os.path.join(lic_dir, "MakeHuman-CC0-1.0.md"), "wb") as f:  # verbatim from the wheel
        f.write(data.read("LICENSE.md"))
    order = data.joint_order()
    jidx, jw = data.skin_weights(order)
    provenance = f"MakeHuman CC0 1.0 assets from anny {ANNY_VERSION} wheel (sha256 {wheel_sha})"

    chars = {}
    manifest = {"generator": "sample_assets/generator/build_sample_assets.py",
                "source": {"package": f"anny=={ANNY_VERSION}", "wheel_sha256": wheel_sha,
                           "license": "CC0-1.0 (MakeHuman assets)", "files": DATA_FILES},
                "units": {"metersPerUnit": 0.01, "upAxis": "Y"},
                "timeCodes": {"start": 1, "end": len(POSE_TIMES), "timeCodesPerSecond": 24},
                "poses": {str(t): n for t, n in POSE_TIMES.items()},
                "pose_descriptions": {n: POSE_DESCRIPTIONS[n] for n in POSE_NAMES},
                "characters": {}, "garments": {}, "layers": {}}
    cdir = os.path.join(ASSETS, "characters")
    for name in CHARACTER_NAMES:
        ch = Character(name, data, order, jidx, jw)
        chars[name] = ch
        ch.pose_data()
        if only is None:
            usd_write.write_character(os.path.join(cdir, f"{name}.usdc"), ch, usd_joint_name, POSE_TIMES, provenance)
            usd_write.write_baked_character(os.path.join(cdir, f"{name}_baked.usdc"), ch, POSE_TIMES)
        p = CHARACTERS[name]
        manifest["characters"][name] = {
            "file": f"characters/{name}.usdc", "baked_file": f"characters/{name}_baked.usdc",
            "body_prim": "/Character/Body", "skeleton_prim": "/Character/Skeleton",
            "animation_prim": "/Character/Skeleton/Anim", "baked_body_prim": "/Character/Body",
            "poses": {str(t): n for t, n in POSE_TIMES.items()},
            "vertex_count": int(len(ch.rest)), "face_count": int(len(ch.faces)),
            "height_cm": round(float(np.ptp(ch.rest[:, 1])), 1),
            "makehuman_macros": {k: round(float(v), 4) for k, v in p.items() if k != "description"},
            "description": p["description"],
        }
        log(f"[{time.time() - t0:6.1f}s] character {name}: {len(ch.rest)} verts, height {np.ptp(ch.rest[:, 1]):.1f} cm")

    bodies = {}
    built = {}
    report = {}
    gdir = os.path.join(ASSETS, "garments")
    manifest["garments"] = {n: None for n, *_ in sorted(GARMENTS)}
    for gname, prim, src, builder, over in GARMENTS:
        ch = chars[src]
        if src not in bodies:
            bodies[src] = BodyInfo(ch)
        B = bodies[src]
        g = builder(B)
        pose_garment(g, ch, B, inner=[built[o] for o in over], weights_from=[built[o] for o in over])
        built[gname] = g
        log(f"[{time.time() - t0:6.1f}s] garment {gname}: built and posed, {len(g.V)} verts")
    # layers: keep a margin under each outer layer (moves a handful of inner-layer vertices)
    for gname, prim, src, builder, over in GARMENTS:
        ch = chars[src]
        for o in over:
            inner_g = built[o]
            inner_g.posed = [separate_inner_layer(Pi, Po, built[gname].faces, 0.6, body=_body_frame(ch, pd))
                             for Pi, Po, pd in zip(inner_g.posed, built[gname].posed, ch.pose_data())]
    # outfit: the tops' hems stay outside the jeans waistband where the poses squeeze them together
    resolve_outfit(built["jeans"], [built["tshirt"], built["hoodie"]], chars["adult_male"], log=log)
    for gname, prim, src, builder, over in GARMENTS:
        ch = chars[src]
        g = built[gname]
        posed = g.posed
        st, st_idx = g.st()
        rec = dict(name=gname, prim=prim, source=src, points_per_pose=posed, faces=g.faces, st=st,
                   st_idx=st_idx, subsets=g.subsets(), tightness=g.tightness(), color=g.color,
                   layer_group=g.layer_group, layer_index=g.layer_index)
        if only is None or gname in only:
            usd_write.write_garment(os.path.join(gdir, f"{gname}.usdc"), rec, POSE_TIMES)
        k = g.faces.shape[1]
        edges = np.unique(np.sort(np.concatenate([g.faces[:, [i, (i + 1) % k]] for i in range(k)]), 1), axis=0)
        med = float(np.median(np.linalg.norm(g.V[edges[:, 0]] - g.V[edges[:, 1]], axis=1)))
        diag = float(np.linalg.norm(np.ptp(ch.rest, axis=0)))
        ins = [round(float(percent_inside(P, pd["points"], ch.faces)), 4) for P, pd in zip(posed, ch.pose_data())]
        report[gname] = {"inside_percent": {str(t): v for t, v in zip(POSE_TIMES, ins)}}
        manifest["garments"][gname] = {
            "file": f"garments/{gname}.usdc", "prim": f"/Garment/{prim}", "source_character": src,
            "vertex_count": int(len(g.V)), "face_count": int(len(g.faces)),
            "triangles": int((np.asarray([len(f) for f in g.faces]) == 3).sum()),
            "uv_panels": sorted(set(g.panel)), "regions": sorted(set(g.region)),
            "layer_group": g.layer_group, "layer_index": int(g.layer_index),
            "inside_body_percent": {str(t): v for t, v in zip(POSE_TIMES, ins)},
            "median_edge_cm": round(med, 2),
            "median_edge_over_source_bbox_diagonal": round(med / diag, 4),
        }
        log(f"[{time.time() - t0:6.1f}s] garment {gname}: {len(g.V)} verts, inside % per pose {ins}")
    # layers
    ts, ho = built["tshirt"], built["hoodie"]
    gaps = [round(layer_gap(a, b, ho.faces), 3) for a, b in zip(ts.posed, ho.posed)]
    cross = [count_crossings(a, ts.faces, b, ho.faces) for a, b in zip(ts.posed, ho.posed)]
    manifest["layers"]["upper"] = {"order_inner_to_outer": ["tshirt", "hoodie"],
                                   "min_gap_cm": {str(t): v for t, v in zip(POSE_TIMES, gaps)},
                                   "edge_crossings": {str(t): v for t, v in zip(POSE_TIMES, cross)}}
    outfit = {}
    for a, b in (("jeans", "tshirt"), ("jeans", "hoodie")):
        ga, gb = built[a], built[b]
        outfit[f"{b}_over_{a}"] = {str(t): count_crossings(pa, ga.faces, pb, gb.faces)
                                   for t, pa, pb in zip(POSE_TIMES, ga.posed, gb.posed)}
    manifest["layers"]["lower"] = {"order_inner_to_outer": ["jeans"], "character": "adult_male"}
    manifest["layers"]["skirt"] = {"order_inner_to_outer": ["skirt"], "character": "adult_female"}
    for gname, prim, src, builder, over in GARMENTS:
        if gname.endswith("_lowpoly"):  # each low-poly garment is its own group
            manifest["layers"][built[gname].layer_group] = {"order_inner_to_outer": [gname], "character": src}
    manifest["layers"]["upper"]["character"] = "adult_male"
    manifest["layers"]["outfit_adult_male"] = {
        "order_inner_to_outer": ["jeans", "tshirt", "hoodie"],
        "note": ("informational: jeans and the tops are separate layer groups; they are apart at rest, "
                 "but their hems are not resolved against each other in the posed frames"),
        "edge_crossings": outfit}
    log(f"[{time.time() - t0:6.1f}s] outfit crossings {outfit}")
    log(f"[{time.time() - t0:6.1f}s] hoodie over tshirt: min gap per pose {gaps}, crossings {cross}")
    if only is not None:
        # keep what describes the files this run leaves alone (keys the old manifest lacks come from the
        # rebuild; key order as a full run has it, so README.md lists things in the same order)
        manifest["characters"] = _keep(old_manifest["characters"], manifest["characters"])
        for gname in names:
            if gname not in only:
                manifest["garments"][gname] = _keep(old_manifest["garments"][gname], manifest["garments"][gname])
        for lname, lay in old_manifest["layers"].items():
            if not set(lay.get("order_inner_to_outer", [])) & set(only):
                manifest["layers"][lname] = _keep(lay, manifest["layers"].get(lname, {}))
    sizes = {}
    for root, _, files in os.walk(ASSETS):
        if "_cache" in root:
            continue
        for fn in files:
            if fn.endswith(".usdc"):
                sizes[os.path.relpath(os.path.join(root, fn), ASSETS)] = os.path.getsize(os.path.join(root, fn))
    manifest["total_usdc_bytes"] = int(sum(sizes.values()))
    tmp = os.path.join(ASSETS, "manifest.json.tmp")
    with open(tmp, "w") as f:
        json.dump(manifest, f, indent=2, sort_keys=True)
        f.write("\n")
    os.replace(tmp, os.path.join(ASSETS, "manifest.json"))
    import readme
    readme.write(manifest, os.path.join(ASSETS, "README.md"))
    log(f"[{time.time() - t0:6.1f}s] total .usdc size {sum(sizes.values()) / 1e6:.2f} MB")
    if os.environ.get("SAMPLE_ASSETS_DUMP"):  # debugging aid: pickle the in-memory assets
        import pickle
        for g in built.values():
            g.rig_weights = None
            g.post_pose = None
        with open(os.environ["SAMPLE_ASSETS_DUMP"], "wb") as f:
            pickle.dump((chars, built), f)
    if not args.no_sheet:
        import contact_sheet
        contact_sheet.build(chars, built, os.path.join(REPO, "docs", "sample_assets.png"))
        log(f"[{time.time() - t0:6.1f}s] contact sheet written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
