"""Body rotations of the warp (frames.vertex_rotations): exact on rigid turns, robust to folded rings."""

import numpy as np

from refit_pipeline.geometry.frames import vertex_rotations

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
