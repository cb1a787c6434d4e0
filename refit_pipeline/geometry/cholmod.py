"""CHOLMOD called directly, through ctypes, on the library cvxopt's wheels ship.

cvxopt's own interface leaves speed on the table in three places (figures:
docs/BENCHMARKS.md, "Speed against issue #18's goals" and "Figures behind code choices"):

- its ``solve`` loops over the right-hand sides, one memory-bound pass over the factor
  each; ``cholmod_l_solve`` takes all columns in one pass (BLAS3 on the supernodes), so
  several right-hand sides cost far less than one pass each (``bench/bench_solves.py``);
- every factor of a shifted system (the normal tightness, the post-pass pins) repeats the
  symbolic analysis of the same pattern; here a kept analysis is copied;
- it holds the GIL while it factors, so two factors cannot run on two cores; ctypes
  releases it.

cvxopt's wheels ship CHOLMOD as a shared library next to their extension, so no compiler
and no new dependency are needed. :func:`library` returns None where that library cannot
be found, has an unchecked layout or fails its self-test; :class:`.solver.SPDSolver` then
uses cvxopt's own interface.
"""

from __future__ import annotations

import ctypes
import glob
import os
import struct
from contextlib import contextmanager

import numpy as np

from .concurrency import lazy_import

__all__ = ["CholmodFactor", "CholmodLibrary", "library"]

_CHOLMOD_A = 0  # solve A x = b (CHOLMOD applies its permutation itself)
_CHOLMOD_LONG, _CHOLMOD_REAL, _CHOLMOD_DOUBLE = 2, 1, 0
_CHOLMOD_SUPERNODAL = 2
_COMMON_BYTES = 1 << 16  # sizeof(cholmod_common) is ~2.5 kB in CHOLMOD 3-5; cholmod_l_start fills it
# the head of cholmod_common as cholmod_l_start leaves it (CHOLMOD 3.0): dbound, grow0,
# grow1, grow2, maxrank, supernodal_switch, then ints from supernodal to final_resymbol;
# zrelax; nrelax; then ints from prefer_zomplex to print. Read back before any option is set.
_COMMON_HEAD = struct.Struct("=dddQQd7i4x3d3Q5i")
_COMMON_DEFAULTS = (0.0, 1.2, 1.2, 5, 8, 40.0, 1, 1, 1, 0, 1, 1, 0, 0.8, 0.1, 0.05, 4, 16, 48, 0, 1, 0, 0, 3)
_SUPERNODAL_AT, _PRINT_AT = 48, 144  # byte offsets of Common->supernodal and Common->print


class _Dense(ctypes.Structure):
    """``cholmod_dense`` (the same layout in CHOLMOD 1 to 5)."""

    _fields_ = [
        ("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t), ("nzmax", ctypes.c_size_t),
        ("d", ctypes.c_size_t), ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
        ("xtype", ctypes.c_int), ("dtype", ctypes.c_int),
    ]


class _Sparse(ctypes.Structure):
    """``cholmod_sparse`` (the same layout in CHOLMOD 1 to 5)."""

    _fields_ = [
        ("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t), ("nzmax", ctypes.c_size_t),
        ("p", ctypes.c_void_p), ("i", ctypes.c_void_p), ("nz", ctypes.c_void_p),
        ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
        ("stype", ctypes.c_int), ("itype", ctypes.c_int), ("xtype", ctypes.c_int),
        ("dtype", ctypes.c_int), ("sorted", ctypes.c_int), ("packed", ctypes.c_int),
    ]


class _FactorHead(ctypes.Structure):
    """The first fields of ``cholmod_factor`` (the same in CHOLMOD 3 to 5): n, minor (< n where A
    is not positive definite), the fill-reducing permutation and the column counts of L."""

    _fields_ = [("n", ctypes.c_size_t), ("minor", ctypes.c_size_t), ("Perm", ctypes.c_void_p),
                ("ColCount", ctypes.c_void_p)]


def _library_paths(cvxopt_dir: str) -> list[str]:
    """Where the CHOLMOD cvxopt loaded lives: the process's own mappings first (Linux), then the wheel's folders."""
    paths = []
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "libcholmod" in line})
    except OSError:
        pass
    for folder in ("cvxopt.libs", "cvxopt/.dylibs", ".dylibs"):
        paths += sorted(glob.glob(os.path.join(cvxopt_dir, "..", folder, "libcholmod*")))
    return paths


