"""CHOLMOD called directly on cvxopt's library (refit_pipeline.geometry.cholmod), against cvxopt's own interface."""

import sys
import threading

import cvxopt
import cvxopt.cholmod
import numpy as np
import pytest
import scipy.sparse as sp

from refit_pipeline.geometry import cholmod, concurrency
from refit_pipeline.geometry.affine import affine_laplacian, ring_weights
from refit_pipeline.geometry.refitter import tightness_weights
from refit_pipeline.geometry.solver import SPDSolver
from refit_pipeline.geometry.stencils import one_ring_stencils

from geometry_fixtures import band_garment


def _system():
    g = band_garment(n_around=30, n_down=8)
    st = one_ring_stencils(g)
    lap = affine_laplacian(g.points, st, ring_weights(g.points, st, g.vertex_areas()))
    return (lap + sp.diags(tightness_weights(g))).tocsr()


def _cvxopt_solve(a, b):
    """cvxopt's own factor and column-by-column solve."""
    coo = sp.tril(a).tocoo()
    lower = cvxopt.spmatrix(coo.data, cvxopt.matrix(coo.row.astype(np.int64)), cvxopt.matrix(coo.col.astype(np.int64)),
                            size=a.shape)
    x = cvxopt.matrix(b)
    cvxopt.cholmod.linsolve(lower, x, uplo="L")
    return np.array(x)


@pytest.fixture
def cvxopt_interface():
    """SPDSolver's cvxopt backend as it runs where cvxopt's CHOLMOD cannot be called directly."""
    kept = list(cholmod._LIBRARY)
    cholmod._LIBRARY[:] = [None]
    yield
    cholmod._LIBRARY[:] = kept


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="checked where cvxopt's wheel ships libcholmod")
def test_cholmod_is_found_next_to_cvxopts_wheel():
    lib = cholmod.library()
    assert lib is not None, "cvxopt's CHOLMOD was not found: factors and solves would go through cvxopt"
    assert lib.version[0] >= 3 and "cholmod" in lib.path
    assert SPDSolver(_system(), backend="cvxopt")._direct is lib


