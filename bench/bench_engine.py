"""Engine speed benchmark: per-stage times and the scale curve (not part of the tests).

Synthetic but body-sized: a 13k-vertex quad ellipsoid "body" (the size of the MakeHuman
body mesh) and tube garments of 5k..200k vertices wrapped around it with their own
tessellation. Target bodies are smooth non-rigid deformations of the source.

Usage::

    python bench/bench_engine.py [--sizes 3000,5000,20000,50000,100000,200000] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from geometry_fixtures import band_garment, body_sphere  # noqa: E402

from refit_pipeline import GarmentRefitter  # noqa: E402
from refit_pipeline.geometry.binding import BodyProximity  # noqa: E402


def body_13k():
    # 116 x 116 lat-long quads ~ 13.3k vertices, ellipsoid of human proportions (cm)
    return body_sphere(n_lon=116, n_lat=117, radii=(30.0, 90.0, 20.0))


def garment_of_size(n: int):
    n_around = int(np.sqrt(n * 4))
    n_down = max(n // n_around, 2)
    g = band_garment(body_radius=1.0, gap=0.02, n_around=n_around, n_down=n_down, y_range=(-0.6, 0.6), panels=4)
    return g.with_points(g.points * [30.0, 90.0, 20.0])


def target_bodies(body, k=3):
    out = []
    for i in range(k):
        p = body.points.copy()
        s = 1.0 + 0.15 * np.sin(p[:, 1] / 40.0 + i)  # belly / chest change with height
        p[:, 0] *= s * (0.9 + 0.1 * i)
        p[:, 2] *= s
        p[:, 1] *= 0.85 + 0.1 * i
        out.append(body.with_points(p))
    return out


def measure(n: int) -> dict:
    """Prepare a garment of about n vertices on the 13k body, refit it to 2 targets."""
    body = body_13k()
    targets = target_bodies(body)
    g = garment_of_size(n)
    GarmentRefitter(garment_of_size(500), body).refit(targets[0])  # imports, first BVH, field cache
    t0 = time.perf_counter()
    refitter = GarmentRefitter(g, body)
    prep = time.perf_counter() - t0
    refitter.refit(targets[0])  # warm the frame-field cache for the source pose
    per_target, iters, conv = [], [], []
    for tb in targets[1:]:
        t1 = time.perf_counter()
        r = refitter.refit(tb)
        per_target.append(time.perf_counter() - t1)
        iters.append(r.iterations)
        conv.append(r.converged)
    return {
        "vertices": g.n_vertices,
        "nnz": int(refitter.system.nnz),
        **{k: round(v, 3) for k, v in refitter.timings.items()},
        "prepare_total": round(prep, 3),
        "per_target": round(float(np.mean(per_target)), 3),
        "per_iteration": round(float(np.mean(per_target)) / max(np.mean(iters), 1), 4),
        "iterations": float(np.mean(iters)),
        "converged": bool(all(conv)),
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="3000,5000,20000,50000,100000,200000")
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None, help="write the table as Markdown here")
    ap.add_argument("--plot", default=None, help="write the scale curve (PNG) here")
    ap.add_argument("--benchmarks", default=None, help="update the '## Engine speed' section of this file")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # child process: one size
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(measure(args.one)))
        return None
    body = body_13k()
    rows = []

    # binding throughput on the 13k body
    rng = np.random.default_rng(0)
    q = body.points[rng.integers(0, body.n_vertices, 50000)] + rng.normal(scale=1.0, size=(50000, 3))
    prox = BodyProximity(body)
    prox.query(q[:100])
    best = np.inf
    for _ in range(5):  # best of 5: one 50k batch takes ~60 ms, within the machine's noise
        t = time.perf_counter()
        prox.query(q)
        best = min(best, time.perf_counter() - t)
    bind_rate = 50000 / best
    print(f"body: {body.n_vertices} vertices, {body.n_faces} faces; binding {bind_rate / 1e6:.2f} M queries/s")

    for n in [int(s) for s in args.sizes.split(",")]:
        # one process per size, so the peak memory figure is that size's own
        proc = subprocess.run([sys.executable, __file__, "--one", str(n)], capture_output=True, text=True, check=True)
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(
            f"{row['vertices']:>7} verts  bind {row['bind']:.3f}s  stencils {row['stencils']:.3f}s  "
            f"assemble {row['assemble']:.3f}s  factor {row['factor']:.3f}s  prepare {row['prepare_total']:.2f}s  "
            f"| per target {row['per_target']:.2f}s ({row['iterations']:.1f} it, {row['per_iteration'] * 1000:.0f} ms/it)"
            f"  converged={row['converged']}  peak {row['peak_mb']:.0f} MB", flush=True
        )
    info = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "binding_queries_per_s": round(bind_rate),
        "rows": rows,
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(info, fh, indent=2)
    table = markdown_table(info)
    print(table)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(table + "\n")
    if args.plot:
        plot_scale(info, args.plot)
    if args.benchmarks:
        sys.path.insert(0, os.path.dirname(__file__))
        from _report import update_section  # noqa: PLC0415

        update_section(Path(args.benchmarks), "Engine speed", table + "\n\n![engine scaling](bench_engine_scale.png)")
    return info


def markdown_table(info) -> str:
    lines = [
        f"Measured {info['date']} on {info['machine']}; binding {info['binding_queries_per_s'] / 1e6:.2f} M "
        "closest-point queries/s on the 13.5k-vertex body (best of 5 batches of 50k).",
        "",
        "| garment vertices | bind | stencils | assemble | factor | prepare total | refit per target | rounds | per round | converged | peak memory |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | :---: | ---: |",
    ]
    for r in info["rows"]:
        lines.append(
            f"| {r['vertices']:,} | {r['bind']:.2f} s | {r['stencils']:.2f} s | {r['assemble']:.2f} s | "
            f"{r['factor']:.2f} s | **{r['prepare_total']:.2f} s** | **{r['per_target']:.2f} s** | "
            f"{r['iterations']:.1f} | {r['per_iteration'] * 1000:.0f} ms | {'yes' if r['converged'] else 'no'} | "
            f"{r.get('peak_mb', float('nan')):.0f} MB |"
        )
    return "\n".join(lines)


def plot_scale(info, path) -> None:
    from _report import pyplot  # noqa: PLC0415

    plt = pyplot()

    n = np.array([r["vertices"] for r in info["rows"]], float)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for key, label in [("prepare_total", "prepare (once per garment pose)"), ("factor", "  of which: factor"),
                       ("per_target", "refit per target")]:
        ax.loglog(n, [r[key] for r in info["rows"]], "o-", label=label)
    ax.loglog(n, n / n[0] * info["rows"][0]["prepare_total"], "k:", lw=1, label="linear")
    ax.set_xlabel("garment vertices")
    ax.set_ylabel("seconds")
    ax.set_title(f"refit engine scaling ({info['machine']})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
