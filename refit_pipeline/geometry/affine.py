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

Resolution independence. ||E_vᵀ W_v||² is the non-affine residual of a ring of k_v
members at rms distance r_v, about k_v r_v⁴ |D²φ|² (a second-order Taylor term), so it
shrinks like h⁴ with the edge length h. :func:`ring_weights` weighs ring v by
area_v / (k_v r_v⁴): the sum becomes a quadrature of ∫ |D²φ|² dA, the same energy at any
density. Whole vertex sets (seam outlines, layer clusters) are separate terms with their
own affine fit (:func:`affine_set_terms`), weighted as quadratures of their own integrals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .stencils import Stencils

__all__ = ["affine_projectors", "affine_laplacian", "affine_residuals", "stencil_rms", "ring_weights",
           "SetTerms", "affine_set_terms"]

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
    s = rest_edges.shape[1]
    q = _range_bases(rest_edges, cutoff)  # orthonormal basis of range(Ē)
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


def _range_bases(edges: np.ndarray, cutoff: float = EIGEN_CUTOFF) -> np.ndarray:
    """(g,s,3) orthonormal bases Q of range(Ē) (columns zero where a direction is dropped)."""
    gram = np.matmul(np.swapaxes(edges, 1, 2), edges)
    lam, u = np.linalg.eigh(gram)
    keep = lam > cutoff * np.maximum(lam[:, -1:], np.finfo(float).tiny)
    inv_sqrt = np.where(keep, 1.0 / np.sqrt(np.where(keep, lam, 1.0)), 0.0)
    return np.matmul(edges, u * inv_sqrt[:, None, :])


def affine_laplacian(rest_points: np.ndarray, stencils: Stencils,
                     weights: np.ndarray | None = None) -> sp.csr_matrix:
    """The affine-invariant Laplacian L = Σ_v α_v S_vᵀ W_v S_v.

    With W_v = I − Q_v Q_vᵀ (Q_v an orthonormal basis of range(Ē_v), at most 3 columns),
    L = Σ α_v S_vᵀ S_v − Bᵀ B: a weighted graph Laplacian minus the Gram matrix of a sparse
    B with 3 rows per stencil (√α_v Q_vᵀ S_v). Both are assembled by sparse kernels, which
    is faster than scattering every stencil's dense (n_v+1)² block.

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
    alpha = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    owner, member, weight = [], [], []
    b_rows, b_cols, b_vals = [], [], []
    n_rows = 0
    for s, verts, nb in _groups_by_size(stencils):
        q = _range_bases(rest_points[nb] - rest_points[verts][:, None, :])   # (g,s,3)
        a = alpha[verts]
        sq = np.sqrt(a)[:, None, None] * q
        g = verts.size
        # B: row (v, j) holds √α_v Q_v[:, j] at the members and minus their sum at v
        rows = n_rows + np.arange(3 * g).reshape(g, 3)
        n_rows += 3 * g
        idx = np.concatenate([nb, verts[:, None]], axis=1)                       # (g,s+1)
        b_rows.append(np.repeat(rows[:, :, None], s + 1, axis=2).reshape(-1))
        b_cols.append(np.repeat(idx[:, None, :], 3, axis=1).reshape(-1))
        b_vals.append(np.concatenate([np.swapaxes(sq, 1, 2), -sq.sum(axis=1)[:, :, None]], axis=2).reshape(-1))
        owner.append(np.repeat(verts, s))
        member.append(nb.reshape(-1))
        weight.append(np.repeat(a, s))
    if not owner:
        return sp.csr_matrix((n, n))
    # Σ α_v S_vᵀ S_v: every (member, owner) pair is an edge of weight α_v
    adj = sp.csr_matrix((np.concatenate(weight), (np.concatenate(member), np.concatenate(owner))), shape=(n, n))
    degree = np.asarray(adj.sum(axis=0)).ravel() + np.asarray(adj.sum(axis=1)).ravel()
    graph = sp.diags(degree) - adj - adj.T
    b = sp.csr_matrix((np.concatenate(b_vals), (np.concatenate(b_rows), np.concatenate(b_cols))), shape=(n_rows, n))
    lap = (graph - b.T @ b).tocsr()
    lap.sum_duplicates()
    return lap


def stencil_rms(rest_points: np.ndarray, stencils: Stencils) -> np.ndarray:
    """(n,) float: root-mean-square rest length of each vertex's stencil edges (0 if empty)."""
    sizes = stencils.sizes
    owner = np.repeat(np.arange(rest_points.shape[0]), sizes)
    sq = np.sum((rest_points[stencils.indices] - rest_points[owner]) ** 2, axis=1)
    tot = np.bincount(owner, weights=sq, minlength=rest_points.shape[0])
    return np.sqrt(tot / np.maximum(sizes, 1))


