"""METIS's nested dissection called directly, through ctypes, on the library pymetis ships.

pymetis's own call holds the GIL for the whole ordering (long, on the largest systems)
and first copies the graph into Python-level sequences; its extension module also
exports METIS's C entry points, and a call through ctypes releases the GIL, so the
ordering can run beside the AMD analysis of the same pattern (:mod:`.solver`) and beside
other refits. Same METIS, same default options, so the same permutation as pymetis's.

:func:`node_nd` uses the direct call where the library is found, its index type is 64 bits
wide and it orders a small graph exactly as pymetis does; otherwise pymetis's own call.
"""

from __future__ import annotations

import ctypes

import numpy as np

from .concurrency import lazy_import

__all__ = ["node_nd", "direct_library"]

_METIS_OK = 1
_NOPTIONS = 40  # METIS_NOPTIONS in METIS 5.1 and 5.2
_OPTIONS_BUFFER = 128  # idx_t slots allocated for the options: room for a later METIS's longer array
_SENTINEL = 7

_LIBRARY: list = []  # [ctypes.CDLL or None] once looked for


def node_nd(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """METIS_NodeND's fill-reducing permutation of a graph.

    Parameters
    ----------
    indptr : (n+1,) int
    indices : (m,) int
        CSR adjacency of a symmetric graph without self-loops (both directions stored).

    Returns
    -------
    (n,) int64
        ``perm``: row i of the ordered matrix is row ``perm[i]``.
    """
    lib = direct_library()
    if lib is None:
        return _pymetis_nd(indptr, indices)
    return _direct_nd(lib, indptr, indices)


def _pymetis_nd(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    pymetis = lazy_import("pymetis")
    perm = pymetis.nested_dissection(adjacency=pymetis.CSRAdjacency(indptr, indices))[0]
    return np.asarray(perm, dtype=np.int64)


def _direct_nd(lib, indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    n = len(indptr) - 1
    xadj = np.ascontiguousarray(indptr, dtype=np.int64)
    adjncy = np.ascontiguousarray(indices, dtype=np.int64)
    options = np.full(_OPTIONS_BUFFER, -1, dtype=np.int64)
    lib.METIS_SetDefaultOptions(options.ctypes.data)
    nvtxs = np.array([n], dtype=np.int64)
    perm = np.empty(n, dtype=np.int64)
    iperm = np.empty(n, dtype=np.int64)
    status = lib.METIS_NodeND(nvtxs.ctypes.data, xadj.ctypes.data, adjncy.ctypes.data, None,
                              options.ctypes.data, perm.ctypes.data, iperm.ctypes.data)
    if status != _METIS_OK:
        raise MemoryError(f"METIS_NodeND failed (status {status}) on a graph of {n} vertices")
    return perm


def direct_library():
    """pymetis's extension module as a ctypes library with METIS's entry points, or None
    where it cannot be used so. Looked for once."""
    if _LIBRARY:
        return _LIBRARY[0]
    found = None
    try:
        internal = lazy_import("pymetis._internal")
        lib = ctypes.CDLL(internal.__file__)
        lib.METIS_SetDefaultOptions.argtypes = [ctypes.c_void_p]
        lib.METIS_SetDefaultOptions.restype = ctypes.c_int
        lib.METIS_NodeND.argtypes = [ctypes.c_void_p] * 7
        lib.METIS_NodeND.restype = ctypes.c_int
        if _index_is_64_bits(lib) and _self_test(lib):
            found = lib
    except (ImportError, OSError, AttributeError, MemoryError):
        found = None
    _LIBRARY.append(found)
    return found


def _index_is_64_bits(lib) -> bool:
    """Does METIS's idx_t have 64 bits? METIS_SetDefaultOptions writes METIS_NOPTIONS idx_t
    (-1 each, 40 in METIS 5.1-5.2) into a buffer of sentinels: with 64-bit indices at least the
    first 40 int64 read -1, with 32-bit ones only the first 20."""
    options = np.full(_OPTIONS_BUFFER, _SENTINEL, dtype=np.int64)
    if lib.METIS_SetDefaultOptions(options.ctypes.data) != _METIS_OK:
        return False
    written = int(np.argmax(options != -1)) if (options != -1).any() else _OPTIONS_BUFFER
    return written >= _NOPTIONS and bool(np.all(options[written:] == _SENTINEL))


def _self_test(lib) -> bool:
    """Does the direct call order a 12 x 12 grid exactly as pymetis does?"""
    side = 12
    ids = np.arange(side * side).reshape(side, side)
    pairs = np.concatenate([np.stack([ids[:, :-1].ravel(), ids[:, 1:].ravel()], 1),
                            np.stack([ids[:-1, :].ravel(), ids[1:, :].ravel()], 1)])
    both = np.concatenate([pairs, pairs[:, ::-1]])
    both = both[np.lexsort((both[:, 1], both[:, 0]))]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(both[:, 0], minlength=side * side))])
    indices = both[:, 1]
    got = _direct_nd(lib, indptr, indices)
    return np.array_equal(got, _pymetis_nd(indptr, indices)) and np.array_equal(np.sort(got), np.arange(side * side))
