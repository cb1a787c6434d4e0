"""The small shared helpers (geometry.util, binding.body_proximity / BodyProximity.follow): exact identities on tiny cases."""

import numpy as np

from refit_pipeline.geometry.binding import BodyProximity, body_proximity
from refit_pipeline.geometry.util import row_dots, row_lengths, unitize

from geometry_fixtures import body_sphere


def test_unitize_makes_rows_unit_and_spares_a_zero_row():
    v = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [0.0, -2.0, 0.0]])
    out = unitize(v, 1e-300)
    np.testing.assert_array_equal(out, [[0.6, 0.8, 0.0], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    assert not np.isnan(out).any()
    np.testing.assert_array_equal(v[0], [3.0, 4.0, 0.0])  # a new array: the input is unchanged


def test_unitize_divides_a_row_shorter_than_the_floor_by_the_floor():
    v = np.array([[0.5, 0.0, 0.0], [0.0, 4.0, 0.0]])
    np.testing.assert_array_equal(unitize(v, 1.0), [[0.5, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_unitize_in_place_is_the_written_out_expression_bit_for_bit():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(200, 3)) * rng.uniform(1e-6, 1e6, size=(200, 1))
    expected = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
    assert np.array_equal(unitize(v, 1e-300), expected)
    w = v.copy()
    assert unitize(w, 1e-300, out=w) is w
    assert np.array_equal(w, expected)


def test_row_dots_is_the_explicit_sum_on_integers():
    a = np.array([[1, 2, 3], [-4, 0, 5], [0, 0, 0]])
    b = np.array([[4, -5, 6], [7, 8, 9], [1, 1, 1]])
    np.testing.assert_array_equal(row_dots(a, b), [1 * 4 - 2 * 5 + 3 * 6, -4 * 7 + 5 * 9, 0])
    np.testing.assert_array_equal(row_dots(a, b), (a * b).sum(axis=1))


def test_row_dots_and_lengths_are_the_einsum_forms_bit_for_bit():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 100, 3))
    assert np.array_equal(row_dots(a, b), np.einsum("ij,ij->i", a, b))
    assert np.array_equal(row_lengths(a), np.sqrt(np.einsum("ij,ij->i", a, a)))
    np.testing.assert_array_equal(row_lengths(np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])), [5.0, 0.0])


def test_body_proximity_reuses_the_callers_index_or_builds_one():
    body = body_sphere(8, 4)
    mine = BodyProximity(body)
    assert body_proximity(body, mine) is mine
    built = body_proximity(body)
    assert isinstance(built, BodyProximity) and built is not mine
    np.testing.assert_array_equal(built.query(body.points[:3] * 1.1).triangle, mine.query(body.points[:3] * 1.1).triangle)


def test_follow_builds_once_then_moves_the_index_with_the_pose():
    body = body_sphere(8, 4)
    first = BodyProximity.follow(None, body)
    moved = body.with_points(body.points * 2.0)
    assert BodyProximity.follow(first, moved) is first
    q = body.points[:5] * 2.5
    np.testing.assert_allclose(first.query(q).distance, BodyProximity(moved).query(q).distance, rtol=0, atol=1e-12)
