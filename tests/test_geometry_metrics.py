import numpy as np

from refit_pipeline.geometry.metrics import (
    area_distortion,
    dihedral_change,
    edge_length_distortion,
    gap_change,
    laplacian_growth,
    panel_affine_deviation,
)

from geometry_fixtures import band_garment, body_sphere


def test_metrics_vanish_for_identity_and_see_real_changes():
    g = band_garment(panels=3)
    for f in (edge_length_distortion, area_distortion, dihedral_change):
        assert np.abs(f(g, g.points)).max() < 1e-9
    assert np.abs(panel_affine_deviation(g, g.points)).max() < 1e-9
    # uniform scaling by 2: every edge +100 %, area +300 %, no bending, panels affine
    s = g.points * 2.0
    np.testing.assert_allclose(edge_length_distortion(g, s), 1.0)
    np.testing.assert_allclose(area_distortion(g, s), 3.0)
    assert dihedral_change(g, s).max() < 1e-6
    assert panel_affine_deviation(g, s).max() < 1e-9
    # a bump bends the surface and breaks the panel's affinity
    bumped = g.points.copy()
    bumped[5] *= 1.3
    assert dihedral_change(g, bumped).max() > 5.0
    # the bump is a spike of the vertex against its neighbours; scale and rotation are not
    assert np.abs(laplacian_growth(g, s)).max() < 1e-9
    c, sn = np.cos(0.7), np.sin(0.7)
    assert np.abs(laplacian_growth(g, g.points @ np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]]))).max() < 1e-9
    growth = laplacian_growth(g, bumped)
    assert np.argmax(growth) == 5 and growth[5] > 0.2
    assert panel_affine_deviation(g, bumped).max() > 1e-3


def test_gap_change_zero_for_same_body_and_offset_for_inflated():
    body = body_sphere(24, 12)
    g = band_garment(gap=0.05)
    assert gap_change(g, g.points, body, body).max() < 1e-9
    inflated = body.with_points(body.points * 1.02)
    assert gap_change(g, g.points, body, inflated).mean() > 0.01
