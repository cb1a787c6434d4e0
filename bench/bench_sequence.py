"""Popping on an animated sequence: how much a refit jumps between frames (not part of the tests).

The sample characters' four key poses (rest, walk, arms raised, seated) played as one
sequence: ``--frames`` time codes spread evenly over 1..4, the skeleton animation
interpolated by UsdSkel (rotations slerped), every body skinned by its own rig. The
source garment is posed by its rig too: its weights transferred from the source body
(:func:`refit_pipeline.geometry.skinning.transfer_weights`) at frame 1, then linear blend
skinning, which is what a rigged garment hands a pipeline; a layered outfit's outer layer is then
pushed outside the inner one per frame, as the sample generator does for its authored poses. Each frame is refit onto the
target character at the same time code.

Per method, per target, per frame pair (t, t+1):

- popping: the refit's frame-to-frame motion minus the source garment's, transported:
  each garment vertex's binding at t (its closest source-body point) gives the source
  body's motion there, Δb_S, and the target body's at the same surface coordinates, Δb_T;
  the transported motion is Δs − Δb_S + Δb_T (the garment's own motion against its body,
  carried onto the target's), and popping is |Δx − that| in % of the target's height
  (p99 and max over vertices and frames);
- jerk: the second difference of each vertex over frames, |x(t+1) − 2 x(t) + x(t−1)|, in %
  of the height (p99, max), beside the source garment's own: a jump shows as acceleration
  whatever the transport;
- decisions: vertices whose source binding changes body part (the face's dominant joint)
  between frames, and how many of the popping vertices (over ``POP_PERCENT``) did;
- fit per frame: distance to the per-frame refit (the method of a single-frame refit, the
  default), mean and max in % of height, and non-affine distortion (mean of p95);
- seconds per frame, cold: the engine's per-pose caches are emptied before each method, so
  every frame pays for its body poses (rotations, closest-point indices, ray scenes) as a
  sequence does.

Methods: ``per_frame`` binds every pose afresh to its own source pose (what the pipeline
does); ``kept`` binds once, at the sequence's first frame, and every pose reuses those
surface coordinates (``GarmentRefitter(..., binding=...)``); ``near:S`` keeps the first
frame's binding of a vertex while it is at most S relaxation lengths farther than the
vertex's closest point, else binds it to the closest point.

Usage::

    python bench/bench_sequence.py [--garments skirt,tshirt+hoodie] [--targets heavy_adult,child]
        [--frames 48] [--modes full+post,warp] [--json out.json] [--markdown out.md]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from _report import add_set_option, parse_refit_options
from refit_pipeline import GarmentRefitter, Mesh, RefitOptions
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.binding import closest_points
from refit_pipeline.geometry.rays import points_inside
from refit_pipeline.geometry.metrics import popping
from refit_pipeline.geometry.stencils import one_ring_stencils

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "sample_assets"
GROUPS = {"tshirt+hoodie": (["tshirt", "hoodie"], "adult_male"), "jeans": (["jeans"], "adult_male"),
          "skirt": (["skirt"], "adult_female"), "skirt_lowpoly": (["skirt_lowpoly"], "adult_female"),
          "tshirt_lowpoly": (["tshirt_lowpoly"], "adult_male")}
POP_PERCENT = 0.5  # a vertex "pops" when it jumps this % of the body height more than transported
sys.path.insert(0, str(ASSETS / "generator"))
from sequence import Character, rigged_sequence  # noqa: E402  (the sample animation's own rig)


def _forget_body_poses() -> None:
    """Empty the engine's per-pose caches (rotations, closest-point indices, frame fields, ray
    scenes; also the solver's symbolic analyses, redone once per method)."""
    from refit_pipeline.geometry import clear_caches  # noqa: PLC0415

    clear_caches()


def near_binding(kept, closest, body: Mesh, points: np.ndarray, slack: float):
    """The kept binding where it is within ``slack`` of the closest point's distance, else the closest."""
    from refit_pipeline.geometry.binding import SurfacePoints  # noqa: PLC0415

    at = kept.evaluate(body)
    d = np.linalg.norm(points - at, axis=1)
    keep = d <= closest.distance + slack
    pick = lambda a, b: np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
    return SurfacePoints(pick(kept.triangle, closest.triangle), pick(kept.bary, closest.bary),
                         pick(at, closest.point), np.where(keep, d, closest.distance), pick(kept.face, closest.face))