@pytest.mark.parametrize("columns", [1, 3, 8])
def test_direct_factor_and_solve_match_cvxopts_own(columns):
    a = _system()
    rng = np.random.default_rng(columns)
    b = rng.normal(size=(a.shape[0], columns))
    kept = b.copy()
    expect = _cvxopt_solve(a, b)
    solver = SPDSolver(a, backend="cvxopt")
    got = solver.solve(b)
    assert got.shape == b.shape and got.dtype == np.float64
    scale = np.abs(expect).max()
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(a @ got, b, atol=1e-9)
    np.testing.assert_array_equal(solver.solve(np.asfortranarray(b)), got)  # either memory order
    np.testing.assert_allclose(solver.solve(b[:, 0]), got[:, 0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_array_equal(b, kept)  # the right-hand side is not written to


def test_the_fallback_through_cvxopts_interface_solves_alike(cvxopt_interface):
    a = _system()
    b = np.random.default_rng(5).normal(size=(a.shape[0], 3))
    solver = SPDSolver(a, backend="cvxopt")
    assert solver._direct is None
    np.testing.assert_allclose(solver.solve(b), _cvxopt_solve(a, b), rtol=0, atol=1e-12 * np.abs(b).max())
    shift = np.linspace(0.0, 2.0, a.shape[0] // 2) * a.diagonal().mean()
    d = np.zeros(a.shape[0])
    d[: len(shift)] = shift
    np.testing.assert_allclose(solver.shifted(shift).solve(b), np.linalg.solve((a + sp.diags(d)).toarray(), b),
                               atol=1e-9 * np.abs(b).max())


def test_background_factors_equal_foreground_ones_and_shifts_share_one_analysis():
    concurrency.set_thread_budget(2)
    a = _system()
    b = np.random.default_rng(6).normal(size=(a.shape[0], 3))
    shift = np.linspace(1.0, 3.0, a.shape[0]) * a.diagonal().mean()
    fore = SPDSolver(a, backend="cvxopt")
    back = SPDSolver(a, backend="cvxopt", background=True)
    both = [back.shifted(shift, background=True), fore.shifted(shift)]
    assert back._pending is not None and both[0]._pending is not None  # factoring in threads
    assert both[0]._symbolic is back._symbolic  # copied for each numeric factor, analysed once
    np.testing.assert_array_equal(back.solve(b), fore.solve(b))
    np.testing.assert_array_equal(both[0].wait().solve(b), both[1].solve(b))
    np.testing.assert_allclose(both[1].solve(b), np.linalg.solve((a + sp.diags(shift)).toarray(), b),
                               atol=1e-9 * np.abs(b).max())


@pytest.mark.parametrize("background", [False, True])
def test_a_matrix_that_is_not_positive_definite_is_refused(background):
    concurrency.set_thread_budget(2)  # room for the background factor on any machine
    a = _system().tolil()
    a[7, 7] = -a[7, 7]
    if not background:
        with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
            SPDSolver(a.tocsr(), backend="cvxopt")
        return
    solver = SPDSolver(a.tocsr(), backend="cvxopt", background=True)
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        solver.wait()


def test_solves_give_every_thread_its_own_answer():
    a = _system()
    solver = SPDSolver(a, backend="cvxopt")
    rhs = [np.random.default_rng(i).normal(size=(a.shape[0], 3)) for i in range(6)]
    expect = [solver.solve(b) for b in rhs]
    got = [None] * len(rhs)

    def work(i):
        for _ in range(20):
            got[i] = solver.solve(rhs[i])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(rhs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for g, e in zip(got, expect):
        np.testing.assert_array_equal(g, e)


def test_a_pattern_seen_before_reuses_its_analysis_and_factors_alike():
    """Frames of one garment bound once share their system's pattern: the second system reuses the
    first one's symbolic analysis, and its solve equals a fresh analysis' bit for bit."""
    from refit_pipeline.geometry import solver as solver_module

    a = _system()
    b = a.copy()
    b.data = b.data * np.linspace(1.0, 2.0, b.nnz)  # another pose: same pattern, other values
    b = ((b + b.T) * 0.5).tocsr() + sp.diags(np.full(b.shape[0], 1e-3))
    solver_module._ANALYSES.clear()
    first = SPDSolver(a, backend="cvxopt")
    second = SPDSolver(b, backend="cvxopt")
    assert second._symbolic is first._symbolic and len(solver_module._ANALYSES) == 1
    rhs = np.random.default_rng(2).normal(size=(a.shape[0], 3))
    solver_module._ANALYSES.clear()
    fresh = SPDSolver(b, backend="cvxopt")
    assert fresh._symbolic is not first._symbolic
    assert np.array_equal(second.solve(rhs), fresh.solve(rhs))
    np.testing.assert_allclose(b @ second.solve(rhs), rhs, atol=1e-8)


def _grid_system(n: int = 60) -> sp.csr_matrix:
    """An n x n grid's squared Laplacian + identity: the two-ring pattern of a relaxation system."""
    path = sp.diags([np.full(n - 1, -1.0), np.full(n, 2.0), np.full(n - 1, -1.0)], [-1, 0, 1])
    lap = sp.kronsum(path, path).tocsr()
    return (lap @ lap + sp.identity(n * n)).tocsr()


def test_nested_dissection_is_a_permutation_and_the_same_every_call():
    from refit_pipeline.geometry.solver import nested_dissection

    low = cholmod.lower_triangle(_grid_system())
    perm = nested_dissection(low[0], low[1])
    assert perm.dtype == np.int64 and np.array_equal(np.sort(perm), np.arange(len(low[0]) - 1))
    assert np.array_equal(perm, nested_dissection(low[0], low[1]))


def test_a_given_ordering_is_kept_only_when_its_factor_is_smaller_and_solves_alike():
    """CHOLMOD analyses with a given ordering and with AMD, and keeps the smaller factor: on a
    grid nested dissection's; a reversed AMD ordering (a poor one) is never kept."""
    from refit_pipeline.geometry.solver import nested_dissection

    lib = cholmod.library()
    a = _grid_system()
    low = cholmod.lower_triangle(a)
    amd = lib.analyze(low)
    nd = lib.analyze(low, nested_dissection(low[0], low[1]))
    assert lib.factor_flops(nd) < 0.9 * lib.factor_flops(amd)
    poor = lib.analyze(low, lib.permutation(amd)[::-1].copy())
    assert lib.factor_flops(poor) <= lib.factor_flops(amd)
    rhs = np.random.default_rng(3).normal(size=(a.shape[0], 3))
    for symbolic in (amd, nd, poor):
        factor = lib.copy(symbolic)
        lib.factorize(factor, low)
        np.testing.assert_allclose(a @ lib.solve(factor, rhs), rhs, atol=1e-9)
    with pytest.raises(ValueError, match="ordering"):
        lib.analyze(low, np.arange(3))


def test_costly_factors_are_ordered_by_nested_dissection(monkeypatch):
    """Past ND_WORK the solver's analysis is the smaller of AMD's and METIS's; below, AMD's alone."""
    from refit_pipeline.geometry import solver as solver_module

    lib = cholmod.library()
    a = _grid_system()
    amd_work = lib.factor_flops(lib.analyze(cholmod.lower_triangle(a)))
    solver_module._ANALYSES.clear()
    monkeypatch.setattr(solver_module, "ND_WORK", amd_work / 2)
    ordered = SPDSolver(a, backend="cvxopt")
    assert lib.factor_flops(ordered._symbolic) < 0.9 * amd_work
    solver_module._ANALYSES.clear()
    monkeypatch.setattr(solver_module, "ND_WORK", amd_work * 2)
    plain = SPDSolver(a, backend="cvxopt")
    assert lib.factor_flops(plain._symbolic) == amd_work
    solver_module._ANALYSES.clear()
    rhs = np.random.default_rng(4).normal(size=(a.shape[0], 2))
    np.testing.assert_allclose(ordered.solve(rhs), plain.solve(rhs), rtol=0, atol=1e-9)


def _grid_graph():
    """CSR adjacency (no self-loops) of the 24 x 24 grid system's pattern."""
    a = _grid_system().tocsr()
    a.setdiag(0)
    a.eliminate_zeros()
    a.sort_indices()
    return a.indptr, a.indices


def test_metis_called_directly_orders_exactly_as_pymetis():
    """The ctypes call (which releases the GIL) is found on pymetis's wheel and gives pymetis's permutation."""
    import pymetis

    from refit_pipeline.geometry import metis

    assert metis.direct_library() is not None
    indptr, indices = _grid_graph()
    direct = metis.node_nd(indptr, indices)
    own = np.asarray(pymetis.nested_dissection(adjacency=pymetis.CSRAdjacency(indptr, indices))[0])
    assert direct.dtype == np.int64 and np.array_equal(direct, own)


def test_metis_falls_back_to_pymetis_where_the_direct_call_is_unusable(monkeypatch):
    from refit_pipeline.geometry import metis

    indptr, indices = _grid_graph()
    direct = metis.node_nd(indptr, indices)
    monkeypatch.setattr(metis, "_LIBRARY", [None])
    assert np.array_equal(metis.node_nd(indptr, indices), direct)


@pytest.mark.parametrize("threads", [1, 2])
def test_an_ordering_guessed_beside_amd_changes_no_analysis(monkeypatch, threads):
    """Ordering by METIS while AMD analyses (a helper thread) gives the analysis of ordering after
    it, whichever ordering AMD's count then picks."""
    from refit_pipeline.geometry import solver as solver_module

    lib = cholmod.library()
    low = cholmod.lower_triangle(_grid_system())
    amd_work = lib.factor_flops(lib.analyze(low))
    sequential = lib.analyze(low, solver_module.nested_dissection(low[0], low[1]))
    monkeypatch.setattr(solver_module, "ND_GUESS_ENTRIES", 1)
    for work, expected in ((amd_work / 2, sequential), (amd_work * 2, lib.analyze(low))):
        monkeypatch.setattr(solver_module, "ND_WORK", work)
        concurrency.set_thread_budget(threads)
        try:
            got = solver_module._ordered_analysis(lib, low)
        finally:
            concurrency.set_thread_budget(None)
        assert np.array_equal(lib.permutation(got), lib.permutation(expected))
        assert lib.factor_flops(got) == lib.factor_flops(expected)


@pytest.mark.parametrize("index_bytes, accepted", [(4, False), (8, True)])
def test_metis_index_width_is_read_off_its_default_options(index_bytes, accepted):
    """METIS_SetDefaultOptions writes 40 idx_t of -1: 160 bytes with 32-bit indices (refused:
    the direct call passes int64 arrays), 320 with 64-bit ones."""
    import ctypes

    from refit_pipeline.geometry import metis

    class FakeMetis:
        @staticmethod
        def METIS_SetDefaultOptions(address):
            ctypes.memset(address, 0xFF, 40 * index_bytes)
            return 1

    assert metis._index_is_64_bits(FakeMetis()) is accepted
