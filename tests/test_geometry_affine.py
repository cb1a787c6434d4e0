import numpy as np
import scipy.sparse as sp

from refit_pipeline.geometry.affine import (affine_laplacian, affine_projectors, affine_set_terms, ring_weights)
from refit_pipeline.geometry.refitter import tightness_weights
from refit_pipeline.geometry.solver import SchurSolver, SPDSolver
from refit_pipeline.geometry.stencils import layer_clusters, one_ring_stencils, panel_boundary_sets, panel_outlines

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
    return g, one_ring_stencils(g)


def test_laplacian_annihilates_affine_functions_and_is_psd():
    g, st = _garment_and_stencils()
    lap = affine_laplacian(g.points, st, ring_weights(g.points, st, g.vertex_areas()))
    rng = np.random.default_rng(1)
    affine = g.points @ rng.normal(size=(3, 3)) + rng.normal(size=3)
    assert np.abs(lap @ affine).max() < 1e-9 * np.abs(lap).max() * np.abs(affine).max() * 100
    assert abs(lap - lap.T).max() < 1e-12
    ev = np.linalg.eigvalsh(lap.toarray())
    assert ev.min() > -1e-9 * ev.max()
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
    # a shifted diagonal (the normal tightness, the post-pass pins) on every backend, the
    # shift on the first unknowns only as for the augmented systems
    shift = np.zeros(g.n_vertices)
    shift[: g.n_vertices // 2] = rng.uniform(0.0, 3.0, g.n_vertices // 2) * a.diagonal().mean()
    expect = np.linalg.solve((a + sp.diags(shift)).toarray(), b)
    for backend in ("cvxopt", "cholespy", "scipy"):
        shifted = SPDSolver(a, backend=backend).shifted(shift[: g.n_vertices // 2])
        assert shifted.backend == backend
        np.testing.assert_allclose(shifted.solve(b), expect, atol=1e-8 * np.abs(expect).max())
        twice = np.linalg.solve((a + sp.diags(2 * shift)).toarray(), b)  # shifts add up
        np.testing.assert_allclose(shifted.shifted(shift[: g.n_vertices // 2]).solve(b), twice,
                                   atol=1e-8 * np.abs(twice).max())


def test_ring_weights_make_the_bending_energy_density_independent():
    """∑ α_v ||E_v W_v||² of a smooth bend is about the same on a grid and on its 4x refinement."""
    from refit_pipeline import Mesh
    from refit_pipeline.geometry.subdivision import subdivide

    def sheet(n):
        u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
        idx = np.arange(n * n).reshape(n, n)
        quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1)
        return Mesh(np.c_[u.ravel(), v.ravel(), np.zeros(n * n)], np.full((n - 1) ** 2, 4), quads)

    energies = []
    for level in range(3):
        g, _ = subdivide(sheet(9), level)
        st = one_ring_stencils(g)
        lap = affine_laplacian(g.points, st, ring_weights(g.points, st, g.vertex_areas()))
        x, y = g.points[:, 0], g.points[:, 1]
        bent = np.c_[x, y, 0.3 * (x * x + 0.5 * y * y)]  # constant Hessian: ∫|D²φ|² is the same for all
        energies.append(float(np.sum(bent * (lap @ bent))))
    assert 0.8 < energies[1] / energies[0] < 1.25 and 0.8 < energies[2] / energies[0] < 1.25, energies


def test_set_terms_are_the_weighted_affine_fit_residual_of_each_set():
    """The augmented system's Schur complement on x is Σ_s min_T Σ α ||x − T(x̄)||², exactly."""
    rng = np.random.default_rng(5)
    rest = rng.normal(size=(40, 3))
    rest[30:, 2] = 0.0  # a planar set: a smaller affine family, still exact
    sets = [np.arange(0, 12), np.arange(8, 25), np.arange(30, 40), np.arange(0, 4)]  # the last fits always
    weights = [rng.uniform(0.5, 2.0, len(m)) for m in sets]
    terms = affine_set_terms(rest, sets, weights)
    x = rest + rng.normal(scale=0.3, size=rest.shape)
    expect = 0.0
    for m, a in zip(sets, weights):
        basis = np.c_[np.ones(len(m)), rest[m]]
        sw = np.sqrt(a)[:, None]
        t, *_ = np.linalg.lstsq(sw * basis, sw * x[m], rcond=None)
        expect += float(np.sum(a[:, None] * (x[m] - basis @ t) ** 2))
    assert np.isclose(terms.energy(x), expect, rtol=1e-9)
    # affine maps of the rest shape cost nothing
    assert abs(terms.energy(rest @ rng.normal(size=(3, 3)) + 2.0)) < 1e-9
    # and solving through the augmented factor equals solving with the dense Schur complement
    base = sp.diags(rng.uniform(0.1, 1.0, 40))
    dense = base.toarray() + np.diag(terms.diagonal) - (terms.coupling @ terms.coupling.T).toarray()
    b = rng.normal(size=(40, 3))
    np.testing.assert_allclose(SchurSolver(terms.system(base), 40).solve(b), np.linalg.solve(dense, b), atol=1e-9)


def test_seam_outlines_weigh_each_vertex_by_its_share_of_the_outline():
    g = band_garment(n_around=24, n_down=6, panels=2)
    outlines = panel_outlines(g)
    assert len(outlines) == 2 == len(panel_boundary_sets(g))
    # over both panels the outlines are the two hems once and the two seams twice (one per side)
    t = g.topology
    a, b = t.face_vertex_indices, t.face_vertex_indices[t.corner_next]
    key = np.minimum(a, b) * g.n_vertices + np.maximum(a, b)
    edges, first, uses = np.unique(key, return_index=True, return_counts=True)
    islands = g.uv_islands()[t.corner_face]
    both_islands = np.array([len(set(islands[key == k])) for k in edges])
    length = np.linalg.norm(g.points[a[first]] - g.points[b[first]], axis=1)
    expected = length[uses == 1].sum() + 2 * length[both_islands == 2].sum()
    assert np.isclose(sum(share.sum() for _, share, _ in outlines), expected, rtol=1e-12)
    assert np.isclose(sum(area for _, _, area in outlines), g.face_areas().sum(), rtol=1e-12)
    for verts, share, _ in outlines:
        assert np.all(share > 0) and len(np.unique(verts)) == len(verts)


def test_layer_clusters_only_where_two_sheets_cover_the_body():
    from geometry_fixtures import body_sphere
    from refit_pipeline import Mesh
    from refit_pipeline.geometry.binding import closest_points

    body = body_sphere(24, 12)
    inner = band_garment(gap=0.03, n_around=40, n_down=8, y_range=(-0.3, 0.3))
    outer = band_garment(gap=0.08, n_around=40, n_down=8, y_range=(-0.1, 0.45))
    both = Mesh.concatenate([inner, outer])
    clusters = layer_clusters(both, body.topology, closest_points(body, both.points).face)
    assert clusters
    n_in = inner.n_vertices
    for c in clusters:  # every cluster holds both sheets
        assert (c < n_in).any() and (c >= n_in).any()
    single = layer_clusters(inner, body.topology, closest_points(body, inner.points).face)
    assert single == []
