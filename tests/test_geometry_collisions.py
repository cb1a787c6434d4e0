import numpy as np
import pytest

from refit_pipeline import GarmentRefitter, RefitOptions, refit
from refit_pipeline.geometry.collisions import resolve_intersections
from refit_pipeline.geometry.rays import points_inside

from geometry_fixtures import band_garment, body_sphere

BODY = body_sphere(32, 16)
# the loop alone: these tests run the post-pass on its output themselves
LOOP = RefitOptions(resolve_intersections=False)


def _dented(points, centre, radius, depth):
    """Push garment points near ``centre`` toward the origin (into the body)."""
    d = np.linalg.norm(points - centre, axis=1)
    w = np.clip(1 - d / radius, 0, 1) ** 2
    return points * (1 - depth * w)[:, None], w > 0


def test_post_pass_moves_vertices_out_and_leaves_the_rest():
    g = band_garment(gap=0.03, n_around=60, n_down=14)
    target = BODY.with_points(BODY.points * [1.1, 1.0, 0.95])
    refitter = GarmentRefitter(g, BODY, LOOP)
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
    refitter = GarmentRefitter([inner, outer], BODY, LOOP)
    r = refitter.refit(BODY)
    pts = r.points.copy()
    n_in = inner.n_vertices
    sink = n_in + np.arange(0, 37 * 3)  # first three jacket rows sink under the shirt
    pts[sink] *= (1.0 - 0.06)
    fixed, report = resolve_intersections(refitter, pts, BODY, rounds=8)
    assert report.layer_before > 10 and report.layer_after == 0


def _dented_case(n_around=60, n_down=14):
    g = band_garment(gap=0.03, n_around=n_around, n_down=n_down)
    target = BODY.with_points(BODY.points * [1.1, 1.0, 0.95])
    refitter = GarmentRefitter(g, BODY, LOOP)
    r = refitter.refit(target)
    bad, _ = _dented(r.points, r.points[0], 0.4, 0.12)
    return refitter, target, bad


@pytest.mark.parametrize("keep_columns", [True, False])
def test_pinned_update_solves_exactly_and_keeps_only_the_pinned_block(monkeypatch, keep_columns):
    import scipy.sparse as sp

    import refit_pipeline.geometry.collisions as collisions
    from refit_pipeline.geometry.collisions import PinnedUpdate

    monkeypatch.setattr(collisions, "_BLOCK_BYTES", 1)  # the smallest blocks: several per growth
    if not keep_columns:  # a garment too large for its pinned columns: S and one solve more
        monkeypatch.setattr(collisions, "_COLUMNS_BYTES", 0)

    refitter, _, _ = _dented_case()
    n = refitter.garment.n_vertices
    update = PinnedUpdate(refitter.solver, n)
    rng = np.random.default_rng(0)
    rhs = rng.normal(size=(n, 3))
    pinned = np.zeros(0, dtype=np.int64)
    for grow in (5, 70, 150):  # sets grow round by round (blocks of 8 columns here)
        new = rng.choice(np.setdiff1d(np.arange(n), pinned), grow, replace=False)
        pinned = np.concatenate([pinned, new])
        d = refitter.mass[pinned] * 999.0
        x = update.solve(pinned, d, rhs)
        direct = refitter.factor(refitter.mass + np.bincount(pinned, weights=d, minlength=n)).solve(rhs)
        np.testing.assert_allclose(x, direct, rtol=1e-7, atol=1e-9 * np.abs(direct).max())
        assert update.s.shape == (pinned.size, pinned.size)
        if keep_columns:
            assert update.columns.shape == (n, pinned.size)
        else:  # memory: the k x k block only, no array with a row per garment vertex
            assert not any(isinstance(v, np.ndarray) and v.shape and v.shape[0] == n for v in vars(update).values())
    assert sp.issparse(refitter.system)


def test_refactoring_past_the_low_rank_limit_gives_the_same_result(monkeypatch):
    import refit_pipeline.geometry.collisions as collisions

    refitter, target, bad = _dented_case()
    monkeypatch.setattr(collisions, "MAX_LOW_RANK", 10 ** 6)  # updates of the refit's factor only
    low_rank, report = resolve_intersections(refitter, bad, target)
    monkeypatch.setattr(collisions, "MAX_LOW_RANK", 3)  # every round past the limit: refactor then update
    refactored, report2 = resolve_intersections(refitter, bad, target)
    assert report.moved > 3 and report2.moved == report.moved
    np.testing.assert_allclose(refactored, low_rank, atol=1e-8)


def test_happy_path_does_no_work_beyond_one_inside_test():
    g = band_garment(gap=0.03, n_around=40, n_down=10)
    refitter = GarmentRefitter(g, BODY, LOOP)
    r = refitter.refit(BODY)
    assert not points_inside(BODY, r.points).any()
    out, report = resolve_intersections(refitter, r.points, BODY)
    np.testing.assert_array_equal(out, r.points)
    assert (report.inside_before, report.rounds, report.moved) == (0, 0, 0)
    assert getattr(refitter, "_inside_source", None) is None  # the source was never ray-cast
