"""A refit does not depend on how finely the garment is meshed.

A garment and its midpoint subdivisions (the same surface; the original vertices kept in
place, so their binding and initial warp are identical) are refit to the same target. At
the original vertices, relax = refit - warp must have the same strength (RMS ratio within
0.8-1.25 of the coarse mesh's) and agree with it (RMS of the difference at most 0.3 of
the coarse relaxation), on a synthetic band and on a sample garment.
"""

from pathlib import Path

import numpy as np

from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.geometry.metrics import panel_affine_deviation
from refit_pipeline.geometry.subdivision import subdivide

from geometry_fixtures import band_garment, body_sphere

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))


def _refits_at_levels(garment, source, target, weights=None, levels=(0, 1, 2), options=None):
    out = []
    for level in levels:
        fine, blend = subdivide(garment, level)
        w = None if weights is None else blend @ weights
        r = GarmentRefitter(fine, source, options or RefitOptions(), tightness=w).refit(target)
        out.append((fine, r))
    return out


def _check_strength_and_agreement(garment, refits):
    n = garment.n_vertices
    coarse = (refits[0][1].points - refits[0][1].warp_points)[:n]
    base = _rms(coarse)
    assert base > 1e-4 * garment.bbox_diagonal()  # there is a relaxation to compare
    for fine, r in refits[1:]:
        assert np.abs(r.warp_points[:n] - refits[0][1].warp_points).max() < 1e-9 * garment.bbox_diagonal()
        relax = (r.points - r.warp_points)[:n]
        strength, agreement = _rms(relax) / base, _rms(relax - coarse) / base
        assert 0.8 <= strength <= 1.25, (fine.n_vertices, strength)
        assert agreement <= 0.3, (fine.n_vertices, agreement)


def _lobed_target(body):
    """A smooth non-affine change of the body: lobes around the equator, a squashed top."""
    p = body.points
    ang = np.arctan2(p[:, 2], p[:, 0])
    r = 1.0 + 0.05 * np.cos(8 * ang) * np.cos(3 * p[:, 1]) + 0.05 * p[:, 1]
    return body.with_points(p * r[:, None] * [1.1, 0.95, 1.0])


def test_synthetic_band_refits_the_same_at_any_density():
    body = body_sphere(64, 32)
    garment = band_garment(n_around=64, n_down=16, panels=3)
    # the coarse band's edges are ~5 % of the body's size: a relaxation length it resolves
    # (the default, 2 %, is for garments meshed like the sample ones, ~0.4 % edges)
    refits = _refits_at_levels(garment, body, _lobed_target(body), options=RefitOptions(relax_length=0.15))
    _check_strength_and_agreement(garment, refits)
    # seam panels stay as close to affine images of their source at every density
    devs = [panel_affine_deviation(fine, r.points).mean() for fine, r in refits]
    warp_devs = [panel_affine_deviation(fine, r.warp_points).mean() for fine, r in refits]
    for dev, warp_dev in zip(devs, warp_devs):
        assert dev <= warp_dev
    assert max(devs) <= 1.25 * min(devs)


def test_sample_skirt_refits_the_same_at_any_density():
    from refit_pipeline.usd.mesh import load_mesh

    skirt, weights = load_mesh(ASSETS / "garments" / "skirt.usdc", "/Garment/Skirt", 1)
    source, _ = load_mesh(ASSETS / "characters" / "adult_female_baked.usdc", "/Character/Body", 1)
    target, _ = load_mesh(ASSETS / "characters" / "heavy_adult_baked.usdc", "/Character/Body", 1)
    refits = _refits_at_levels(skirt, source, target, weights)
    _check_strength_and_agreement(skirt, refits)
    for fine, r in refits:
        assert np.all(np.isfinite(r.points))
        dev = panel_affine_deviation(fine, r.points).mean()
        assert dev <= panel_affine_deviation(fine, r.warp_points).mean()


def test_subdivision_keeps_the_surface_the_original_vertices_and_the_panels():
    garment = band_garment(n_around=20, n_down=5, panels=2)
    fine, blend = subdivide(garment, 2)
    assert fine.n_vertices > 10 * garment.n_vertices
    np.testing.assert_array_equal(fine.points[:garment.n_vertices], garment.points)
    np.testing.assert_allclose(blend @ garment.points, fine.points)
    assert len(np.unique(fine.uv_islands())) == len(np.unique(garment.uv_islands())) == 2
    assert abs(fine.face_areas().sum() / garment.face_areas().sum() - 1) < 0.01


def test_low_poly_skirt_refits_like_its_subdivisions():
    """Edges as long as the relaxation length: looseness lets its loose hem relax as the
    subdivided skirt's does (one reach everywhere, the coarse hem relaxes less)."""
    from refit_pipeline.usd.mesh import load_mesh

    skirt, weights = load_mesh(ASSETS / "garments" / "skirt_lowpoly.usdc", "/Garment/Skirt_lowpoly", 1)
    source, _ = load_mesh(ASSETS / "characters" / "adult_female_baked.usdc", "/Character/Body", 1)
    target, _ = load_mesh(ASSETS / "characters" / "heavy_adult_baked.usdc", "/Character/Body", 1)
    _check_strength_and_agreement(skirt, _refits_at_levels(skirt, source, target, weights))
