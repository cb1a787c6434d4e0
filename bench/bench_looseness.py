"""Issue #26's goals, per sample garment and per looseness variant (not part of the tests).

Runs the quality bench (``bench_sample_refits.py``: every pose, every other character) once
per variant of the looseness options, and the resolution bench on the low-poly garments,
then prints one table of the issue's goals:

- non-affine p95 of the full method, as a multiple of the warp's (goal: <= 0.25 on loose
  garments, <= 0.5 on tight ones);
- bending p95, as a multiple of the warp's (goal: <= 0.5);
- gap error (mean, cm) of the full method against the baseline variant's (goal on tight
  garments: at most +5 %);
- new inside vertices after the post-pass (goal: 0, mean / max %);
- rounds per refit against the baseline's (goal: at most +20 %);
- strength / agreement of the low-poly skirt's 4x and 16x subdivisions at the original
  vertices (goal: 0.7-1.3 / at most 0.35).

The layered tops are scored per layer (the t-shirt is tight, the hoodie loose).

Usage::

    python bench/bench_looseness.py --out /tmp/loose \\
        --variant off:gap_reach=0 --variant default: --variant c15:gap_reach=1.5 [--frames 1,2,3,4]

The first variant is the baseline. JSONs already in ``--out`` are reused (``--fresh`` re-runs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import bench_resolution
import bench_sample_refits

TIGHT = {"tshirt", "jeans", "tshirt_lowpoly"}  # the rest (hoodie, skirts) are loose
UNITS = ["tshirt", "hoodie", "jeans", "skirt", "tshirt_lowpoly", "skirt_lowpoly"]


def _variant(text: str) -> tuple[str, list[str]]:
    name, _, sets = text.partition(":")
    return name, [s for s in sets.split(",") if s]


def _unit_rows(rows: list[dict], unit: str, mode: str) -> list[dict]:
    """Per-refit figures of one garment: a layer of the tops from its ``parts``, else the group's own."""
    out = []
    for r in rows:
        if r["mode"] != mode:
            continue
        if r["garment"] == unit:
            out.append(r)
        elif unit in r.get("parts", {}):
            out.append({**r, **r["parts"][unit]})
    return out


def _mean(rows: list[dict], key: str) -> float:
    return float(np.mean([r[key] for r in rows])) if rows else float("nan")


def run_variant(out: Path, name: str, sets: list[str], frames: str, fresh: bool) -> dict:
    quality = out / f"{name}.quality.json"
    if fresh or not quality.exists():
        args = ["--frames", frames, "--modes", "warp,full,full+post", "--json", str(quality)]
        for s in sets:
            args += ["--set", s]
        bench_sample_refits.main(args)
    density = out / f"{name}.density.json"
    if fresh or not density.exists():
        args = ["--garments", "skirt_lowpoly,tshirt_lowpoly", "--targets", "heavy_adult,child",
                "--levels", "0,1,2", "--json", str(density)]
        for s in sets:
            args += ["--set", s]
        bench_resolution.main(args)
    return {"quality": json.loads(quality.read_text()), "density": json.loads(density.read_text())}


def density_figures(info: dict, garment: str) -> str:
    rows = [r for r in info["rows"] if r.get("garment") == garment and r.get("level", 0) > 0]
    if not rows:
        return "–"
    st = [r["strength"] for r in rows]
    ag = [r["agreement"] for r in rows]
    return f"{min(st):.2f}-{max(st):.2f} / {min(ag):.2f}-{max(ag):.2f}"


def goal_table(results: dict[str, dict]) -> str:
    names = list(results)
    base = results[names[0]]["quality"]["rows"]
    lines = ["| garment | variant | non-affine p95 × warp | bending p95 × warp | gap err mean cm (× base) | "
             "new inside after post % mean / max | rounds (× base) | density x4,x16 strength / agreement |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for unit in UNITS:
        warp = _unit_rows(base, unit, "warp")
        if not warp:
            continue
        group = unit if unit not in ("tshirt", "hoodie") else "tshirt+hoodie"
        base_full = _unit_rows(base, unit, "full")
        for name in names:
            rows = results[name]["quality"]["rows"]
            full, post = _unit_rows(rows, unit, "full"), _unit_rows(rows, unit, "full+post")
            na = _mean(full, "nonaffine_p95") / _mean(warp, "nonaffine_p95")
            bend = _mean(full, "bend_p95") / _mean(warp, "bend_p95")
            gap = _mean(full, "gap_err_mean")
            rounds = [r["rounds"] for r in results[name]["quality"]["rows"]
                      if r["mode"] == "full" and r["garment"] == group]
            base_rounds = [r["rounds"] for r in base if r["mode"] == "full" and r["garment"] == group]
            goal_na = 0.5 if unit in TIGHT else 0.25
            mark = lambda ok: "" if ok else " ✗"  # noqa: E731
            gap_ratio = gap / _mean(base_full, "gap_err_mean")
            lines.append(
                f"| {unit}{' (tight)' if unit in TIGHT else ''} | {name} | {na:.2f}{mark(na <= goal_na)} | "
                f"{bend:.2f}{mark(bend <= 0.5)} | {gap:.3f} ({gap_ratio:.2f}"
                f"{mark(gap_ratio <= 1.05 or unit not in TIGHT)}) | "
                f"{_mean(post, 'new_inside_pct'):.2f} / {max((r['new_inside_pct'] for r in post), default=0):.2f} | "
                f"{np.mean(rounds):.1f} ({np.mean(rounds) / np.mean(base_rounds):.2f}"
                f"{mark(np.mean(rounds) <= 1.2 * np.mean(base_rounds))}) | "
                f"{density_figures(results[name]['density'], unit) if unit.endswith('_lowpoly') else '–'} |")
    all_rounds = {n: np.mean([r["rounds"] for r in results[n]["quality"]["rows"] if r["mode"] == "full"])
                  for n in names}
    lines.append("")
    lines.append("Rounds per full refit, all garments: " + ", ".join(
        f"{n} {v:.2f} ({v / all_rounds[names[0]]:.2f}x)" for n, v in all_rounds.items()))
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True, help="folder for each variant's JSONs")
    ap.add_argument("--variant", action="append", required=True,
                    help="NAME:OPT=VALUE,OPT=VALUE (repeatable; the first is the baseline)")
    ap.add_argument("--frames", default="1,2,3,4")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--markdown", default=None)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for text in args.variant:
        name, sets = _variant(text)
        results[name] = run_variant(out, name, sets, args.frames, args.fresh)
    table = goal_table(results)
    print(table)
    if args.markdown:
        Path(args.markdown).write_text(table + "\n")


if __name__ == "__main__":
    main()
