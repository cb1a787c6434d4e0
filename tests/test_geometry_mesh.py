import subprocess
import sys

import numpy as np
import pytest

from refit_pipeline import Mesh
from refit_pipeline.errors import ConnectivityMismatchError, TopologyError
from refit_pipeline.geometry import check_same_connectivity

from geometry_fixtures import band_garment, body_sphere


def test_mixed_polygons_triangulate_to_fans():
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0], [1.5, 2, 0], [3, 0, 0]], float)
    # a quad, a pentagon and a triangle
    m = Mesh(pts, [4, 5, 3], [0, 1, 2, 3, 1, 4, 5, 6, 2, 4, 7, 5])
    assert m.triangles.shape == (2 + 3 + 1, 3)
    assert list(m.topology.triangle_face) == [0, 0, 1, 1, 1, 2]
    # fan triangles cover the polygon area exactly (planar, convex here)
    tri_area = 0.5 * np.linalg.norm(np.cross(pts[m.triangles[:, 1]] - pts[m.triangles[:, 0]],
                                             pts[m.triangles[:, 2]] - pts[m.triangles[:, 0]]), axis=1)
    np.testing.assert_allclose(np.bincount(m.topology.triangle_face, tri_area), m.face_areas())
    assert m.vertex_areas().sum() == pytest.approx(m.face_areas().sum())


@pytest.mark.parametrize(
    "counts, indices, message",
    [
        ([4], [0, 1, 2], "faceVertexCounts sum to 4"),
        ([2, 2], [0, 1, 1, 2], "at least 3"),
        ([3], [0, 1, 9], "outside 0..3"),
        ([], [], "no faces"),
    ],
)
def test_bad_topology_is_a_clear_error(counts, indices, message):
    with pytest.raises(TopologyError, match=message):
        Mesh(np.zeros((4, 3)), counts, indices, name="shirt")


def test_non_finite_points_are_refused():
    pts = np.zeros((3, 3))
    pts[1, 2] = np.nan
    with pytest.raises(TopologyError, match="point 1 is not finite"):
        Mesh(pts, [3], [0, 1, 2])


def test_connectivity_mismatch_names_both_bodies():
    a = body_sphere(12, 6)
    b = body_sphere(13, 6)
    b.name = "kid"
    with pytest.raises(ConnectivityMismatchError, match="'kid'.*vertices"):
        check_same_connectivity(a, b)
    check_same_connectivity(a, a.with_points(a.points * 2))


def test_uv_islands_are_the_sewing_panels():
    g = band_garment(panels=3)
    islands = g.uv_islands()
    assert len(np.unique(islands)) == 3
    # the same tube without UV seams is one island
    assert band_garment(panels=1).uv_islands().max() == 0


def test_geometry_core_never_imports_pxr():
    code = "import sys, refit_pipeline.geometry, refit_pipeline; assert 'pxr' not in sys.modules, 'pxr imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
