"""Batch wall time of a config: 1 local worker, N local workers, a Dask cluster on this machine.

Usage::

    .venv/bin/python bench/bench_batch.py [configs/sample.yaml] [--workers 2] [--json docs/bench_batch.json]

Each mode runs ``refit-pipeline run CONFIG --force`` as a fresh process into its own
temporary output directory (process start-up, stage reading and writing included).
The Dask mode starts a real scheduler and N single-threaded worker processes on
127.0.0.1 first (not timed) and runs with ``--executor dask --threads 1``. The script
also checks that the three output trees are byte-identical (``manifest.json`` aside: its
task keys include a hash of the package sources, so an edit made while the benchmark runs
would change them), and records the load average, since other jobs sharing the cores
inflate the figures.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "manifest.json"}


def timed_run(config: str, out: Path, *extra: str) -> float:
    cmd = [sys.executable, "-m", "refit_pipeline", "-q", "run", config, "--force", "--progress", "none",
           "--output-dir", str(out), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(REPO / "configs/sample.yaml"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=str(REPO / "docs/bench_batch.json"))
    args = ap.parse_args()
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.executors.dask import loopback_cluster
    from refit_pipeline.pipeline.plan import make_plan

    n_tasks = len(make_plan(load_config(args.config)).tasks)
    results = {}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
        tmp = Path(tmp)
        results["local, 1 worker"] = timed_run(args.config, tmp / "w1")
        results[f"local, {args.workers} workers"] = timed_run(args.config, tmp / "wn", "--workers", str(args.workers))
        t0 = time.perf_counter()
        with loopback_cluster(n_workers=args.workers, threads_per_worker=1) as address:
            startup = time.perf_counter() - t0
            results[f"dask, {args.workers} worker processes"] = timed_run(
                args.config, tmp / "dask", "--executor", "dask", "--scheduler", address, "--threads", "1")
        trees = [tree(tmp / d) for d in ("w1", "wn", "dask")]
        identical = trees[0] == trees[1] == trees[2]
        differ = sorted(k for k in set().union(*trees) if len({t.get(k) for t in trees}) > 1)
    info = {"config": os.path.relpath(args.config, REPO), "tasks": n_tasks, "cores": os.cpu_count(),
            "machine": platform.machine(), "date": time.strftime("%Y-%m-%d"), "wall_seconds": results,
            "dask_cluster_startup_seconds": startup, "outputs_byte_identical": identical, "differing_files": differ,
            "files_compared": len(trees[0]), "loadavg_1min_before_after": [load_before[0], os.getloadavg()[0]]}
    Path(args.json).write_text(json.dumps(info, indent=2) + "\n")
    print("| mode | wall time | vs 1 worker |\n| --- | ---: | ---: |")
    base = results["local, 1 worker"]
    for mode, sec in results.items():
        print(f"| {mode} | {sec:.1f} s | {base / sec:.2f}x |")
    print(f"\n{n_tasks} tasks, {os.cpu_count()} cores; dask cluster start-up {startup:.1f} s (not timed); "
          f"outputs byte-identical: {identical} ({len(trees[0])} files{'; differ: ' + ', '.join(differ) if differ else ''}); "
          f"load average {load_before[0]:.1f} before, {os.getloadavg()[0]:.1f} after")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
