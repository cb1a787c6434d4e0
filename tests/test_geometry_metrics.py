import numpy as np

from refit_pipeline.geometry.metrics import (
    area_distortion,
    dihedral_change,
    edge_length_distortion,
    gap_change,
    laplacian_growth,
    panel_affine_deviation,
    popping,
)

from geometry_fixtures import band_garment, body_sphere
from refit_pipeline.geometry.binding import closest_points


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


def test_popping_is_zero_for_a_refit_moving_with_its_inputs_and_sees_a_jump():
    """Popping = |Δx − (Δs − Δb_S + Δb_T)|: zero for the identity refit, zero for a refit that
    follows its target body's motion plus the source garment's own motion against its body
    (here the bodies translate and the garment also slides), and exactly the jump where one
    vertex changes its mind."""
    rng = np.random.default_rng(5)
    body = body_sphere(16, 8)
    garment = band_garment(panels=2)
    g0 = garment.points * 0.6 + [0, 0, 0.1]
    slide = rng.normal(scale=0.01, size=g0.shape)  # the garment's own motion against the body
    src_bodies = np.stack([body.points, body.points + [0.3, 0, 0]])
    src = np.stack([g0, g0 + [0.3, 0, 0] + slide])
    binding = closest_points(body, g0)
    tri = body.triangles
    assert popping(src, src, binding, src_bodies, src_bodies, tri).max() < 1e-12
    # another character (twice the size) walking elsewhere: its refit moves with it, plus the slide
    tgt_bodies = np.stack([body.points * 2.0, body.points * 2.0 + [0, 1, 0]])
    x0 = garment.points * 1.2
    refit = np.stack([x0, x0 + [0, 1, 0] + slide])
    assert popping(refit, src, binding, src_bodies, tgt_bodies, tri).max() < 1e-12
    # but a refit that ignores the slide, or stays behind, pops by exactly that
    np.testing.assert_allclose(popping(np.stack([x0, x0 + [0, 1, 0]]), src, binding, src_bodies, tgt_bodies, tri),
                               np.linalg.norm(slide, axis=1), atol=1e-12)
    jumped = refit.copy()
    jumped[1, 7] += [0.0, 0.0, 0.25]
    p = popping(jumped, src, binding, src_bodies, tgt_bodies, tri)
    np.testing.assert_allclose(p[7], 0.25, atol=1e-12)
    assert np.delete(p, 7).max() < 1e-12
