"""Wall time of one-off `refit-pipeline refit` calls, as a TD runs them (not part of the tests).

Each call is a fresh process: interpreter start, imports, USD read, refit of one frame
with the default options, USD write. Also timed: `refit-pipeline --version`-free start-up
(`--help`, imports and click only), so the refit's own share is visible.

Usage::

    python bench/bench_cli.py [--garments skirt,hoodie] [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "sample_assets"
SOURCE = {"skirt": "adult_female", "skirt_lowpoly": "adult_female"}


def wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.decode()[-500:]}")
    return dt


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--garments", default="skirt,tshirt,jeans,hoodie")
    ap.add_argument("--target", default="child")
    ap.add_argument("--frame", default="1")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    exe = [sys.executable, "-m", "refit_pipeline"]
    rows = {"startup (--help)": min(wall(exe + ["--help"]) for _ in range(args.repeat))}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.garments.split(","):
            src = ASSETS / "characters" / f"{SOURCE.get(name, 'adult_male')}.usdc"
            tgt = ASSETS / "characters" / f"{args.target}.usdc"
            cmd = exe + ["-q", "refit", "--source", f"{src}:/Character/Body", "--target", f"{tgt}:/Character/Body",
                         "--garment", f"{ASSETS / 'garments' / f'{name}.usdc'}:/Garment/{name.capitalize()}",
                         "--frames", args.frame, "--progress", "none", "-o", os.path.join(tmp, f"{name}.usdc")]
            rows[name] = min(wall(cmd) for _ in range(args.repeat))
    load = os.getloadavg()[0]
    print(f"one-off CLI wall, best of {args.repeat}, frame {args.frame} to {args.target} (load average {load:.1f}):")
    for k, v in rows.items():
        print(f"  {k:18s} {v:.2f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "load": load, "seconds": rows},
                                              indent=1) + "\n")


if __name__ == "__main__":
    main()
