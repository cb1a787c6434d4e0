"""CHOLMOD's multi-column solve on cvxopt's factors, through ctypes.

cvxopt's ``cholmod.solve`` loops over the right-hand sides, one pass over the factor
each; on the layered tops (12.6M non-zeros) a pass is ~20 ms and memory-bound. CHOLMOD's
own ``cholmod_l_solve`` takes all columns in one pass (BLAS3 on the supernodes), so 3
columns cost ~1.5 passes and 6 about 2 (docs/BENCHMARKS.md, "Engine speed"). cvxopt's
wheels ship CHOLMOD as a shared library next to their extension; this module calls that
same library on the factor cvxopt made, so no compiler and no new dependency are needed.

It is an accelerator: :func:`block_solver` returns None where the library cannot be found
or fails its self-test against cvxopt's own solve, and the caller falls back to cvxopt.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading

import numpy as np

__all__ = ["CholmodBlockSolver", "block_solver"]

_CAPSULE = b"CHOLMOD FACTOR D L"  # cvxopt's name for a real factor of the long-int interface
_CHOLMOD_A = 0  # solve A x = b (CHOLMOD applies its permutation itself)
_CHOLMOD_REAL, _CHOLMOD_DOUBLE = 1, 0
_COMMON_BYTES = 1 << 16  # sizeof(cholmod_common) is ~2.5 kB in CHOLMOD 3-5; cholmod_l_start fills it


class _Dense(ctypes.Structure):
    """``cholmod_dense``: the same layout in CHOLMOD 1 to 5."""

    _fields_ = [
        ("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t), ("nzmax", ctypes.c_size_t),
        ("d", ctypes.c_size_t), ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
        ("xtype", ctypes.c_int), ("dtype", ctypes.c_int),
    ]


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


class CholmodBlockSolver:
    """``cholmod_l_solve`` of one shared library, with one ``cholmod_common`` per thread.

    Parameters
    ----------
    path : str
        The CHOLMOD shared library (the one cvxopt's extension loaded).
    """

    def __init__(self, path: str):
        lib = ctypes.CDLL(path)  # an already-loaded library: the same instance as cvxopt's
        lib.cholmod_l_start.argtypes = [ctypes.c_void_p]
        lib.cholmod_l_solve.restype = ctypes.POINTER(_Dense)
        lib.cholmod_l_solve.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.POINTER(_Dense), ctypes.c_void_p]
        lib.cholmod_l_free_dense.argtypes = [ctypes.POINTER(ctypes.POINTER(_Dense)), ctypes.c_void_p]
        version = (ctypes.c_int * 3)()
        lib.cholmod_l_version(version)
        if not 3 <= version[0] <= 5:
            raise OSError(f"CHOLMOD {tuple(version)} at {path}: only versions 3-5 were checked")
        self.version = tuple(version)
        self.path = path
        self._lib = lib
        self._local = threading.local()
        get = ctypes.pythonapi.PyCapsule_GetPointer
        get.restype, get.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
        self._factor_pointer = get

    def _common(self):
        common = getattr(self._local, "common", None)
        if common is None:
            common = ctypes.create_string_buffer(_COMMON_BYTES)
            self._lib.cholmod_l_start(common)
            self._local.common = common
        return common

    def solve(self, factor, rhs: np.ndarray) -> np.ndarray:
        """Solve A x = rhs with cvxopt's factor of A.

        Parameters
        ----------
        factor : PyCapsule
            ``cvxopt.cholmod.symbolic`` + ``numeric`` output.
        rhs : (n,k) float

        Returns
        -------
        (n,k) float64

        Raises
        ------
        ArithmeticError
            If CHOLMOD refuses the solve (a wrong factor type).
        """
        pointer = self._factor_pointer(factor, _CAPSULE)
        b = np.asfortranarray(rhs, dtype=np.float64)
        n, k = b.shape
        dense = _Dense(n, k, n * k, n, b.ctypes.data, None, _CHOLMOD_REAL, _CHOLMOD_DOUBLE)
        common = self._common()
        result = self._lib.cholmod_l_solve(_CHOLMOD_A, pointer, ctypes.byref(dense), common)
        if not result:
            raise ArithmeticError("cholmod_l_solve failed")
        x = result.contents
        try:
            values = ctypes.cast(x.x, ctypes.POINTER(ctypes.c_double))
            out = np.ctypeslib.as_array(values, shape=(x.ncol, x.d))[:, :x.nrow].T.copy()
        finally:
            self._lib.cholmod_l_free_dense(ctypes.byref(result), common)
        return out


_SOLVER: list = []  # [CholmodBlockSolver or None] once looked for


def block_solver() -> CholmodBlockSolver | None:
    """The process's block solver, or None where cvxopt's CHOLMOD cannot be used so.

    Looked for once. A library is taken only if its solve of a small system matches
    cvxopt's own to round-off.
    """
    if _SOLVER:
        return _SOLVER[0]
    found = None
    try:
        import cvxopt  # noqa: PLC0415 - optional accelerator
        import cvxopt.cholmod  # noqa: PLC0415
    except ImportError:
        _SOLVER.append(None)
        return None
    for path in _library_paths(os.path.dirname(cvxopt.__file__)):
        try:
            candidate = CholmodBlockSolver(path)
            if _self_test(candidate, cvxopt):
                found = candidate
                break
        except (OSError, AttributeError, ValueError, ArithmeticError):
            continue
    _SOLVER.append(found)
    return found


def _self_test(candidate: CholmodBlockSolver, cvxopt) -> bool:
    """Does ``candidate`` solve a 1-D Laplacian + identity like cvxopt does?"""
    n = 40
    rows = np.r_[np.arange(n), np.arange(1, n)].astype(np.int64)
    cols = np.r_[np.arange(n), np.arange(n - 1)].astype(np.int64)
    values = np.r_[np.full(n, 3.0), np.full(n - 1, -1.0)]
    lower = cvxopt.spmatrix(values, cvxopt.matrix(rows), cvxopt.matrix(cols), size=(n, n))
    factor = cvxopt.cholmod.symbolic(lower)
    cvxopt.cholmod.numeric(lower, factor)
    rhs = np.linspace(-1.0, 2.0, 3 * n).reshape(n, 3)
    expected = cvxopt.matrix(rhs)
    cvxopt.cholmod.solve(factor, expected)
    return bool(np.allclose(candidate.solve(factor, rhs), np.array(expected), rtol=0, atol=1e-12))
