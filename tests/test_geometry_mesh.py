import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp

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


@pytest.mark.parametrize("seed", range(6))
def test_connected_components_number_components_as_scipy_does(seed):
    from scipy.sparse.csgraph import connected_components as scipy_components

    from refit_pipeline.geometry.mesh import connected_components

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    m = int(rng.integers(0, 2 * n))
    rows, cols = rng.integers(0, n, m), rng.integers(0, n, m)  # self-loops, repeats, one direction only
    graph = sp.csr_matrix((np.ones(m), (rows, cols)), shape=(n, n))
    count, labels = connected_components(graph)
    expect_count, expect = scipy_components(graph, directed=False)
    assert count == expect_count
    np.testing.assert_array_equal(labels, expect)


def test_connected_components_of_a_long_path_in_shuffled_order():
    from refit_pipeline.geometry.mesh import connected_components

    order = np.random.default_rng(1).permutation(20000)
    graph = sp.coo_matrix((np.ones(19999), (order[:-1], order[1:])), shape=(20000, 20000))
    count, labels = connected_components(graph)
    assert count == 1 and not labels.any()
