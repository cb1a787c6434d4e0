"""Sparse SPD solves: factor once, solve many right-hand sides.

The relaxation matrix A = L + diag(m) depends only on the garment's rest pose, so it is
factored once per garment pose and reused for x, y, z, every iteration and every target.

Backends, in the order ``"auto"`` tries them:

- ``"cvxopt"``: CHOLMOD's *supernodal* Cholesky as shipped in cvxopt's wheels. On a
  50k-vertex garment (1.2M non-zeros) it factors in ~0.6 s, then ~40 ms per 3-column solve.
- ``"cholespy"``: CHOLMOD through cholespy (optional; its simplicial factor took ~2.4 s on
  the same matrix, solves ~30 ms).
- ``"scipy"``: SuperLU with COLAMD ordering (always available; ~6 s on that matrix).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["DiagonalUpdate", "SPDSolver", "SchurSolver", "BACKENDS"]

BACKENDS = ("cvxopt", "cholespy", "scipy")


class SPDSolver:
    """Cholesky factorisation of a sparse symmetric positive definite matrix.

    Parameters
    ----------
    matrix : (n,n) scipy.sparse matrix
        Symmetric positive definite.
    backend : {"auto", "cvxopt", "cholespy", "scipy"}
        ``"auto"`` takes the first importable one of :data:`BACKENDS`.

    Raises
    ------
    ImportError
        If a named backend is not installed.
    numpy.linalg.LinAlgError
        If the matrix is not positive definite.
    """

    def __init__(self, matrix: sp.spmatrix, backend: str = "auto"):
        a = sp.csr_matrix(matrix)
        a.sum_duplicates()
        self.n = a.shape[0]
        order = BACKENDS if backend == "auto" else (backend,)
        if backend != "auto" and backend not in BACKENDS:
            raise ValueError(f"unknown solver backend {backend!r}; choose from {BACKENDS}")
        self.backend = None
        for name in order:
            try:
                getattr(self, f"_factor_{name}")(a)
            except ImportError:
                if backend != "auto":
                    raise ImportError(f"the {name} solver backend is not installed (pip install {name})") from None
                continue
            self.backend = name
            break

    # -- backends ---------------------------------------------------------------
    def _factor_cvxopt(self, a):
        import cvxopt  # noqa: PLC0415 - optional accelerator
        import cvxopt.cholmod  # noqa: PLC0415

        low = sp.tril(a).tocoo()
        m = cvxopt.spmatrix(low.data, cvxopt.matrix(low.row.astype(np.int64)),
                            cvxopt.matrix(low.col.astype(np.int64)), size=a.shape)
        cvxopt.cholmod.options["supernodal"] = 2  # CHOLMOD_SUPERNODAL
        factor = cvxopt.cholmod.symbolic(m)
        try:
            cvxopt.cholmod.numeric(m, factor)
        except ArithmeticError as exc:
            raise np.linalg.LinAlgError(f"matrix is not positive definite: {exc}") from None
        self._cvx = (cvxopt, factor)

    def _factor_cholespy(self, a):
        import cholespy  # noqa: PLC0415 - optional accelerator

        self._chol = cholespy.CholeskySolverD(
            self.n, a.indptr.astype(np.int32), a.indices.astype(np.int32),
            a.data.astype(np.float64), cholespy.MatrixType.CSR,
        )

    def _factor_scipy(self, a):
        from scipy.sparse.linalg import splu  # noqa: PLC0415

        self._lu = splu(sp.csc_matrix(a), permc_spec="COLAMD")

    # ---------------------------------------------------------------------------
    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve A x = rhs.

        Parameters
        ----------
        rhs : (n,) or (n,k) float

        Returns
        -------
        Same shape as ``rhs``, float64.
        """
        b = np.ascontiguousarray(rhs, dtype=np.float64)
        if self.backend == "cvxopt":
            cvxopt, factor = self._cvx
            m = cvxopt.matrix(b.reshape(self.n, -1))
            cvxopt.cholmod.solve(factor, m)
            return np.array(m).reshape(b.shape)
        if self.backend == "cholespy":
            x = np.empty_like(b)
            self._chol.solve(b, x)
            return x
        return self._lu.solve(b)


