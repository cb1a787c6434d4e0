"""Sparse SPD solves: factor once, solve many right-hand sides.

The relaxation matrix A = L + diag(m) depends only on the garment's rest pose, so it is
factored once per garment pose and reused for x, y, z, every iteration and every target.

Backends, in the order ``"auto"`` tries them:

- ``"cvxopt"``: CHOLMOD's *supernodal* Cholesky as shipped in cvxopt's wheels: the
  fastest factor of the three on the garments measured.
- ``"cholespy"``: CHOLMOD through cholespy (optional; a simplicial factor, slower to
  factor, about as fast to solve).
- ``"scipy"``: SuperLU with COLAMD ordering (always available; the slowest).

Factor and solve times per garment size: docs/BENCHMARKS.md ("Engine speed").
"""

from __future__ import annotations

import time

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
        t0 = time.perf_counter()
        a = sp.csr_matrix(matrix)
        a.sum_duplicates()
        self.matrix = a
        self.n = a.shape[0]
        self.column_seconds = None  # measured cost of one right-hand side (see solve)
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
        self.factor_seconds = time.perf_counter() - t0

    def with_diagonal(self, d: np.ndarray) -> "SPDSolver":
        """A new factor of ``A + diag(d)``, ``d`` (n,) float, with the same backend."""
        return SPDSolver(self.matrix + sp.diags(np.asarray(d, dtype=np.float64)), self.backend)

    # -- backends ---------------------------------------------------------------
    def _factor_cvxopt(self, a):
        import cvxopt  # noqa: PLC0415 - optional accelerator
        import cvxopt.cholmod  # noqa: PLC0415

        coo = a.tocoo()
        keep = coo.row >= coo.col  # the lower triangle (sp.tril is 5x slower on large systems)
        m = cvxopt.spmatrix(coo.data[keep], cvxopt.matrix(coo.row[keep].astype(np.int64)),
                            cvxopt.matrix(coo.col[keep].astype(np.int64)), size=a.shape)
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
        t0 = time.perf_counter()
        x = self._solve(b)
        per_column = (time.perf_counter() - t0) / max(1, b.size // max(self.n, 1))
        self.column_seconds = per_column if self.column_seconds is None else min(self.column_seconds, per_column)
        return x

    def _solve(self, b: np.ndarray) -> np.ndarray:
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

    @property
    def factor_seconds(self) -> float:
        return self._full.factor_seconds

    @property
    def column_seconds(self) -> float | None:
        return self._full.column_seconds

    def with_diagonal(self, d: np.ndarray) -> "SchurSolver":
        """A new factor of the system with ``diag(d)`` (n,) added on the first n unknowns."""
        full = np.zeros(self._full.n)
        full[:self.n] = d
        return SchurSolver(self._full.matrix + sp.diags(full), self.n, self.backend)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve S x = rhs; ``rhs`` (n,) or (n,k) float, same shape returned."""
        b = np.asarray(rhs, dtype=np.float64)
        if self._full.n == self.n:
            return self._full.solve(b)
        full = np.zeros((self._full.n,) + b.shape[1:])
        full[:self.n] = b
        return self._full.solve(full)[:self.n]


class DiagonalUpdate:
    """Solves with ``A + diag(d)``, ``d`` nonzero on a few vertices, reusing a factor.

    Woodbury identity with U = the columns of the identity at the updated vertices:
    ``(B + U D Uᵀ)⁻¹ b = x₀ - Z (D⁻¹ + Uᵀ Z)⁻¹ Uᵀ x₀`` where ``x₀ = B⁻¹ b`` and
    ``Z = B⁻¹ U``, B the factored base (A itself at first). ``Z``'s columns are solved
    once per vertex and kept, so a set of updated vertices that grows round by round costs
    one back-substitution per new vertex instead of a new factorisation (the post-pass
    pins more vertices every round).

    A back-substitution per column is not always cheaper than a factor: on a layer group's
    system (a dense factor) a few dozen columns cost as much as a factorisation. Where a
    solve's new columns would cost more than ``refactor_ratio`` factorisations (both timed
    on this matrix), ``A + diag(d)`` is factored and becomes the base: later solves then
    need columns only for vertices whose ``d`` differs from the base's. Both paths give the
    same solution to round-off.

    Parameters
    ----------
    solver : SPDSolver or SchurSolver
        The factor of A (n × n).
    refactor_ratio : float
        Column cost, in factorisations, above which a new base is factored.
    """

    def __init__(self, solver, refactor_ratio: float = 1.0):
        self._a = solver  # the factor of A
        self.solver = solver  # the base factor B
        self.n = solver.n
        self.refactor_ratio = refactor_ratio
        self.refactored = 0  # new bases factored
        self._base_d = np.zeros(self.n)  # B = A + diag(_base_d)
        self._cols: dict[int, int] = {}  # vertex -> column of Z
        self._z = np.zeros((self.n, 0))

    def _columns(self, idx: np.ndarray) -> np.ndarray:
        new = [int(i) for i in idx if int(i) not in self._cols]
        if new:
            e = np.zeros((self.n, len(new)))
            e[new, np.arange(len(new))] = 1.0
            z = self.solver.solve(e).reshape(self.n, len(new))
            for i in new:
                self._cols[i] = len(self._cols)
            self._z = np.hstack([self._z, z])
        return self._z[:, [self._cols[int(i)] for i in idx]]

    def _refactor_cheaper(self, idx: np.ndarray) -> bool:
        per_column = self.solver.column_seconds
        if per_column is None:  # no solve timed yet: time one right-hand side
            self.solver.solve(np.zeros(self.n))
            per_column = self.solver.column_seconds
        new = sum(int(i) not in self._cols for i in idx)
        return new * per_column > self.refactor_ratio * self.solver.factor_seconds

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

        idx = np.asarray(idx, dtype=np.int64)
        diagonal = np.zeros(self.n)
        diagonal[idx] = d
        change = diagonal - self._base_d
        if np.any(change < 0):  # a decrease is no SPD update of the base: start over from A
            self.solver, self._base_d = self._a, np.zeros(self.n)
            self._cols, self._z = {}, np.zeros((self.n, 0))
            change = diagonal
        upd = np.flatnonzero(change)
        if upd.size and self._refactor_cheaper(upd):
            self.solver = self.solver.with_diagonal(change)
            self._base_d = diagonal
            self._cols, self._z = {}, np.zeros((self.n, 0))
            self.refactored += 1
            upd = upd[:0]
        x0 = self.solver.solve(rhs)
        if upd.size == 0:
            return x0
        z = self._columns(upd)
        s = z[upd, :] + np.diag(1.0 / change[upd])
        s = 0.5 * (s + s.T)
        c = cho_factor(s)
        x0_2d = x0.reshape(self.n, -1)
        x = x0_2d - z @ cho_solve(c, x0_2d[upd])
        return x.reshape(x0.shape)
