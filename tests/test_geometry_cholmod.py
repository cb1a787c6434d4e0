"""CHOLMOD's multi-column solve on cvxopt's factors (refit_pipeline.geometry.cholmod)."""

import sys
import threading

import cvxopt
import cvxopt.cholmod
import numpy as np
import pytest
import scipy.sparse as sp

from refit_pipeline.geometry.affine import affine_laplacian, ring_weights
from refit_pipeline.geometry.cholmod import block_solver
from refit_pipeline.geometry.refitter import tightness_weights
from refit_pipeline.geometry.solver import SPDSolver
from refit_pipeline.geometry.stencils import one_ring_stencils

from geometry_fixtures import band_garment


def _system():
    g = band_garment(n_around=30, n_down=8)
    st = one_ring_stencils(g)
    lap = affine_laplacian(g.points, st, ring_weights(g.points, st, g.vertex_areas()))
    return (lap + sp.diags(tightness_weights(g))).tocsr()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="checked where cvxopt's wheel ships libcholmod")
def test_the_block_solve_is_found_next_to_cvxopts_wheel():
    block = block_solver()
    assert block is not None, "cvxopt's CHOLMOD was not found: every solve would go column by column"
    assert block.version[0] >= 3 and "cholmod" in block.path


@pytest.mark.parametrize("columns", [1, 3, 8])
def test_the_block_solve_matches_cvxopts_column_by_column_solve(columns):
    a = _system()
    solver = SPDSolver(a, backend="cvxopt")
    rng = np.random.default_rng(columns)
    b = rng.normal(size=(a.shape[0], columns))
    kept = b.copy()
    one_by_one = cvxopt.matrix(b)
    cvxopt.cholmod.solve(solver._cvx[1], one_by_one)
    expect = np.array(one_by_one)
    got = solver.solve(b)
    assert got.shape == b.shape and got.dtype == np.float64
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-12 * np.abs(expect).max())
    np.testing.assert_allclose(a @ got, b, atol=1e-9)
    np.testing.assert_array_equal(solver.solve(np.asfortranarray(b)), got)  # either memory order
    np.testing.assert_allclose(solver.solve(b[:, 0]), got[:, 0], rtol=0, atol=1e-12 * np.abs(expect).max())
    np.testing.assert_array_equal(b, kept)  # the right-hand side is not written to


def test_the_block_solve_gives_every_thread_its_own_answer():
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