class CholmodFactor:
    """A CHOLMOD factor (symbolic or numeric) of an (n,n) matrix, freed with this object."""

    def __init__(self, lib: "CholmodLibrary", pointer: int, n: int):
        self._lib, self.pointer, self.n = lib, pointer, int(n)

    def __del__(self):
        if getattr(self, "pointer", None):
            self._lib._free_factor(self.pointer)
            self.pointer = None


class CholmodLibrary:
    """Analysis, factorisation and multi-column solves of one CHOLMOD shared library.

    Every call starts and finishes its own ``cholmod_common``: no state is shared, so calls
    may run in threads, and no workspace outlives a call.

    Parameters
    ----------
    path : str
        The CHOLMOD shared library (the one cvxopt's extension loaded).

    Raises
    ------
    OSError
        If the library is not CHOLMOD 3 to 5 or its ``cholmod_common`` does not start as checked.
    """

    def __init__(self, path: str):
        lib = ctypes.CDLL(path)  # an already-loaded library: the same instance as cvxopt's
        vp, sp_, dp = ctypes.c_void_p, ctypes.POINTER(_Sparse), ctypes.POINTER(_Dense)
        for name, restype, argtypes in (
            ("cholmod_l_start", ctypes.c_int, [vp]),
            ("cholmod_l_finish", ctypes.c_int, [vp]),
            ("cholmod_l_analyze", vp, [sp_, vp]),
            ("cholmod_l_analyze_p", vp, [sp_, vp, vp, ctypes.c_size_t, vp]),
            ("cholmod_l_factorize", ctypes.c_int, [sp_, vp, vp]),
            ("cholmod_l_copy_factor", vp, [vp, vp]),
            ("cholmod_l_free_factor", ctypes.c_int, [ctypes.POINTER(vp), vp]),
            ("cholmod_l_solve", dp, [ctypes.c_int, vp, dp, vp]),
            ("cholmod_l_free_dense", ctypes.c_int, [ctypes.POINTER(dp), vp]),
        ):
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = restype, argtypes
        version = (ctypes.c_int * 3)()
        lib.cholmod_l_version(version)
        if not 3 <= version[0] <= 5:
            raise OSError(f"CHOLMOD {tuple(version)} at {path}: only versions 3-5 were checked")
        self.version, self.path, self._lib, self._checked = tuple(version), path, lib, False
        with self._common() as common:
            head = _COMMON_HEAD.unpack_from(common.raw, 0)
        if not np.allclose(head, _COMMON_DEFAULTS, rtol=0, atol=1e-12):
            raise OSError(f"CHOLMOD {self.version} at {path}: cholmod_common is not laid out as checked")
        self._checked = True  # options may be set

    @contextmanager
    def _common(self, supernodal: bool = False):
        common = ctypes.create_string_buffer(_COMMON_BYTES)
        self._lib.cholmod_l_start(common)
        if self._checked:
            struct.pack_into("=i", common, _PRINT_AT, 0)  # errors are raised here, not printed
            if supernodal:
                struct.pack_into("=i", common, _SUPERNODAL_AT, _CHOLMOD_SUPERNODAL)
        try:
            yield common
        finally:
            self._lib.cholmod_l_finish(common)

    @staticmethod
    def _sparse(lower) -> _Sparse:
        """A ``cholmod_sparse`` view of ``lower``: (indptr, indices, data), its lower triangle by columns."""
        indptr, indices, data = lower
        n = len(indptr) - 1
        return _Sparse(n, n, len(data), indptr.ctypes.data, indices.ctypes.data, None, data.ctypes.data, None,
                       -1, _CHOLMOD_LONG, _CHOLMOD_REAL, _CHOLMOD_DOUBLE, 1, 1)

    def analyze(self, lower, ordering: np.ndarray | None = None) -> CholmodFactor:
        """Supernodal symbolic analysis: AMD ordering (as cvxopt's ``symbolic``), or the better of
        AMD and ``ordering``.

        Parameters
        ----------
        lower : tuple of (n+1,) int64, (nnz,) int64, (nnz,) float64
            CSC arrays of the lower triangle, row indices sorted within each column.
        ordering : (n,) int, optional
            A fill-reducing permutation (row i of the permuted matrix is row ``ordering[i]``).
            CHOLMOD's default strategy then tries it and AMD and keeps the one with the
            smaller factor.
        """
        a = self._sparse(lower)
        with self._common(supernodal=True) as common:
            if ordering is None:
                pointer = self._lib.cholmod_l_analyze(ctypes.byref(a), common)
            else:
                perm = np.ascontiguousarray(ordering, dtype=np.int64)
                if perm.shape != (a.nrow,):
                    raise ValueError(f"ordering has shape {perm.shape}, the matrix {a.nrow} rows")
                pointer = self._lib.cholmod_l_analyze_p(ctypes.byref(a), perm.ctypes.data, None, 0, common)
        if not pointer:
            raise MemoryError("cholmod_l_analyze failed")
        return CholmodFactor(self, pointer, a.nrow)

    @staticmethod
    def factor_flops(factor: CholmodFactor) -> float:
        """Σ c_j² over the column counts c_j of L: the work of factoring, up to a constant."""
        head = _FactorHead.from_address(factor.pointer)
        counts = np.ctypeslib.as_array(ctypes.cast(head.ColCount, ctypes.POINTER(ctypes.c_int64)), shape=(factor.n,))
        return float(np.sum(counts.astype(np.float64) ** 2))

    @staticmethod
    def permutation(factor: CholmodFactor) -> np.ndarray:
        """(n,) int64: the fill-reducing permutation the analysis chose (a copy)."""
        head = _FactorHead.from_address(factor.pointer)
        return np.ctypeslib.as_array(ctypes.cast(head.Perm, ctypes.POINTER(ctypes.c_int64)), shape=(factor.n,)).copy()

    def copy(self, factor: CholmodFactor) -> CholmodFactor:
        """A copy of ``factor`` (of a symbolic one: its analysis, to factor another matrix of that pattern)."""
        with self._common() as common:
            pointer = self._lib.cholmod_l_copy_factor(factor.pointer, common)
        if not pointer:
            raise MemoryError("cholmod_l_copy_factor failed")
        return CholmodFactor(self, pointer, factor.n)

    def factorize(self, factor: CholmodFactor, lower) -> None:
        """Numeric Cholesky factorisation of ``lower`` into ``factor`` (its analysis); runs without the GIL.

        Raises
        ------
        ArithmeticError
            If the matrix is not positive definite.
        """
        a = self._sparse(lower)
        with self._common() as common:
            ok = self._lib.cholmod_l_factorize(ctypes.byref(a), factor.pointer, common)
        head = _FactorHead.from_address(factor.pointer)
        if not ok:
            raise MemoryError("cholmod_l_factorize failed")
        if head.minor < head.n:
            raise ArithmeticError("CHOLMOD met a pivot that is not positive")

    def solve(self, factor: CholmodFactor, rhs: np.ndarray) -> np.ndarray:
        """Solve A x = rhs with a numeric factor of A, all columns in one pass.

        Parameters
        ----------
        factor : CholmodFactor
        rhs : (n,k) float

        Returns
        -------
        (n,k) float64
        """
        b = np.asfortranarray(rhs, dtype=np.float64)
        n, k = b.shape
        dense = _Dense(n, k, n * k, n, b.ctypes.data, None, _CHOLMOD_REAL, _CHOLMOD_DOUBLE)
        with self._common() as common:
            result = self._lib.cholmod_l_solve(_CHOLMOD_A, factor.pointer, ctypes.byref(dense), common)
            if not result:
                raise ArithmeticError("cholmod_l_solve failed")
            x = result.contents
            try:
                values = ctypes.cast(x.x, ctypes.POINTER(ctypes.c_double))
                out = np.ctypeslib.as_array(values, shape=(x.ncol, x.d))[:, :x.nrow].T.copy()
            finally:
                self._lib.cholmod_l_free_dense(ctypes.byref(result), common)
        return out

    def _free_factor(self, pointer: int) -> None:
        handle = ctypes.c_void_p(pointer)
        with self._common() as common:
            self._lib.cholmod_l_free_factor(ctypes.byref(handle), common)


