"""Small array helpers shared by the geometry modules (numpy only).

Each helper is one fixed numpy expression, named, so that every caller does the same
floating-point operations in the same order. That is why the two ways of measuring rows
are kept apart: :func:`unitize` divides
by ``np.linalg.norm``, while :func:`row_dots` and :func:`row_lengths` use ``np.einsum``.
The two can round differently in the last bit, so one must not stand in for the other.
"""

from __future__ import annotations

import numpy as np

__all__ = ["unitize", "row_dots", "row_lengths"]


def unitize(vectors: np.ndarray, floor: float, out: np.ndarray | None = None) -> np.ndarray:
    """Rows divided by their length, with the length floored at ``floor``.

    ``vectors / np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), floor)``: rows
    longer than ``floor`` come out unit length. A zero row stays zero, because it is
    divided by ``floor`` and not by 0.

    Parameters
    ----------
    vectors : (n,d) float
    floor : float
        The smallest length divided by (> 0: 1e-300 in the engine, so that only exact
        zeros are spared; the renderer uses 1e-12).
    out : (n,d) float, optional
        Where to write the result, e.g. ``vectors`` itself to normalise in place
        (``vectors /= ...``).

    Returns
    -------
    (n,d) float
        ``out`` when given, else a new array.
    """
    return np.divide(vectors, np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), floor), out=out)


def row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The dot product of each row of ``a`` with the same row of ``b``.

    ``np.einsum("ij,ij->i", a, b)``: there is no (n,d) temporary, unlike ``(a * b).sum(1)``,
    which can also round differently.

    Parameters
    ----------
    a, b : (n,d) float

    Returns
    -------
    (n,) float
    """
    return np.einsum("ij,ij->i", a, b)


def row_lengths(a: np.ndarray) -> np.ndarray:
    """The length of each row: ``np.sqrt(row_dots(a, a))``.

    This is the einsum form, which is not bit-identical to ``np.linalg.norm(a, axis=1)``.

    Parameters
    ----------
    a : (n,d) float

    Returns
    -------
    (n,) float, >= 0
    """
    return np.sqrt(row_dots(a, a))
