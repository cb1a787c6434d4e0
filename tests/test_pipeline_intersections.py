"""The intersection post-pass through the one-off `refit` command, on the sample assets."""

import subprocess
import sys
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"


def _refit(tmp_path, flag):
    out = tmp_path / f"jeans_{flag.strip('-')}.usda"
    cmd = [sys.executable, "-m", "refit_pipeline", "-q", "refit",
           "--source", f"{ASSETS / 'characters/adult_male_baked.usdc'}:/Character/Body",
           "--target", f"{ASSETS / 'characters/heavy_adult_baked.usdc'}:/Character/Body",
           "--garment", f"{ASSETS / 'garments/jeans.usdc'}:/Garment/Jeans",
           "-o", str(out), "--frames", "4", "--progress", "none", flag]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out


def test_post_pass_removes_new_intersections_in_the_seated_pose(tmp_path):
    from refit_pipeline.geometry.rays import points_inside
    from refit_pipeline.usd.mesh import load_mesh

    body, _ = load_mesh(ASSETS / "characters/heavy_adult_baked.usdc", "/Character/Body", 4)
    src_body, _ = load_mesh(ASSETS / "characters/adult_male_baked.usdc", "/Character/Body", 4)
    src_jeans, _ = load_mesh(ASSETS / "garments/jeans.usdc", "/Garment/Jeans", 4)
    tucked = points_inside(src_body, src_jeans.points)
    counts = {}
    for flag in ("--no-resolve-intersections", "--resolve-intersections"):
        out = _refit(tmp_path, flag)
        refit, _ = load_mesh(out, "/Garment/Jeans", 4, uv=None, tightness=None)
        assert np.all(np.isfinite(refit.points))
        counts[flag] = int((points_inside(body, refit.points) & ~tucked).sum())
    # the plain refit leaves some clipping in this pose; the post-pass removes most of it
    assert counts["--no-resolve-intersections"] > 50
    assert counts["--resolve-intersections"] < 0.4 * counts["--no-resolve-intersections"]


def test_post_pass_stops_once_only_vertices_left_for_a_simulator_remain():
    """Seated jeans on the child: thigh vertices squeezed between the legs cannot be pushed out
    within the longest push; once they are all that is left, no further round can move anything."""
    from refit_pipeline import GarmentRefitter, RefitOptions
    from refit_pipeline.geometry.collisions import resolve_intersections
    from refit_pipeline.usd.mesh import load_mesh

    jeans, tightness = load_mesh(ASSETS / "garments/jeans.usdc", "/Garment/Jeans", 4)
    src = load_mesh(ASSETS / "characters/adult_male_baked.usdc", "/Character/Body", 4)[0]
    child = load_mesh(ASSETS / "characters/child_baked.usdc", "/Character/Body", 4)[0]
    refitter = GarmentRefitter(jeans, src, RefitOptions(resolve_intersections=False), tightness=tightness)
    points = refitter.refit(child).points  # the loop's output: the post-pass runs by hand below
    fixed, report = resolve_intersections(refitter, points, child, rounds=6)
    assert report.inside_after > 0 and report.rounds < 6
    more, report_more = resolve_intersections(refitter, points, child, rounds=12)
    np.testing.assert_array_equal(more, fixed)
    assert report_more == report
