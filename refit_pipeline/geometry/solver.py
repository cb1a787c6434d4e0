"""Sparse SPD solves: factor once, solve many right-hand sides.

The relaxation matrix A = L + diag(m) depends only on the garment's rest pose, so it is
factored once per garment pose and reused for x, y, z, every iteration and every target.

Backends, in the order ``"auto"`` tries them:

- ``"cvxopt"``: CHOLMOD's *supernodal* Cholesky as shipped in cvxopt's wheels: the
  fastest factor of the three on the garments measured. Called directly where the
  wheel's library allows it (:mod:`.cholmod`): solves take every column in one pass,
  shifted systems reuse one analysis, and factors may run in the background.
- ``"cholespy"``: CHOLMOD through cholespy (optional; slower to factor).
- ``"scipy"``: SuperLU with COLAMD ordering (always available; the slowest).

Factor and solve times per garment size: docs/BENCHMARKS.md ("Engine speed").
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.sparse as sp

from . import cholmod, metis
from .concurrency import helper_threads, in_thread, lazy_import
from .pose_cache import PoseCache

__all__ = ["SPDSolver", "SchurSolver", "BACKENDS"]

BACKENDS = ("cvxopt", "cholespy", "scipy")
#: symbolic analyses (AMD ordering, supernodes) kept by sparsity pattern: the frames of one
#: animated garment bound once share their system's pattern, and the ordering depends on the
#: pattern alone, so a kept analysis gives the same factor as a new one
ANALYSES_KEPT = 4
_ANALYSES = PoseCache(size=ANALYSES_KEPT)


#: factors whose AMD ordering needs more work than this (Σ c_j² over L's column counts) are
#: ordered by nested dissection as well (CHOLMOD keeps the better of the two): on the layered
#: tops METIS cuts the factor's work, on smaller systems its ordering costs more than it
#: saves (docs/BENCHMARKS.md, "Speed (issue #30)"). A count, so every machine decides alike
ND_WORK = 2e9
#: patterns with at least this many lower-triangle entries are ordered by METIS beside AMD's
#: analysis, before AMD's count says whether METIS's ordering is wanted: a guess, for speed
#: only, between the layered tops and the largest single garments (docs/BENCHMARKS.md, "Speed
#: (issue #30)")
ND_GUESS_ENTRIES = 500_000


def _analysis(lib, low):
    """The symbolic analysis of the lower triangle ``low`` (CSC arrays), shared by pattern."""
    indptr, indices, _ = low
    h = hashlib.blake2b(digest_size=16)
    h.update(indptr.tobytes())
    h.update(indices.tobytes())
    return _ANALYSES.get((len(indptr), len(indices), h.digest()), lambda: _ordered_analysis(lib, low))


def _ordered_analysis(lib, low):
    """AMD's analysis, or where its factor is costly (:data:`ND_WORK`) the better of it and METIS's.

    With a helper thread, a pattern of at least :data:`ND_GUESS_ENTRIES` entries is ordered by
    METIS while AMD analyses it (METIS releases the GIL, :mod:`.metis`); AMD's count alone
    decides which ordering is used, so the guess changes only when the ordering is ready.
    """
    ordering = None
    if helper_threads() and len(low[1]) >= ND_GUESS_ENTRIES:
        ordering = in_thread(lambda: nested_dissection(low[0], low[1]), "refit-order")
    symbolic = lib.analyze(low)
    if lib.factor_flops(symbolic) <= ND_WORK:
        return symbolic  # a guessed ordering finishes in its thread and is dropped
    return lib.analyze(low, ordering.result() if ordering is not None else nested_dissection(low[0], low[1]))


def nested_dissection(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """METIS's nested-dissection ordering of a symmetric sparsity pattern.

    Parameters
    ----------
    indptr : (n+1,) int
    indices : (nnz,) int
        CSC (or CSR) pattern of the lower (or upper) triangle, diagonal included or not.

    Returns
    -------
    (n,) int64
        The permutation: row i of the ordered matrix is row ``perm[i]``.
    """
    n = len(indptr) - 1
    half = sp.csr_matrix((np.ones(len(indices), dtype=np.int8), indices, indptr), shape=(n, n))
    graph = (half + half.T).tocsr()
    graph.setdiag(0)
    graph.eliminate_zeros()
    graph.sort_indices()
    return metis.node_nd(graph.indptr, graph.indices)


class SPDSolver:
    """Cholesky factorisation of a sparse symmetric positive definite matrix.

    Parameters
    ----------
    matrix : (n,n) scipy.sparse matrix
        Symmetric positive definite.
    backend : {"auto", "cvxopt", "cholespy", "scipy"}
        ``"auto"`` takes the first importable one of :data:`BACKENDS`.
    background : bool
        Factor in a thread of its own (CHOLMOD called directly, and a thread budget of two
        or more, :mod:`.concurrency`; otherwise ignored): the caller goes on, and
        :meth:`wait` or the first :meth:`solve` joins it.

    Raises
    ------
    ImportError
        If a named backend is not installed.
    numpy.linalg.LinAlgError
        If the matrix is not positive definite (from :meth:`wait` when factored in the background).
    """

    def __init__(self, matrix: sp.spmatrix, backend: str = "auto", background: bool = False):
        a = sp.csr_matrix(matrix)
        a.sum_duplicates()
        self.n = a.shape[0]
        order = BACKENDS if backend == "auto" else (backend,)
        if backend != "auto" and backend not in BACKENDS:
            raise ValueError(f"unknown solver backend {backend!r}; choose from {BACKENDS}")
        self.backend = None
        self._direct = None  # the CholmodLibrary the cvxopt backend calls directly, if any
        self._pending = None  # a background factorisation (concurrency.Pending)
        for name in order:
            try:
                getattr(self, f"_factor_{name}")(a, background)
            except ImportError:
                if backend != "auto":
                    raise ImportError(f"the {name} solver backend is not installed (pip install {name})") from None
                continue
            self.backend = name
            break
        self._matrix = None if self.backend == "cvxopt" else a  # for shifted(); cvxopt keeps its own

    def shifted(self, diagonal: np.ndarray, background: bool = False) -> "SPDSolver":
        """A factor of A + diag(``diagonal``) with the same backend.

        Parameters
        ----------
        diagonal : (k,) float, k <= n
            Added to the first k diagonal entries (the rest unchanged).
        background : bool
            As in :class:`SPDSolver`.

        Notes
        -----
        With cvxopt the shift is added to the matrix already converted for CHOLMOD, and
        CHOLMOD called directly copies the kept symbolic analysis: converting the matrix
        anew costs more than its analysis (docs/BENCHMARKS.md).
        """
        d = np.zeros(self.n)
        d[:len(diagonal)] = diagonal
        if self.backend != "cvxopt":
            return SPDSolver(self._matrix + sp.diags(d), self.backend)
        out = SPDSolver.__new__(SPDSolver)  # filled in here, not from a scipy matrix
        out.n, out.backend, out._matrix, out._direct, out._pending = self.n, self.backend, None, self._direct, None
        out._shift = self._shift + d
        if self._direct is not None:
            # one analysis and one set of unshifted values per family, shared by its shifts
            out._symbolic, out._low, out._diagonal = self._symbolic, self._low, self._diagonal
            values = out._low[2].copy()
            values[out._diagonal] += out._shift
            out._numeric((out._low[0], out._low[1], values), background)
            return out
        cvxopt = self._cvx[0]
        idx = cvxopt.matrix(np.arange(self.n, dtype=np.int64))
        # one converted matrix is kept, the unshifted one, shared: a shift's own is dropped once factored
        out._lower = self._lower
        out._cholmod(self._lower + cvxopt.spmatrix(cvxopt.matrix(out._shift), idx, idx, size=(self.n, self.n)))
        return out

    def wait(self) -> "SPDSolver":
        """Join a background factorisation; raises numpy.linalg.LinAlgError if it failed."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            try:
                pending.result()
            except ArithmeticError as exc:
                raise np.linalg.LinAlgError(f"matrix is not positive definite: {exc}") from None
        return self

    # -- backends ---------------------------------------------------------------
    def _factor_cvxopt(self, a, background):
        cvxopt = lazy_import("cvxopt")  # optional accelerator
        lazy_import("cvxopt.cholmod")

        self._shift = np.zeros(self.n)  # kept for shifted()
        self._direct = cholmod.library()
        if self._direct is not None:
            self._low = cholmod.lower_triangle(a)
            indptr, indices, _ = self._low
            self._diagonal = indptr[:-1]  # sorted lower columns start at their diagonal...
            if not np.array_equal(indices[np.minimum(self._diagonal, len(indices) - 1)], np.arange(self.n)):
                raise np.linalg.LinAlgError("matrix is not positive definite: a zero diagonal entry")  # ...if it has one
            self._symbolic = _analysis(self._direct, self._low)  # never factored in place: _numeric copies it
            self._numeric(self._low, background)
            return
        self._lower = cholmod.cvxopt_lower(cvxopt, cholmod.lower_triangle(a))
        self._cholmod(self._lower)

    def _numeric(self, low, background):
        """Factor ``low`` (CSC arrays of the lower triangle) on a copy of the kept analysis."""
        lib = self._direct
        factor = lib.copy(self._symbolic)
        self._factor = factor
        if not background or not helper_threads():  # a slot of one core: factor here
            try:
                lib.factorize(factor, low)
            except ArithmeticError as exc:
                raise np.linalg.LinAlgError(f"matrix is not positive definite: {exc}") from None
            return
        self._pending = in_thread(lambda: lib.factorize(factor, low), "refit-factor")

    def _cholmod(self, lower):
        """Factor a cvxopt lower triangle with cvxopt's own interface."""
        cvxopt = lazy_import("cvxopt")
        lazy_import("cvxopt.cholmod")

        cvxopt.cholmod.options["supernodal"] = 2  # CHOLMOD_SUPERNODAL
        factor = cvxopt.cholmod.symbolic(lower)
        try:
            cvxopt.cholmod.numeric(lower, factor)
        except ArithmeticError as exc:
            raise np.linalg.LinAlgError(f"matrix is not positive definite: {exc}") from None
        self._cvx = (cvxopt, factor)

    def _factor_cholespy(self, a, background):
        cholespy = lazy_import("cholespy")  # optional accelerator

        self._chol = cholespy.CholeskySolverD(
            self.n, a.indptr.astype(np.int32), a.indices.astype(np.int32),
            a.data.astype(np.float64), cholespy.MatrixType.CSR,
        )

    def _factor_scipy(self, a, background):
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
            if self._direct is not None:  # all columns in one pass over the factor
                self.wait()
                return self._direct.solve(self._factor, b.reshape(self.n, -1)).reshape(b.shape)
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

    def __init__(self, matrix: sp.spmatrix | SPDSolver, n: int, backend: str = "auto", background: bool = False):
        self._full = matrix if isinstance(matrix, SPDSolver) else SPDSolver(matrix, backend, background)
        self.n = int(n)
        self.backend = self._full.backend

    def shifted(self, diagonal: np.ndarray, background: bool = False) -> "SchurSolver":
        """The solver of K + diag(``diagonal``) on the first n unknowns; ``diagonal`` (n,) float."""
        return SchurSolver(self._full.shifted(diagonal, background), self.n)

    def wait(self) -> "SchurSolver":
        """See :meth:`SPDSolver.wait`."""
        self._full.wait()
        return self

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve S x = rhs; ``rhs`` (n,) or (n,k) float, same shape returned."""
        b = np.asarray(rhs, dtype=np.float64)
        if self._full.n == self.n:
            return self._full.solve(b)
        full = np.zeros((self._full.n,) + b.shape[1:])
        full[:self.n] = b
        return self._full.solve(full)[:self.n]