def ring_weights(rest_points: np.ndarray, stencils: Stencils, areas: np.ndarray) -> np.ndarray:
    """Per-ring energy weights area_v / (k_v r_v⁴): the rings' sum approximates ∫ |D²φ|² dA.

    Parameters
    ----------
    rest_points : (n,3) float
    stencils : Stencils
        One-ring stencils.
    areas : (n,) float
        Vertex areas (positive).

    Returns
    -------
    (n,) float, 0 for empty or collapsed stencils.
    """
    r = stencil_rms(rest_points, stencils)
    k = stencils.sizes
    ok = (k > 0) & (r > 0)
    w = np.zeros(rest_points.shape[0])
    w[ok] = areas[ok] / (k[ok] * r[ok] ** 4)
    return w


@dataclass
class SetTerms:
    """Affine-fit energies of whole vertex sets, as a sparse block of the system.

    The energy of set s is min over affine maps T_s of Σ_{i∈s} α_i ||x_i − T_s(x̄_i)||².
    With U_s an α-orthonormal basis of the affine functions on the set (Uᵀ diag(α) U = I),
    it is xᵀ (D − C Cᵀ) x with D = diag(α) and C = diag(√α) Ũ_s, where Ũ_s = diag(√α) U_s
    has orthonormal columns. C Cᵀ is dense on the set, so it enters the system through
    auxiliary unknowns t (one per basis function, the affine map's coefficients):

        [[B + D, −C], [−Cᵀ, I]] [x; t] = [b; 0]   ⇔   (B + D − C Cᵀ) x = b,

    which keeps a set of any size at O(set size) non-zeros and no fill.

    Attributes
    ----------
    diagonal : (n,) float
        D: Σ α_i over the sets holding vertex i.
    coupling : (n, a) scipy.sparse.csr_matrix
        C, one column per auxiliary unknown.
    """

    diagonal: np.ndarray
    coupling: sp.csr_matrix

    @property
    def n_aux(self) -> int:
        return self.coupling.shape[1]

    def system(self, base: sp.spmatrix) -> sp.csr_matrix:
        """The augmented (n + a) square system for a base matrix B (n × n)."""
        a = self.n_aux
        if a == 0:
            return sp.csr_matrix(base + sp.diags(self.diagonal))
        return sp.bmat([[base + sp.diags(self.diagonal), -self.coupling],
                        [-self.coupling.T, sp.identity(a)]], format="csr")

    def energy(self, points: np.ndarray) -> float:
        """Σ_s min_T Σ α ||x − T(x̄)||² at ``points`` (n,3)."""
        ct = self.coupling.T @ points
        return float(np.sum(self.diagonal[:, None] * points * points) - np.sum(ct * ct))


def affine_set_terms(rest_points: np.ndarray, sets: list[np.ndarray], weights: list[np.ndarray],
                     cutoff: float = 1e-8) -> SetTerms:
    """The affine-fit energy of every set (see :class:`SetTerms`).

    Parameters
    ----------
    rest_points : (n,3) float
    sets : list of (b_s,) int
        Member vertices of each set (distinct within a set; sets may overlap).
    weights : list of (b_s,) float
        α of each member, > 0.
    cutoff : float
        Basis directions with a singular value below this fraction of the largest are
        dropped (planar or collinear sets fit a smaller affine family).

    Returns
    -------
    SetTerms
    """
    n = rest_points.shape[0]
    diag = np.zeros(n)
    rows, cols, vals = [], [], []
    n_aux = 0
    by_size: dict[int, list[int]] = {}
    for k, members in enumerate(sets):
        if len(members) >= 5:  # four points or fewer always fit an affine map
            by_size.setdefault(len(members), []).append(k)
    for b, ks in sorted(by_size.items()):
        idx = np.stack([np.asarray(sets[k], dtype=np.int64) for k in ks])          # (g,b)
        alpha = np.stack([np.asarray(weights[k], dtype=np.float64) for k in ks])   # (g,b)
        p = rest_points[idx]
        centre = np.einsum("gb,gbi->gi", alpha, p) / alpha.sum(1, keepdims=True)
        q = p - centre[:, None, :]
        scale = np.sqrt(np.einsum("gb,gbi->g", alpha, q * q) / alpha.sum(1))
        q /= np.maximum(scale, np.finfo(float).tiny)[:, None, None]  # well-conditioned basis
        basis = np.concatenate([np.ones(idx.shape + (1,)), q], axis=2)            # (g,b,4)
        sqrt_a = np.sqrt(alpha)
        u, sv, _ = np.linalg.svd(sqrt_a[:, :, None] * basis, full_matrices=False)
        keep = sv > cutoff * sv[:, :1]                                             # (g,4)
        g_idx, j_idx = np.nonzero(keep)
        aux = n_aux + np.arange(g_idx.size)
        n_aux += g_idx.size
        rows.append(idx[g_idx].reshape(-1))
        cols.append(np.repeat(aux, b))
        vals.append((sqrt_a[g_idx] * u[g_idx, :, j_idx]).reshape(-1))
        np.add.at(diag, idx.reshape(-1), alpha.reshape(-1))
    if n_aux == 0:
        return SetTerms(diag, sp.csr_matrix((n, 0)))
    coupling = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(n, n_aux))
    return SetTerms(diag, coupling)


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
