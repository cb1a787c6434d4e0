"""Affine-invariant coordinates (after Budninskiy et al. 2017) and the system matrix.

For a vertex v with stencil N_v (n_v members) and rest positions x̄, let
Ē_v = [x̄_i - x̄_v]_{i in N_v} (here stored as an (n_v,3) array, the transpose of the
talk's 3×n_v). Then

    C_v = (Ē_vᵀ Ē_v)^+          (3×3 pseudo-inverse, relative eigenvalue cut-off)
    W_v = I - Ē_v C_v Ē_vᵀ      (n_v×n_v projector onto the null space of Ē_vᵀ)

and the energy ||E_vᵀ W_v||² of a deformed stencil E_v is the residual of the best affine
fit of E_v to Ē_v: any affine map of the stencil costs nothing. Summed over vertices,
the energy is tr(Xᵀ L X) with L = Σ_v S_vᵀ W_v S_v (S_v: n_v×N difference selector).

Assembly is vectorised by stencil size: vertices with equal n_v are processed as one
batch of small eigen-decompositions and one block of COO triplets.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .stencils import Stencils

__all__ = ["affine_projectors", "affine_laplacian", "affine_residuals", "stencil_rms"]

#: eigenvalues of Ē_vᵀĒ_v below this fraction of the largest are treated as zero, so
#: flat (planar) and collinear stencils still get a proper projector
EIGEN_CUTOFF = 1e-10


def affine_projectors(rest_edges: np.ndarray, cutoff: float = EIGEN_CUTOFF) -> np.ndarray:
    """Batch of projectors W = I - Ē (ĒᵀĒ)^+ Ēᵀ.

    Parameters
    ----------
    rest_edges : (g,s,3) float
        Rest-pose edge vectors Ē of g stencils of equal size s.

    Returns
    -------
    (g,s,s) float
        Symmetric projectors with W Ē = 0.
    """
    g, s, _ = rest_edges.shape
    gram = np.matmul(np.swapaxes(rest_edges, 1, 2), rest_edges)
    lam, u = np.linalg.eigh(gram)
    top = lam[:, -1:]
    keep = lam > cutoff * np.maximum(top, np.finfo(float).tiny)
    inv_sqrt = np.where(keep, 1.0 / np.sqrt(np.where(keep, lam, 1.0)), 0.0)
    q = np.matmul(rest_edges, u * inv_sqrt[:, None, :])  # orthonormal basis of range(Ē)
    w = -np.matmul(q, np.swapaxes(q, 1, 2))
    w[:, np.arange(s), np.arange(s)] += 1.0
    return w


def _groups_by_size(stencils: Stencils):
    sizes = stencils.sizes
    for s in np.unique(sizes):
        if s == 0:
            continue
        verts = np.flatnonzero(sizes == s)
        nb = stencils.indices[stencils.indptr[verts][:, None] + np.arange(s)[None, :]]
        yield s, verts, nb


def affine_laplacian(rest_points: np.ndarray, stencils: Stencils,
                     weights: np.ndarray | None = None) -> sp.csr_matrix:
    """The affine-invariant Laplacian L = Σ_v α_v S_vᵀ W_v S_v.

    Parameters
    ----------
    rest_points : (n,3) float
        Garment rest positions x̄.
    stencils : Stencils
    weights : (n,) float, optional
        Per-stencil energy weights α_v (default 1).

    Returns
    -------
    (n,n) scipy.sparse.csr_matrix, symmetric positive semi-definite, with L·(affine
    function of x̄) = 0.
    """
    n = rest_points.shape[0]
    rows, cols, vals = [], [], []
    for s, verts, nb in _groups_by_size(stencils):
        edges = rest_points[nb] - rest_points[verts][:, None, :]
        w = affine_projectors(edges)
        if weights is not None:
            w = w * weights[verts][:, None, None]
        w1 = w.sum(axis=2)  # (g,s) = W·1
        # local matrix over [nb..., v]: [[W, -W1], [-W1ᵀ, 1ᵀW1]]
        g = verts.size
        k = np.empty((g, s + 1, s + 1))
        k[:, :s, :s] = w
        k[:, :s, s] = -w1
        k[:, s, :s] = -w1
        k[:, s, s] = w1.sum(axis=1)
        idx = np.concatenate([nb, verts[:, None]], axis=1)
        rows.append(np.repeat(idx, s + 1, axis=1).reshape(-1))
        cols.append(np.tile(idx, (1, s + 1)).reshape(-1))
        vals.append(k.reshape(-1))
    if not rows:
        return sp.csr_matrix((n, n))
    lap = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    lap.sum_duplicates()
    return lap


def stencil_rms(rest_points: np.ndarray, stencils: Stencils) -> np.ndarray:
    """(n,) float: root-mean-square rest length of each vertex's stencil edges (0 if empty)."""
    sizes = stencils.sizes
    owner = np.repeat(np.arange(rest_points.shape[0]), sizes)
    sq = np.sum((rest_points[stencils.indices] - rest_points[owner]) ** 2, axis=1)
    tot = np.bincount(owner, weights=sq, minlength=rest_points.shape[0])
    return np.sqrt(tot / np.maximum(sizes, 1))


def affine_residuals(rest_points: np.ndarray, points: np.ndarray, stencils: Stencils) -> np.ndarray:
    """Per-vertex non-affine residual ||E_vᵀ W_v|| / ||Ē_v|| (0 for a locally affine deformation).

    Parameters
    ----------
    rest_points, points : (n,3) float
    stencils : Stencils

    Returns
    -------
    (n,) float, relative to the stencil's rest size (Frobenius norm of Ē_v); 0 where empty.
    """
    out = np.zeros(rest_points.shape[0])
    for s, verts, nb in _groups_by_size(stencils):
        rest = rest_points[nb] - rest_points[verts][:, None, :]
        cur = points[nb] - points[verts][:, None, :]
        w = affine_projectors(rest)
        r = np.matmul(w, cur)
        scale_rest = np.linalg.norm(rest.reshape(len(verts), -1), axis=1)
        scale_cur = np.linalg.norm(cur.reshape(len(verts), -1), axis=1)
        # measure relative to the deformed ring size so uniform scaling does not count
        scale = np.sqrt(np.maximum(scale_rest * scale_cur, 1e-300))
        out[verts] = np.linalg.norm(r.reshape(len(verts), -1), axis=1) / scale
    return out