def lower_triangle(matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSC arrays (indptr, indices, data) of the lower triangle of a scipy sparse (n,n) matrix.

    int64 indices, sorted within each column, duplicates summed: what :meth:`CholmodLibrary.analyze` takes.
    """
    import scipy.sparse as sp  # noqa: PLC0415

    coo = sp.coo_matrix(matrix)
    keep = coo.row >= coo.col  # a mask: much faster than sp.tril on large systems
    low = sp.csc_matrix((coo.data[keep], (coo.row[keep], coo.col[keep])), shape=coo.shape)
    low.sum_duplicates()
    low.sort_indices()
    return (low.indptr.astype(np.int64), low.indices.astype(np.int64),
            np.ascontiguousarray(low.data, dtype=np.float64))


def cvxopt_lower(cvxopt, lower):
    """``lower`` (:func:`lower_triangle`'s arrays) as a cvxopt spmatrix, for cvxopt's own interface."""
    indptr, indices, data = lower
    columns = np.repeat(np.arange(len(indptr) - 1, dtype=np.int64), np.diff(indptr))
    n = len(indptr) - 1
    return cvxopt.spmatrix(data, cvxopt.matrix(indices), cvxopt.matrix(columns), size=(n, n))


_LIBRARY: list = []  # [CholmodLibrary or None] once looked for


def library() -> CholmodLibrary | None:
    """The process's CHOLMOD, or None where cvxopt's cannot be used so. Looked for once.

    A library is taken only if it factors and solves a small system as cvxopt does, to
    round-off, and reports a matrix that is not positive definite.
    """
    if _LIBRARY:
        return _LIBRARY[0]
    found = None
    try:
        cvxopt = lazy_import("cvxopt")  # optional accelerator
        lazy_import("cvxopt.cholmod")
    except ImportError:
        _LIBRARY.append(None)
        return None
    for path in _library_paths(os.path.dirname(cvxopt.__file__)):
        try:
            candidate = CholmodLibrary(path)
            if _self_test(candidate, cvxopt):
                found = candidate
                break
        except (OSError, AttributeError, ValueError, ArithmeticError, MemoryError):
            continue
    _LIBRARY.append(found)
    return found


def _self_test(candidate: CholmodLibrary, cvxopt) -> bool:
    """Does ``candidate`` solve a 1-D Laplacian + identity as cvxopt does, and refuse an indefinite one?"""
    import scipy.sparse as sp  # noqa: PLC0415

    n = 40
    a = sp.diags([np.full(n - 1, -1.0), np.full(n, 3.0), np.full(n - 1, -1.0)], [-1, 0, 1]).tocsc()
    low = lower_triangle(a)
    factor = candidate.analyze(low)
    candidate.factorize(factor, low)
    rhs = np.linspace(-1.0, 2.0, 3 * n).reshape(n, 3)
    expected = cvxopt.matrix(rhs)
    cvxopt.cholmod.linsolve(cvxopt_lower(cvxopt, low), expected, uplo="L")
    if not np.allclose(candidate.solve(factor, rhs), np.array(expected), rtol=0, atol=1e-12):
        return False
    indefinite = (low[0], low[1], np.where(low[1] == np.repeat(np.arange(n), np.diff(low[0])), -3.0, low[2]))
    try:
        candidate.factorize(candidate.analyze(indefinite), indefinite)
    except ArithmeticError:
        return True
    return False