class SchurSolver:
    """Solves on the first ``n`` unknowns of an augmented SPD system.

    For K = [[A, B], [Bᵀ, E]] and a right-hand side that is zero on the last rows,
    the first n rows of K⁻¹ [b; 0] are S⁻¹ b with S = A − B E⁻¹ Bᵀ. The refit's seam and
    layer sets enter its system this way (:class:`.affine.SetTerms`): S is dense on every
    set, K stays sparse, and K's factor serves every solve with S.

    Parameters
    ----------
    matrix : (N,N) scipy.sparse matrix
        K, symmetric positive definite.
    n : int
        Unknowns of interest (n <= N).
    backend : str
        As :class:`SPDSolver`.
    """

    def __init__(self, matrix: sp.spmatrix, n: int, backend: str = "auto"):
        self._full = SPDSolver(matrix, backend)
        self.n = int(n)
        self.backend = self._full.backend

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve S x = rhs; ``rhs`` (n,) or (n,k) float, same shape returned."""
        b = np.asarray(rhs, dtype=np.float64)
        if self._full.n == self.n:
            return self._full.solve(b)
        full = np.zeros((self._full.n,) + b.shape[1:])
        full[:self.n] = b
        return self._full.solve(full)[:self.n]


class DiagonalUpdate:
    """Solves with ``A + diag(d)``, ``d`` nonzero on a few vertices, reusing A's factor.

    Woodbury identity with U = the columns of the identity at the updated vertices:
    ``(A + U D Uᵀ)⁻¹ b = x₀ - Z (D⁻¹ + Uᵀ Z)⁻¹ Uᵀ x₀`` where ``x₀ = A⁻¹ b`` and
    ``Z = A⁻¹ U``. ``Z``'s columns are solved once per vertex and kept, so a set of
    updated vertices that grows round by round costs one back-substitution per new
    vertex instead of a new factorisation (the post-pass pins more vertices every round).

    Parameters
    ----------
    solver : SPDSolver
        The factor of A (n × n).
    """

    def __init__(self, solver: SPDSolver):
        self.solver = solver
        self._cols: dict[int, int] = {}  # vertex -> column of Z
        self._z = np.zeros((solver.n, 0))

    def _columns(self, idx: np.ndarray) -> np.ndarray:
        new = [int(i) for i in idx if int(i) not in self._cols]
        if new:
            e = np.zeros((self.solver.n, len(new)))
            e[new, np.arange(len(new))] = 1.0
            z = self.solver.solve(e).reshape(self.solver.n, len(new))
            for i in new:
                self._cols[i] = len(self._cols)
            self._z = np.hstack([self._z, z])
        return self._z[:, [self._cols[int(i)] for i in idx]]

    def solve(self, idx: np.ndarray, d: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solve ``(A + diag(d at idx)) x = rhs``.

        Parameters
        ----------
        idx : (k,) int
            Updated vertices (distinct).
        d : (k,) float
            Their added diagonal weights, > 0.
        rhs : (n,) or (n, m) float

        Returns
        -------
        Same shape as ``rhs``.
        """
        from scipy.linalg import cho_factor, cho_solve  # noqa: PLC0415

        x0 = self.solver.solve(rhs)
        idx = np.asarray(idx, dtype=np.int64)
        if idx.size == 0:
            return x0
        z = self._columns(idx)
        s = z[idx, :] + np.diag(1.0 / np.asarray(d, dtype=np.float64))
        s = 0.5 * (s + s.T)
        c = cho_factor(s)
        x0_2d = x0.reshape(self.solver.n, -1)
        x = x0_2d - z @ cho_solve(c, x0_2d[idx])
        return x.reshape(x0.shape)
