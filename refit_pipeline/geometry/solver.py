"""Sparse SPD solves: factor once, solve many right-hand sides.

The relaxation matrix A = L + diag(m) depends only on the garment's rest pose, so it is
factored once per garment pose and reused for x, y, z, every iteration and every target.
The factorisation is cholespy's (CHOLMOD supernodal Cholesky with a fill-reducing
ordering, float64): ~1 s for 50k vertices, then milliseconds per 3-column solve. When
cholespy is missing, scipy's SuperLU with COLAMD ordering stands in (about 2× slower).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["SPDSolver"]


class SPDSolver:
    """Cholesky factorisation of a sparse symmetric positive definite matrix.

    Parameters
    ----------
    matrix : (n,n) scipy.sparse matrix
        Symmetric positive definite.
    backend : {"auto", "cholespy", "scipy"}
    """

    def __init__(self, matrix: sp.spmatrix, backend: str = "auto"):
        a = sp.csr_matrix(matrix)
        a.sum_duplicates()
        self.n = a.shape[0]
        self.backend = None
        if backend in ("auto", "cholespy"):
            try:
                import cholespy  # noqa: PLC0415 - optional accelerator
            except ImportError:
                if backend == "cholespy":
                    raise ImportError("the cholespy backend needs `pip install cholespy`") from None
            else:
                self._chol = cholespy.CholeskySolverD(
                    self.n,
                    a.indptr.astype(np.int32),
                    a.indices.astype(np.int32),
                    a.data.astype(np.float64),
                    cholespy.MatrixType.CSR,
                )
                self.backend = "cholespy"
        if self.backend is None:
            from scipy.sparse.linalg import splu  # noqa: PLC0415

            self._lu = splu(sp.csc_matrix(a), permc_spec="COLAMD")
            self.backend = "scipy"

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
        if self.backend == "cholespy":
            x = np.empty_like(b)
            self._chol.solve(b, x)
            return x
        return self._lu.solve(b)