def body_parts(source: Character) -> np.ndarray:
    """(t,) int: the dominant joint of each body triangle's first corner."""
    skin = source.skinned.skin
    dominant = skin.indices[np.arange(len(skin.indices)), np.argmax(skin.weights, axis=1)]
    return dominant[source.mesh.triangles[:, 0]]


def run(group: str, targets: list[str], n_frames: int, modes: list[str], methods: list[str], extra: dict,
        authored: bool = False):
    names, source_name = GROUPS[group]
    from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415

    def garment_at(n, frame):
        return load_mesh(ASSETS / "garments" / f"{n}.usdc", f"/Garment/{n.capitalize()}", frame)

    meshes, weights = map(list, zip(*(garment_at(n, 1) for n in names)))
    source = Character(source_name)
    if authored:  # the sample's own four poses (modelled per pose, not an animation)
        times = [1.0, 2.0, 3.0, 4.0]
        garment_poses = [[garment_at(n, f)[0] for n in names] for f in (1, 2, 3, 4)]
        n_frames = 4
    else:
        times = list(np.linspace(1.0, 4.0, n_frames))
        garment_poses = rigged_sequence(meshes, source, times)
    src_bodies = [source.body(t) for t in times]
    parts = body_parts(source)
    merged0 = Mesh.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    ring = one_ring_stencils(merged0)
    # the source's own motion and its binding per frame (for the transported motion)
    src_points = [np.concatenate([m.points for m in pose]) for pose in garment_poses]
    src_bind = [closest_points(b, p) for b, p in zip(src_bodies, src_points)]
    part_change = [parts[src_bind[k].triangle] != parts[src_bind[k + 1].triangle] for k in range(n_frames - 1)]
    src_height = float(np.ptp(src_bodies[0].points[:, 1]))
    src_jerk = np.stack([np.linalg.norm(src_points[k + 1] - 2 * src_points[k] + src_points[k - 1], axis=1)
                         for k in range(1, n_frames - 1)]) / src_height * 100
    src_jerk_p99, src_jerk_max = float(np.percentile(src_jerk, 99)), float(src_jerk.max())
    rows = []
    for target in targets:
        tgt = Character(target)
        tgt_bodies = [tgt.body(t) for t in times]
        height = float(np.ptp(tgt_bodies[0].points[:, 1]))
        reference = None
        for mode in modes:
            for method in methods:
                opts = RefitOptions(mode="full", resolve_intersections=True, **extra) if mode == "full+post" \
                    else RefitOptions(mode=mode, resolve_intersections=False, **extra)  # the post-pass is on by default
                kept = None
                points, seconds, residual_p95, gap_err, new_inside = [], [], [], [], []
                _forget_body_poses()  # every method timed cold: each frame a body pose not seen before
                for k in range(n_frames):
                    t0 = time.perf_counter()
                    pose = garment_poses[k]
                    binding = kept if method == "kept" else None
                    if method.startswith("near") and kept is not None:
                        binding = near_binding(kept, src_bind[k], src_bodies[k], src_points[k],
                                               float(method.split(":")[1]) * opts.relax_length
                                               * src_bodies[k].bbox_diagonal())
                    r = GarmentRefitter(pose if len(pose) > 1 else pose[0], src_bodies[k], opts,
                                        tightness=weights if len(pose) > 1 else weights[0], binding=binding)
                    if method != "per_frame" and kept is None:
                        kept = r.binding
                    x = r.refit(tgt_bodies[k]).points
                    seconds.append(time.perf_counter() - t0)
                    points.append(x)
                    residual_p95.append(float(np.percentile(affine_residuals(merged0.points, x, ring), 95)))
                    gap_err.append(float(np.mean(np.abs(closest_points(tgt_bodies[k], x).distance
                                                        - src_bind[k].distance))))
                    new_inside.append(float(100 * np.mean(points_inside(tgt_bodies[k], x)
                                                          & ~points_inside(src_bodies[k], src_points[k]))))
                pops = np.stack([popping(np.stack(points[k:k + 2]), np.stack(src_points[k:k + 2]), src_bind[k],
                                         np.stack([b.points for b in src_bodies[k:k + 2]]),
                                         np.stack([b.points for b in tgt_bodies[k:k + 2]]), source.mesh.triangles)
                                 for k in range(n_frames - 1)]) / height * 100
                # jumps show as acceleration: the second difference over frames, against the
                # source garment's own (scaled to the target's height)
                jerk = np.stack([np.linalg.norm(points[k + 1] - 2 * points[k] + points[k - 1], axis=1)
                                 for k in range(1, n_frames - 1)]) / height * 100
                jumps = pops > POP_PERCENT
                changed = np.stack(part_change)
                row = {"garment": group, "target": target, "mode": mode, "method": method, "frames": n_frames,
                       "pop_p99": float(np.percentile(pops, 99)), "pop_max": float(pops.max()),
                       "popping_vertices_per_frame": float(jumps.sum(axis=1).mean()),
                       "popping_with_part_change_pct": float(100 * (jumps & changed).sum() / max(jumps.sum(), 1)),
                       "part_changes_per_frame": float(changed.sum(axis=1).mean()),
                       "jerk_p99": float(np.percentile(jerk, 99)), "jerk_max": float(jerk.max()),
                       "source_jerk_p99": src_jerk_p99, "source_jerk_max": src_jerk_max,
                       "nonaffine_p95": float(np.mean(residual_p95)), "gap_err_mean": float(np.mean(gap_err)),
                       "new_inside_pct_max": float(np.max(new_inside)),
                       "seconds_per_frame": float(np.mean(seconds[1:]))}
                if method == "per_frame":
                    reference = points
                if reference is not None:
                    d = np.stack([np.linalg.norm(a - b, axis=1) for a, b in zip(points, reference)]) / height * 100
                    row["to_per_frame_mean"], row["to_per_frame_max"] = float(d.mean()), float(d.max())
                rows.append(row)
                print(f"{group:14s} -> {target:12s} {mode:9s} {method:9s} pop p99 {row['pop_p99']:.3f} "
                      f"max {row['pop_max']:.2f} % | jerk p99 {row['jerk_p99']:.3f} max {row['jerk_max']:.2f} "
                      f"(source {src_jerk_p99:.3f} / {src_jerk_max:.2f}) | popping/frame {row['popping_vertices_per_frame']:.1f} "
                      f"({row['popping_with_part_change_pct']:.0f} % changed part) | nonaff p95 "
                      f"{row['nonaffine_p95']:.4f} | {row['seconds_per_frame']:.2f} s/frame", flush=True)
    return rows


