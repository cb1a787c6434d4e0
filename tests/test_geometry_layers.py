"""Layer stacks (refit_pipeline.geometry.layers): heights measured on the inner layer's surface."""

import numpy as np
import pytest

from refit_pipeline import GarmentRefitter, Mesh, RefitOptions
from refit_pipeline.geometry.collisions import resolve_intersections
from refit_pipeline.geometry.util import row_dots

from geometry_fixtures import band_garment, body_sphere

BODY = body_sphere(32, 16)
LOOP = RefitOptions(resolve_intersections=False)


def _reversed_faces(mesh: Mesh) -> Mesh:
    """The same surface with every face's corners in the other order (normals flipped)."""
    starts = np.concatenate([[0], np.cumsum(mesh.face_vertex_counts)[:-1]])
    idx = np.concatenate([mesh.face_vertex_indices[s:s + c][::-1] for s, c in zip(starts, mesh.face_vertex_counts)])
    return Mesh(mesh.points, mesh.face_vertex_counts, idx, name=mesh.name)


def _layers(flip_inner: bool = False, outer_points=None):
    inner = band_garment(gap=0.03, n_around=44, n_down=12, name="shirt")
    outer = band_garment(gap=0.07, n_around=37, n_down=9, y_range=(-0.4, 0.4), name="jacket")
    if flip_inner:
        inner = _reversed_faces(inner)
    if outer_points is not None:
        outer = outer.with_points(outer_points(outer.points))
    return inner, outer, GarmentRefitter([inner, outer], BODY, LOOP)


@pytest.mark.parametrize("flip_inner", [False, True])
def test_heights_over_the_inner_layer_are_the_gap_between_the_layers(flip_inner):
    """0.04 between bands at 0.03 and 0.07 over the sphere (up to 0.006 more where the inner band's
    flat facets dip under its circle), the normals pointing away from the body whichever way the
    inner layer's faces turn."""
    inner, outer, refitter = _layers(flip_inner)
    (layer,) = refitter.layer_stack()
    np.testing.assert_array_equal(layer.outer, inner.n_vertices + np.arange(outer.n_vertices))
    h = layer.heights(refitter.garment.points)
    assert h.facing.all() and layer.paired.all() and not layer.tucked.any()
    assert np.all((h.height > 0.039) & (h.height < 0.047))
    assert np.all(row_dots(h.normal, h.point) > 0)


def test_a_single_garment_has_no_layers():
    assert GarmentRefitter(band_garment(), BODY, LOOP).layer_stack() == []


def test_partners_move_with_the_layer_under():
    """Heights are measured over each vertex's source partner: scaled about the body's centre the
    group's heights scale alike, and the partners are the inner layer's points scaled."""
    _, _, refitter = _layers()
    (layer,) = refitter.layer_stack()
    first = layer.heights(refitter.garment.points)
    moved = layer.heights(refitter.garment.points * 1.05)
    np.testing.assert_allclose(moved.height, 1.05 * first.height, rtol=1e-9)
    np.testing.assert_allclose(moved.point, 1.05 * first.point, rtol=0, atol=1e-12)


def test_sunk_vertices_are_below_and_tucked_ones_are_left_under():
    """Outer vertices under the inner layer in the source are tucked: the post-pass leaves them
    under it and lifts the ones that sank only in the refit."""
    tucked_rows = slice(0, 37)  # the jacket's first row starts under the shirt

    def tuck(p):
        p = p.copy()
        p[tucked_rows] *= 0.94
        return p

    inner, outer, refitter = _layers(outer_points=tuck)
    (layer,) = refitter.layer_stack()
    assert layer.tucked[tucked_rows].all() and not layer.tucked[37:].any()
    pts = refitter.refit(BODY).points.copy()
    sink = inner.n_vertices + np.arange(37 * 4, 37 * 6)  # two middle rows sink under the shirt
    pts[sink] *= 0.955
    h = layer.heights(pts)
    assert np.all(h.height[sink - inner.n_vertices] < 0) and layer.paired.all()
    fixed, report = resolve_intersections(refitter, pts, BODY, rounds=8)
    assert report.layer_before >= len(sink) and report.layer_after == 0
    after = layer.heights(fixed)
    assert np.all(after.height[sink - inner.n_vertices] > 0)
    assert np.all(after.height[tucked_rows] < 0)


def test_sunk_vertices_are_lifted_straight_up_not_onto_their_partners():
    """The post-pass lifts an outer vertex along the inner layer's normal: its offset along the
    layer from its partner point stays (lifted onto the partner, a vertex flagged in one frame and
    not the next would jump sideways by that offset)."""
    inner, outer, refitter = _layers()
    (layer,) = refitter.layer_stack()
    pts = refitter.refit(BODY).points.copy()
    sink = inner.n_vertices + np.arange(37 * 4, 37 * 6)
    turn = np.deg2rad(0.6)  # about 3 mm around the sphere, a quarter of the longest push
    c, s = np.cos(turn), np.sin(turn)
    pts[sink] = pts[sink] @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T * 0.955
    before = layer.heights(pts)
    rows = sink - inner.n_vertices
    assert np.all(before.height[rows] < 0) and np.all(before.lateral[rows] > 0.002)
    fixed, report = resolve_intersections(refitter, pts, BODY, rounds=8)
    after = layer.heights(fixed)
    assert report.layer_after == 0 and np.all(after.height[rows] > 0)
    np.testing.assert_allclose(after.lateral[rows], before.lateral[rows], rtol=0.25)
