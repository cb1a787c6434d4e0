"""Does a refit depend on how finely the garment is meshed? (not part of the tests)

Each sample garment is midpoint-subdivided once and twice (4x and 16x the vertices: the
same surface, the original vertices kept where they are, so their binding and initial
warp are identical) and refit to the same targets with default options. At the original
vertices, relax = refit - warp:

- strength  = RMS(relax at level k) / RMS(relax of the coarse mesh)   (1 = same reach)
- agreement = RMS(relax at level k - relax coarse) / RMS(relax coarse) (0 = same result)

plus non-affine distortion and bending on each level's own mesh, rounds, convergence and
seconds per refit (prepare once per level, then each target).

Usage::

    python bench/bench_resolution.py [--garments skirt,jeans,tshirt] [--targets heavy_adult,child]
        [--levels 0,1,2] [--frame 1] [--json out.json] [--benchmarks docs/BENCHMARKS.md --plot docs/x.png]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from _report import add_set_option, parse_refit_options
from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.geometry import metrics
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.stencils import one_ring_stencils
from refit_pipeline.geometry.subdivision import subdivide

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "sample_assets"
SOURCE = {"tshirt": "adult_male", "hoodie": "adult_male", "jeans": "adult_male", "skirt": "adult_female",
          "tshirt_lowpoly": "adult_male", "skirt_lowpoly": "adult_female"}


def load(path: Path, prim: str, frame: int):
    from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415

    return load_mesh(path, prim, frame)


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def run(garments, targets, levels, frame, options=None):
    rows = []
    for name in garments:
        g0, w0 = load(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame)
        src = load(ASSETS / "characters" / f"{SOURCE[name]}_baked.usdc", "/Character/Body", frame)[0]
        tgts = {t: load(ASSETS / "characters" / f"{t}_baked.usdc", "/Character/Body", frame)[0] for t in targets}
        coarse = {}
        for level in levels:
            g, blend = subdivide(g0, level)
            w = None if w0 is None else blend @ w0
            t0 = time.perf_counter()
            refitter = GarmentRefitter(g, src, options or RefitOptions(), tightness=w)
            prep = time.perf_counter() - t0
            ring = one_ring_stencils(g)
            for t, body in tgts.items():
                t1 = time.perf_counter()
                r = refitter.refit(body)
                secs = time.perf_counter() - t1
                relax = (r.points - r.warp_points)[:g0.n_vertices]
                if level == levels[0]:
                    coarse[t] = relax
                base = rms(coarse[t])
                row = {
                    "garment": name, "target": t, "level": level, "vertices": g.n_vertices,
                    "strength": rms(relax) / base, "agreement": rms(relax - coarse[t]) / base,
                    "relax_rms_cm": rms(relax),
                    "nonaffine_mean": float(affine_residuals(g.points, r.points, ring).mean()),
                    "warp_nonaffine_mean": float(affine_residuals(g.points, r.warp_points, ring).mean()),
                    "bend_mean": float(metrics.dihedral_change(g, r.points).mean()),
                    "rounds": r.iterations, "converged": bool(r.converged),
                    "prepare_s": prep, "refit_s": secs,
                }
                rows.append(row)
                print(f"{name:7s} x{4 ** level:<3d} {g.n_vertices:7d} v -> {t:12s} strength {row['strength']:.3f} "
                      f"agreement {row['agreement']:.3f} relax {row['relax_rms_cm']:.3f} cm "
                      f"nonaff {row['nonaffine_mean']:.4f} (warp {row['warp_nonaffine_mean']:.4f}) "
                      f"bend {row['bend_mean']:.2f} rounds {r.iterations} {'conv' if r.converged else 'CAP'} "
                      f"prep {prep:.2f}s refit {secs:.2f}s", flush=True)
    return rows


def table(info) -> str:
    out = [f"Resolution independence, {info['date']}, {info['machine']}: sample garments (frame {info['frame']}) "
           "and their midpoint subdivisions refit with default options; strength and agreement measured at the "
           "original vertices against the coarse mesh's relaxation (refit - warp).", "",
           "| garment | target | level | vertices | strength | agreement | relax RMS cm | non-affine (warp) | "
           "bending ° | rounds | converged | prepare s | refit s |",
           "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | :---: | ---: | ---: |"]
    for r in info["rows"]:
        out.append(f"| {r['garment']} | {r['target']} | x{4 ** r['level']} | {r['vertices']:,} | {r['strength']:.3f} | "
                   f"{r['agreement']:.3f} | {r['relax_rms_cm']:.3f} | {r['nonaffine_mean']:.4f} "
                   f"({r['warp_nonaffine_mean']:.4f}) | {r['bend_mean']:.2f} | {r['rounds']} | "
                   f"{'yes' if r['converged'] else 'no'} | {r['prepare_s']:.2f} | {r['refit_s']:.2f} |")
    return "\n".join(out)


def plot(info, path, before=None) -> None:
    from _report import pyplot  # noqa: PLC0415

    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), dpi=110)
    keys = sorted({(r["garment"], r["target"]) for r in info["rows"]})
    for g, t in keys:
        sel = [r for r in info["rows"] if r["garment"] == g and r["target"] == t]
        x = [r["vertices"] for r in sel]
        axes[0].plot(x, [r["strength"] for r in sel], "o-", label=f"{g} -> {t}")
        axes[1].plot(x, [r["agreement"] for r in sel], "o-")
    for g, t in sorted({(r["garment"], r["target"]) for r in (before or {}).get("rows", [])}):
        sel = [r for r in before["rows"] if r["garment"] == g and r["target"] == t]
        x = [r["vertices"] for r in sel]
        axes[0].plot(x, [r["strength"] for r in sel], "x--", color="#888888", label=f"{g} -> {t}, before #14")
        axes[1].plot(x, [r["agreement"] for r in sel], "x--", color="#888888")
    axes[0].axhspan(0.8, 1.25, color="#5cb85c", alpha=0.15)
    axes[1].axhspan(0, 0.3, color="#5cb85c", alpha=0.15)
    for ax, title in zip(axes, ["strength (relax / coarse relax)", "disagreement with the coarse refit"]):
        ax.set_xscale("log")
        ax.set_xlabel("garment vertices")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garments", default="skirt,jeans,tshirt")
    ap.add_argument("--targets", default="heavy_adult,child")
    ap.add_argument("--levels", default="0,1,2")
    ap.add_argument("--frame", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--benchmarks", default=None, help="update the '## Resolution independence' section")
    ap.add_argument("--plot", default=None)
    ap.add_argument("--before", default=None, help="a JSON of an earlier run to draw as dashed lines")
    ap.add_argument("--replot", default=None, help="only redraw --plot from this JSON (no refits)")
    add_set_option(ap, "a RefitOptions field, e.g. --set relax_length=0.03 (repeatable)")
    args = ap.parse_args(argv)
    before = json.loads(Path(args.before).read_text()) if args.before else None
    if args.replot:
        plot(json.loads(Path(args.replot).read_text()), args.plot, before)
        return
    extra = parse_refit_options(args.set)
    rows = run(args.garments.split(","), args.targets.split(","), [int(x) for x in args.levels.split(",")],
               args.frame, RefitOptions(**extra))
    info = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "frame": args.frame, "rows": rows}
    text = table(info)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(info, indent=1))
    if args.plot:
        plot(info, args.plot, before)
    if args.benchmarks:
        from _report import update_section  # noqa: PLC0415

        body = text + (f"\n\n![resolution independence]({Path(args.plot).name})" if args.plot else "")
        update_section(Path(args.benchmarks), "Resolution independence", body)


if __name__ == "__main__":
    main()
