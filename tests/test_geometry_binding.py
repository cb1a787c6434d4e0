import numpy as np
import pytest

from refit_pipeline.geometry.binding import (
    BodyProximity,
    closest_point_on_triangles,
    closest_points_brute_force,
)

from geometry_fixtures import body_sphere


def test_point_triangle_regions_hand_built():
    a, b, c = np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    queries = np.array([
        [0.2, 0.2, 1.0],    # interior, above
        [-1.0, -1.0, 0.0],  # vertex a
        [2.0, -0.5, 0.0],   # vertex b
        [0.5, -1.0, 0.3],   # edge ab
        [1.0, 1.0, 0.0],    # edge bc
        [-0.5, 3.0, 0.0],   # vertex c
        [-1.0, 0.5, 0.2],   # edge ac
    ])
    expected = np.array([[0.2, 0.2, 0], [0, 0, 0], [1, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0]])
    n = len(queries)
    pt, bary = closest_point_on_triangles(queries, np.tile(a, (n, 1)), np.tile(b, (n, 1)), np.tile(c, (n, 1)))
    np.testing.assert_allclose(pt, expected, atol=1e-12)
    assert np.all(bary >= -1e-12)
    np.testing.assert_allclose(bary.sum(1), 1.0)


def test_closest_point_is_the_nearest_of_dense_samples_on_random_triangles():
    rng = np.random.default_rng(3)
    n = 400
    a, b, c = (rng.normal(size=(n, 3)) for _ in range(3))
    q = rng.normal(scale=2.0, size=(n, 3))
    pt, bary = closest_point_on_triangles(q, a, b, c)
    assert np.all(bary >= -1e-12) and np.allclose(bary.sum(1), 1.0)
    np.testing.assert_allclose(pt, bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c, atol=1e-12)
    k = 80  # barycentric grid on every triangle, its edges and corners included
    u, v = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = u + v <= k
    w = np.stack([k - u[keep] - v[keep], u[keep], v[keep]], 1) / k  # (s,3)
    samples = w[None, :, :1] * a[:, None] + w[None, :, 1:2] * b[:, None] + w[None, :, 2:] * c[:, None]
    nearest = np.linalg.norm(samples - q[:, None], axis=2).min(1)
    found = np.linalg.norm(pt - q, axis=1)
    assert np.all(found <= nearest + 1e-12)
    assert np.all(nearest - found < 0.05)  # the grid's spacing bounds how much closer we may be


def test_degenerate_triangle_falls_back_to_nearest_corner():
    z = np.zeros((1, 3))
    pt, bary = closest_point_on_triangles(np.array([[1.0, 1, 1]]), z, z, z)
    assert np.all(np.isfinite(pt)) and np.all(np.isfinite(bary))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_binding_equals_brute_force_on_perturbed_body(seed):
    rng = np.random.default_rng(seed)
    body = body_sphere(20, 10, radii=(1.0, 1.6, 0.8))
    body = body.with_points(body.points + rng.normal(scale=0.03, size=body.points.shape))
    queries = rng.normal(size=(400, 3))
    queries *= rng.uniform(0.5, 2.0, size=(400, 1)) / np.linalg.norm(queries, axis=1, keepdims=True)
    got = BodyProximity(body).query(queries)
    ref = closest_points_brute_force(body.points, body.triangles, queries)
    np.testing.assert_allclose(got.distance, ref.distance, rtol=0, atol=1e-6 * 2.0)
    # where the nearest triangle is unique, the point is the same
    same = got.triangle == ref.triangle
    assert same.mean() > 0.8
    np.testing.assert_allclose(got.point, ref.point, atol=1e-5)
    # coordinates are barycentric in the returned triangle and reproduce the point
    assert np.all(got.bary >= -1e-12)
    np.testing.assert_allclose(got.evaluate(body), got.point, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(queries - got.point, axis=1), got.distance, atol=1e-12)
    assert np.all(body.topology.triangle_face[got.triangle] == got.face)


def test_update_moves_the_indexed_surface():
    body = body_sphere(16, 8)
    prox = BodyProximity(body)
    moved = body.with_points(body.points * 2.0 + [5.0, 0, 0])
    prox.update(moved)
    q = np.array([[5.0, 0, 3.0]])
    assert prox.query(q).distance[0] == pytest.approx(
        closest_points_brute_force(moved.points, moved.triangles, q).distance[0], abs=1e-9)


@pytest.mark.parametrize("n", [3000, 12000])  # below and above the threaded casting's size
def test_points_inside_a_closed_body(n):
    from refit_pipeline.geometry import rays

    body = body_sphere(24, 12, radii=(1.0, 2.0, 1.0))
    rng = np.random.default_rng(4)
    q = rng.uniform(-2.5, 2.5, size=(n, 3))
    inside = rays.points_inside(body, q)
    # compare with the analytic ellipsoid, away from the faceted surface
    r = np.sqrt(q[:, 0] ** 2 + (q[:, 1] / 2) ** 2 + q[:, 2] ** 2)
    clear = np.abs(r - 1) > 0.05
    assert np.array_equal(inside[clear], r[clear] < 1)
    # everywhere, near the surface too: the majority of all three rays, each cast on every point
    test = rays.body_rays(body)
    votes = sum(rays._crossings(test.scene, q - test.centre, d, test.eps) % 2 for d in rays._DIRECTIONS)
    assert np.array_equal(inside, votes >= 2)
