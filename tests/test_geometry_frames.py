"""Body rotations of the warp (frames.vertex_rotations): exact on rigid turns, robust to folded rings."""

import numpy as np

from refit_pipeline.geometry.frames import _polar_rotation, _svd_rotation, vertex_rotations

from geometry_fixtures import body_sphere, random_rotation


def test_vertex_rotations_of_a_rigid_turn_are_that_turn_at_any_ring_count():
    body = body_sphere(24, 12, radii=(1.0, 1.3, 0.8))
    q = random_rotation(np.random.default_rng(7))
    target = body.with_points(body.points @ q.T + [0.5, -1.0, 2.0])
    for rings in (0, 1, 2):
        np.testing.assert_allclose(vertex_rotations(body, target, rings), np.broadcast_to(q, (body.n_vertices, 3, 3)),
                                   atol=1e-12)


def test_a_folded_ring_does_not_turn_its_neighbours():
    """A body vertex pushed through the surface folds the rings around it: fitted on their own
    they turn by ~50°, fitted with their neighbours' they stay within ~12°."""
    body = body_sphere(24, 12)
    points = body.points.copy()
    points[100] *= -0.2
    target = body.with_points(points)

    def angles(rings):
        r = vertex_rotations(body, target, rings)
        return np.degrees(np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1)))

    assert angles(0).max() > 40 and angles(1).max() < 15


def test_newton_polar_rotation_is_the_kabsch_rotation_on_any_fit():
    """The Newton iteration and the SVD give the same proper rotation maximising tr(R H): on
    near-rotations, random fits, reflections (det < 0), rank-deficient and zero fits."""
    rng = np.random.default_rng(3)
    q = np.stack([random_rotation(rng) for _ in range(200)])
    near = np.swapaxes(q, 1, 2) @ (4 * np.eye(3) + rng.normal(scale=0.5, size=(200, 3, 3)))
    fits = np.concatenate([near, rng.normal(size=(300, 3, 3)), np.zeros((3, 3, 3)),
                           rng.normal(size=(5, 3, 1)) * rng.normal(size=(5, 1, 3))])  # rank 1
    r = _polar_rotation(fits)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    full_rank = np.abs(np.linalg.det(fits)) > 1e-3  # a unique maximiser
    np.testing.assert_allclose(r[full_rank], _svd_rotation(fits[full_rank]), atol=1e-10)
    # R maximises tr(R H): no rotation from the SVD does better, on every fit
    trace = lambda a: np.einsum("gij,gji->g", a, fits)  # noqa: E731
    assert np.all(trace(r) >= trace(_svd_rotation(fits)) - 1e-9)
    # exact on a rotation's own fit: H = Qᵀ scaled gives Q
    np.testing.assert_allclose(_polar_rotation(3.0 * np.swapaxes(q, 1, 2)), q, atol=1e-13)
