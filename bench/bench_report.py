"""Benchmark `refit-pipeline report` on the sample refits, and make the README's report pictures.

Refits configs/sample.yaml first when its outputs are missing or stale (like `make demo`),
then times the report (every garment x target x frame: 96 refits, 3 pictures each) and
its parts, and writes:

- the "Visual report" section of docs/BENCHMARKS.md
- docs/report_sheet.png: the detail sheet of the report's worst refit
- docs/report_page.png: the top of the page as Chromium shows it (headless screenshot)

    python bench/bench_report.py [--report-dir out/sample_report] [--no-pictures]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from _report import update_section  # noqa: E402

CONFIG = ROOT / "configs" / "sample.yaml"


def _time(fn, repeat=5):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def render_costs() -> dict[str, float]:
    """Seconds for the pieces of one refit's pictures (tshirt on child, frame 1), best of 5."""
    import numpy as np

    from bench_sample_refits import body, garment
    from refit_pipeline.render import RayScene, save_png
    from refit_pipeline.report.gltf import Shape, glb, payload_script

    b = body("child", 1)
    g, _ = garment("tshirt", 1)
    colors = np.random.default_rng(0).random((len(g.points), 3))
    meshes = [(b.points, b.triangles, (0.9, 0.7, 0.6)), (g.points, g.triangles, colors)]
    scene = RayScene(meshes)
    small = scene.render("front", 140, 280)
    large = scene.render("front", 200, 400)
    out = Path(tempfile.mkdtemp()) / "x.png"
    return {
        "bvh build (body 26.7k + garment tris)": _time(lambda: RayScene(meshes)),
        "one view 140x280 (tile)": _time(lambda: scene.render("front", 140, 280)),
        "one view 200x400 (sheet)": _time(lambda: scene.render("side", 200, 400)),
        "png encode 424x280 tile": _time(lambda: save_png(np.concatenate([small] * 3, axis=1), str(out), optimize=False)),
        "png encode 624x1702 sheet": _time(lambda: save_png(np.concatenate([np.concatenate([large] * 3, 1)] * 4, 0),
                                                            str(out), optimize=False)),
        "3D view payload, garment (glb + gzip + base64, 1 frame with colours)": _time(
            lambda: payload_script("k", glb(g.triangles, [Shape("1", g.points, colors)]))),
        "3D view payload, body (1 frame)": _time(lambda: payload_script("k", glb(b.triangles, [Shape("1", b.points)]))),
        "_sizes": (len(b.triangles), len(g.triangles), large.shape),
    }


def ensure_refits() -> float:
    """Run the sample config (skips up-to-date tasks); returns seconds."""
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "refit_pipeline", "-q", "run", str(CONFIG), "--workers", "2",
                    "--progress", "none"], check=True, cwd=ROOT)
    return time.perf_counter() - t


def screenshot(page: Path, png: Path, width=1300, height=1500) -> None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if not browser:
        print("no chromium: skipping the page screenshot")
        return
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--user-data-dir={profile}", f"--window-size={width},{height}", f"--screenshot={png}",
                        page.resolve().as_uri()], check=True, capture_output=True, timeout=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--report-dir", default=str(ROOT / "out" / "sample_report"))
    ap.add_argument("--no-pictures", action="store_true", help="Do not update docs/report_*.png.")
    args = ap.parse_args(argv)
    from refit_pipeline.report import build_report

    refit_s = ensure_refits()
    costs = render_costs()
    sizes = costs.pop("_sizes")
    t = time.perf_counter()
    summary = build_report(CONFIG, args.report_dir)
    total = time.perf_counter() - t
    t = time.perf_counter()
    build_report(CONFIG, args.report_dir, workers=2)
    total2 = time.perf_counter() - t
    out = Path(args.report_dir)
    size_mb = sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 1e6
    size_3d_mb = sum(p.stat().st_size for p in (out / "3d").rglob("*") if p.is_file()) / 1e6
    largest_3d = max(((p.stat().st_size, p) for p in (out / "3d").rglob("*.js")), default=(0, None))
    data = json.loads((out / "report.json").read_text())
    cells = [(g["name"], c) for g in data["garments"] for c in g["cells"] if not c["problem"]]

    worst_g, worst = max(cells, key=lambda gc: gc[1]["severity"])
    if not args.no_pictures:
        from PIL import Image

        shutil.copyfile(out / worst["detail"], ROOT / "docs" / "report_sheet.png")
        screenshot(out / "index.html", ROOT / "docs" / "report_page.png")
        for name in ("report_sheet.png", "report_page.png"):  # committed: spend the time to shrink them
            p = ROOT / "docs" / name
            if p.is_file():
                Image.open(p).convert("RGB").save(p, optimize=True)
    lines = [
        f"`python bench/bench_report.py` on {platform.machine()}, {os.cpu_count()} cores "
        f"({time.strftime('%Y-%m-%d')}). `refit-pipeline report configs/sample.yaml` on the sample refits "
        f"(refit step first: {refit_s:.0f} s, mostly skipped when up to date).",
        "",
        "| | |",
        "| --- | ---: |",
        f"| refits pictured (garment x target x frame) | {summary.refits} |",
        f"| images written (tile and sheet per refit, strips of the worst, players, skinned sheets) | {summary.images} |",
        f"| report wall time, 1 worker | {total:.1f} s |",
        f"| report wall time, `--workers 2` (same bytes) | {total2:.1f} s |",
        f"| of which rendering + PNG encoding | {summary.render_seconds:.1f} s "
        f"({summary.render_seconds / max(summary.refits, 1):.2f} s per refit) |",
        f"| of which reading USD + quality metrics | {total - summary.render_seconds:.1f} s |",
        f"| report size on disk | {size_mb:.1f} MB |",
        f"| of which the 3D views' meshes (`3d/`, loaded on demand) | {size_3d_mb:.1f} MB |",
        f"| largest mesh file (one garment on one target, every frame) | {largest_3d[0] / 1e6:.2f} MB "
        f"(`{largest_3d[1].relative_to(out) if largest_3d[1] else ''}`) |",
        "",
        f"Per picture (best of 5; body {sizes[0]:,} triangles, tshirt {sizes[1]:,}):",
        "",
        "| step | ms |",
        "| --- | ---: |",
        *(f"| {k} | {v * 1e3:.1f} |" for k, v in costs.items()),
        "",
        "Each refit renders 11 views from one BVH (tile: refit + heat map; sheet: 3 views x shaded, gap and "
        "distortion maps); the source views are rendered once per garment and frame and shared by all "
        "targets. One primary ray per pixel, no anti-aliasing. PNGs are written without `optimize` "
        "(4x faster to encode, ~3 % larger). The 3D views' meshes: one file per body (every frame), per garment "
        "its source (every frame) and one per target (every frame, with the heat map), each a binary glTF "
        "(16-bit positions) gzipped into a script (docs/REPORT.md, \"3D views\").",
        "",
        f"Worst refit of this run (first in the report): **{worst_g}** on **{worst['target']}**, frame "
        f"{worst['frame']} ({', '.join(f'{k} {v:.3g}' for k, v in worst['values'].items())}); its sheet is "
        "docs/report_sheet.png.",
    ]
    update_section(ROOT / "docs" / "BENCHMARKS.md", "Visual report", "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
