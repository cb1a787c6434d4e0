import numpy as np
import scipy.sparse as sp

from refit_pipeline.geometry.affine import affine_laplacian, affine_projectors, affine_residuals
from refit_pipeline.geometry.refitter import tightness_weights
from refit_pipeline.geometry.solver import SPDSolver
from refit_pipeline.geometry.stencils import build_stencils, cluster_sets, panel_boundary_sets, spread_subsets

from geometry_fixtures import band_garment


def test_projectors_annihilate_rest_edges_including_flat_and_collinear():
    rng = np.random.default_rng(0)
    generic = rng.normal(size=(5, 6, 3))
    flat = generic.copy()
    flat[..., 2] = 0.0  # planar stencils (rank 2)
    line = np.outer(np.arange(1, 7), [1.0, 2.0, 0.5])[None].repeat(2, 0)  # rank 1
    for edges in (generic, flat, line):
        w = affine_projectors(edges)
        np.testing.assert_allclose(np.einsum("gst,gti->gsi", w, edges), 0, atol=1e-9)
        np.testing.assert_allclose(w, np.transpose(w, (0, 2, 1)), atol=1e-12)
        np.testing.assert_allclose(np.einsum("gst,gtu->gsu", w, w), w, atol=1e-9)  # projector


def _garment_and_stencils():
    g = band_garment(n_around=30, n_down=8)
    rng = np.random.default_rng(3)
    faces = rng.integers(0, 40, size=g.n_vertices)  # fake body faces, for clusters
    st = build_stencils(g, seams=True, binding_faces=faces, max_set_size=10, max_cluster_size=5)
    return g, st


def test_laplacian_annihilates_affine_functions_and_is_psd():
    g, st = _garment_and_stencils()
    lap = affine_laplacian(g.points, st)
    rng = np.random.default_rng(1)
    affine = g.points @ rng.normal(size=(3, 3)) + rng.normal(size=3)
    assert np.abs(lap @ affine).max() < 1e-9 * np.abs(lap).max() * np.abs(affine).max() * 100
    assert abs(lap - lap.T).max() < 1e-12
    ev = np.linalg.eigvalsh(lap.toarray())
    assert ev.min() > -1e-9
    # and the system matrix with tightness is SPD: Cholesky-factorable, solves accurately
    a = (lap + sp.diags(tightness_weights(g))).tocsr()
    assert np.linalg.eigvalsh(a.toarray()).min() > 0
    solver = SPDSolver(a)
    b = rng.normal(size=(g.n_vertices, 3))
    np.testing.assert_allclose(a @ solver.solve(b), b, atol=1e-8)
    assert solver.backend == "cvxopt"
    for backend in ("cholespy", "scipy"):
        other = SPDSolver(a, backend=backend)
        np.testing.assert_allclose(other.solve(b), solver.solve(b), atol=1e-8)
    np.testing.assert_allclose(solver.solve(b[:, 0]), solver.solve(b)[:, 0], atol=1e-12)


def test_affine_residual_zero_for_affine_maps_positive_for_bending():
    g, st = _garment_and_stencils()
    rng = np.random.default_rng(2)
    a = np.eye(3) + 0.3 * rng.normal(size=(3, 3))
    assert affine_residuals(g.points, g.points @ a.T + 1.0, st).max() < 1e-9
    noisy = g.points + rng.normal(scale=0.02, size=g.points.shape)
    assert affine_residuals(g.points, noisy, st).mean() > 1e-3


def test_seam_sets_and_clusters_reach_the_stencils():
    g = band_garment(n_around=24, n_down=6, panels=2)
    sets = panel_boundary_sets(g)
    assert len(sets) == 2
    ring = one_ring_stencils(g)
    seams = build_stencils(g, seams=True, max_set_size=8)
    v = sets[0][0]
    assert seams.sizes[v] > ring.sizes[v]
    # the cost bound holds: no stencil exceeds one-ring + bound
    assert (seams.sizes - ring.sizes).max() <= 8 * 2
    faces = np.zeros(g.n_vertices, dtype=int)
    faces[:5] = 7
    groups = cluster_sets(faces)
    assert any(set(grp) == set(range(5)) for grp in groups)


def test_seam_subsets_span_the_set_and_load_every_member_evenly():
    """Each member is tied to every region of its panel outline, and no member is a pin.

    (A fixed subset appended to every member made those few vertices members of hundreds
    of stencils: the sample tshirt showed spikes there, up to 4.75 edge lengths.)"""
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    pts = np.c_[np.cos(t), np.sin(t), np.zeros_like(t)] * 10  # a panel outline: a ring
    members = np.arange(200) * 3  # set vertices are some of the mesh's
    points = np.zeros((600, 3))
    points[members] = pts
    rows, cols = spread_subsets(points, members, 16)
    assert len(rows) == len(cols) == 200 * 16
    load = np.bincount(cols, minlength=600)[members]
    assert load.min() >= 8 and load.max() <= 32  # about k = 16 each (a fixed subset: 0 or 200)
    for v in members[::37]:
        picked = points[cols[rows == v]]
        angles = np.sort(np.arctan2(picked[:, 1], picked[:, 0]))
        gaps = np.diff(np.r_[angles, angles[0] + 2 * np.pi])
        assert gaps.max() < np.pi / 2  # spread around the whole outline
    # small sets: everyone gets everyone
    r, c = spread_subsets(points, members[:5], 16)
    assert set(zip(r, c)) == {(a, b) for a in members[:5] for b in members[:5]}


def test_diagonal_update_equals_a_fresh_factorisation():
    """Woodbury solves with a factor of A match factoring A + diag(d) anew, as the set grows."""
    from refit_pipeline.geometry.solver import DiagonalUpdate

    rng = np.random.default_rng(3)
    n = 300
    r = sp.random(n, n, density=0.02, random_state=4)
    a = (r @ r.T + sp.eye(n) * 0.5).tocsr()
    update = DiagonalUpdate(SPDSolver(a))
    rhs = rng.normal(size=(n, 3))
    pinned = np.array([], dtype=np.int64)
    for _ in range(3):
        pinned = np.union1d(pinned, rng.choice(n, 15, replace=False))
        d = 1e3 * rng.uniform(0.5, 2.0, pinned.size)
        direct = SPDSolver((a + sp.diags(np.bincount(pinned, d, minlength=n))).tocsr()).solve(rhs)
        np.testing.assert_allclose(update.solve(pinned, d, rhs), direct, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(update.solve(np.array([], dtype=np.int64), np.array([]), rhs[:, 0]),
                               SPDSolver(a).solve(rhs[:, 0]))
