"""Factor and solve times of the sample garments' relaxation systems (not part of the tests).

For each garment (or layer group): the factor of its system, and a solve with 1, 3, 8, 24
right-hand sides, through CHOLMOD called directly (`geometry/cholmod.py`: one pass over the
factor for all columns) and through cvxopt's own interface (one pass per column). Each
time is the best of ``--repeat``; the factor stays in cache between repeats, so
these are warm-cache times (inside the refit loop a solve after a rebinding round takes
about twice as long).

Usage::

    python bench/bench_solves.py [--repeat 5] [--json docs/bench_solves.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.geometry import cholmod
from refit_pipeline.geometry.solver import SPDSolver
from refit_pipeline.usd.mesh import load_mesh

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"
GROUPS = {"tshirt+hoodie": ("tshirt", "hoodie"), "hoodie": ("hoodie",), "jeans": ("jeans",), "skirt": ("skirt",)}
SOURCE = {"skirt": "adult_female"}
COLUMNS = (1, 3, 8, 24)


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def system_of(names) -> tuple[object, int]:
    """The refit's augmented system (scipy sparse) and its garment unknowns."""
    meshes, weights = zip(*[load_mesh(ASSETS / "garments" / f"{n}.usdc", f"/Garment/{n.capitalize()}", 1)
                            for n in names])
    body = load_mesh(ASSETS / "characters" / f"{SOURCE.get(names[0], 'adult_male')}_baked.usdc",
                     "/Character/Body", 1)[0]
    refitter = GarmentRefitter(list(meshes), body, RefitOptions(), tightness=list(weights))
    return refitter.system, refitter.garment.n_vertices


def measure(system, repeat: int) -> dict:
    row = {"unknowns": int(system.shape[0])}
    kept = list(cholmod._LIBRARY)
    for way, library in (("direct", kept), ("cvxopt", [None])):
        cholmod._LIBRARY[:] = library  # None: cvxopt's own interface
        try:
            row[f"{way}_factor_s"] = best(lambda: SPDSolver(system, backend="cvxopt"), repeat)
            solver = SPDSolver(system, backend="cvxopt")
            rng = np.random.default_rng(0)
            for k in COLUMNS:
                b = rng.normal(size=(system.shape[0], k))
                row[f"{way}_solve_{k}_s"] = best(lambda: solver.solve(b), repeat)
        finally:
            cholmod._LIBRARY[:] = kept
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if cholmod.library() is None:
        print("CHOLMOD cannot be called directly here: only cvxopt's interface is measured")
    rows = {}
    for label, names in GROUPS.items():
        system, _ = system_of(names)
        rows[label] = measure(system, args.repeat)
    head = "| system | unknowns | factor direct / cvxopt | " + " | ".join(
        f"{k} column{'s' if k > 1 else ''} direct / cvxopt" for k in COLUMNS) + " |"
    print(f"Relaxation systems of the sample garments, frame 1, best of {args.repeat} (ms):\n")
    print(head)
    print("| --- | ---: | ---: | " + " | ".join("---:" for _ in COLUMNS) + " |")
    for label, r in rows.items():
        cells = [f"{1e3 * r[f'direct_solve_{k}_s']:.0f} / {1e3 * r[f'cvxopt_solve_{k}_s']:.0f}" for k in COLUMNS]
        print(f"| {label} | {r['unknowns']:,} | {1e3 * r['direct_factor_s']:.0f} / {1e3 * r['cvxopt_factor_s']:.0f} | "
              + " | ".join(cells) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "repeat": args.repeat,
                                               "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
