import numpy as np

from refit_pipeline import GarmentRefitter, RefitOptions, refit
from refit_pipeline.geometry.collisions import resolve_intersections
from refit_pipeline.geometry.rays import points_inside

from geometry_fixtures import band_garment, body_sphere

BODY = body_sphere(32, 16)


def _dented(points, centre, radius, depth):
    """Push garment points near ``centre`` toward the origin (into the body)."""
    d = np.linalg.norm(points - centre, axis=1)
    w = np.clip(1 - d / radius, 0, 1) ** 2
    return points * (1 - depth * w)[:, None], w > 0


def test_post_pass_moves_vertices_out_and_leaves_the_rest():
    g = band_garment(gap=0.03, n_around=60, n_down=14)
    target = BODY.with_points(BODY.points * [1.1, 1.0, 0.95])
    refitter = GarmentRefitter(g, BODY)
    r = refitter.refit(target)
    bad, touched = _dented(r.points, r.points[0], 0.4, 0.12)
    assert points_inside(target, bad).sum() > 10
    fixed, report = resolve_intersections(refitter, bad, target)
    assert report.inside_before > 10 and report.inside_after == 0
    assert not points_inside(target, fixed).any()
    # the change is local: vertices far from the dent move far less than the dent did
    moved = np.linalg.norm(fixed - bad, axis=1)
    far = np.linalg.norm(r.points - r.points[0], axis=1) > 0.6
    assert moved[far].max() < 0.25 * moved.max()
    assert np.all(np.isfinite(fixed))


def test_tucked_vertices_stay_tucked():
    g = band_garment(gap=0.03, n_around=40, n_down=10)
    pts = g.points.copy()
    tucked = np.arange(5)
    pts[tucked] *= 0.9  # inside the source body already (a tucked belt)
    g = g.with_points(pts)
    r = refit(g, BODY, BODY, RefitOptions(resolve_intersections=True))
    assert r.intersections is not None
    np.testing.assert_allclose(r.points[tucked], pts[tucked], atol=1e-6)
    assert points_inside(BODY, r.points[tucked]).all()


def test_outer_layer_pushed_back_above_the_inner_one():
    inner = band_garment(gap=0.03, n_around=44, n_down=12, name="shirt")
    outer = band_garment(gap=0.07, n_around=37, n_down=9, y_range=(-0.4, 0.4), name="jacket")
    refitter = GarmentRefitter([inner, outer], BODY)
    r = refitter.refit(BODY)
    pts = r.points.copy()
    n_in = inner.n_vertices
    sink = n_in + np.arange(0, 37 * 3)  # first three jacket rows sink under the shirt
    pts[sink] *= (1.0 - 0.06)
    fixed, report = resolve_intersections(refitter, pts, BODY, rounds=8)
    assert report.layer_before > 10 and report.layer_after == 0