def table(info) -> str:
    out = [f"Popping on the sample sequence, {info['date']}, {info['machine']}: {info['frames']} frames over the four "
           "key poses, source garment posed by its rig (weights transferred, LBS). Popping = |refit's frame-to-frame "
           "motion − the source's, transported| in % of the target's height.", "",
           "| garment | target | mode | binding | pop p99 % | pop max % | jerk p99 / max % (source's) | popping vertices / frame | of them part changes % "
           "| part changes / frame | to per-frame refit mean / max % | non-affine p95 | gap error cm | new inside % max | "
           "s / frame |",
           "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in info["rows"]:
        to = f"{r['to_per_frame_mean']:.3f} / {r['to_per_frame_max']:.2f}" if "to_per_frame_mean" in r else "–"
        out.append(f"| {r['garment']} | {r['target']} | {r['mode']} | {r['method']} | {r['pop_p99']:.3f} | "
                   f"{r['pop_max']:.2f} | {r['jerk_p99']:.3f} / {r['jerk_max']:.2f} ({r['source_jerk_p99']:.3f} / "
                   f"{r['source_jerk_max']:.2f}) | {r['popping_vertices_per_frame']:.1f} | {r['popping_with_part_change_pct']:.0f} | "
                   f"{r['part_changes_per_frame']:.1f} | {to} | {r['nonaffine_p95']:.4f} | {r['gap_err_mean']:.3f} | "
                   f"{r['new_inside_pct_max']:.2f} | {r['seconds_per_frame']:.2f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garments", default="skirt,tshirt+hoodie")
    ap.add_argument("--targets", default="heavy_adult,child")
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--modes", default="full+post,warp")
    ap.add_argument("--methods", default="per_frame,kept")
    ap.add_argument("--authored", action="store_true",
                    help="the sample garments' own four poses instead of the rigged sequence (fit, not popping)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None)
    add_set_option(ap, "a RefitOptions field, e.g. --set gap_reach=0 (repeatable)")
    args = ap.parse_args(argv)
    if args.frames < 3:
        ap.error("--frames: at least 3 (popping needs two steps, jerk three frames)")
    rows = []
    for group in args.garments.split(","):
        rows += run(group, args.targets.split(","), args.frames, args.modes.split(","), args.methods.split(","),
                    parse_refit_options(args.set), args.authored)
    info = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "frames": args.frames, "rows": rows}
    text = table(info)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(info, indent=1))
    if args.markdown:
        Path(args.markdown).write_text(text + "\n")


if __name__ == "__main__":
    main()
