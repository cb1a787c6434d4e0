"""Stencils: which vertices each garment vertex is kept affinely consistent with.

A stencil N_v is a set of other garment vertices. The relaxation keeps the shape of
every stencil up to an affine map, so the stencil choice decides what is preserved:

- one-ring: vertices sharing a face with v (local shape, edge spans);
- seam sets: every vertex on a sewing panel's boundary gets that boundary (panels keep
  their outline up to an affine map, so seams stay straight and matched);
- clusters: garment vertices bound to the same body face get each other (layers and
  fold-overs keep their stacking order and spacing). Only body faces covered by two or
  more garment sheets form clusters: on a single sheet the one-rings already hold those
  vertices together, and skipping them keeps the matrix as sparse as the one-ring.

Cost bound: a set of B members appended to each of its members makes a dense B×B block
in the system matrix (and a stencil of size ~B per member, which costs (B+1)² matrix
entries). Sets larger than the bound are therefore thinned:

- seam sets (``max_set_size``): the outline is split into that many regions and every
  member takes one vertex of each region, in turn (:func:`spread_subsets`), so each
  member is still tied to the whole outline and every member carries the same load. A
  fixed subset shared by all members pinned those few vertices to the panel's affine map
  and kinked the garment around them (the sample tshirt on the elder: 12 spikes of up to
  4.75 edge lengths, none after).
- clusters (``max_cluster_size``): height quantiles, so every stacked layer is
  represented; every member gets the subset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from scipy.sparse.csgraph import connected_components

from .mesh import Mesh

__all__ = [
    "Stencils",
    "one_ring_pattern",
    "panel_boundary_sets",
    "cluster_sets",
    "sheet_labels",
    "build_stencils",
    "farthest_point_subset",
    "spread_subsets",
]


@dataclass
class Stencils:
    """Per-vertex stencils in CSR layout.

    Attributes
    ----------
    indptr : (n+1,) int
    indices : (nnz,) int
        ``indices[indptr[v]:indptr[v+1]]`` are the stencil members of v (sorted, v excluded).
    """

    indptr: np.ndarray
    indices: np.ndarray

    @property
    def sizes(self) -> np.ndarray:
        """(n,) int stencil size of every vertex."""
        return np.diff(self.indptr)

    def of(self, v: int) -> np.ndarray:
        return self.indices[self.indptr[v]:self.indptr[v + 1]]

    @classmethod
    def from_pattern(cls, pattern: sp.spmatrix) -> "Stencils":
        m = sp.csr_matrix(pattern, copy=True)
        m.setdiag(0)
        m.eliminate_zeros()
        m.sort_indices()
        return cls(m.indptr.astype(np.int64), m.indices.astype(np.int64))


def one_ring_pattern(mesh: Mesh) -> sp.csr_matrix:
    """(n,n) sparse 0/1: v's one-ring, all vertices sharing a face with v."""
    return mesh.topology.vertex_adjacency


def farthest_point_subset(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` farthest-point samples of ``points`` (deterministic).

    Parameters
    ----------
    points : (b,3) float
    k : int

    Returns
    -------
    (min(k,b),) int, sorted.
    """
    b = points.shape[0]
    if b <= k:
        return np.arange(b)
    chosen = np.empty(k, dtype=np.int64)
    # start from the point farthest from the centroid so the result is order-independent
    chosen[0] = int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1)))
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    for i in range(1, k):
        chosen[i] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(points - points[chosen[i]], axis=1))
    return np.sort(chosen)


def panel_boundary_sets(mesh: Mesh) -> list[np.ndarray]:
    """Boundary vertices of every UV island (sewing panel).

    A panel's boundary is made of the mesh edges that only one face of the panel uses:
    seams (where the neighbour face belongs to another panel) and open borders (hems).

    Returns
    -------
    list of (b_i,) int arrays, one per panel with a boundary; empty without UVs.
    """
    islands = mesh.uv_islands()
    if islands is None:
        return []
    t = mesh.topology
    a = t.face_vertex_indices
    b = t.face_vertex_indices[t.corner_next]
    n = np.int64(mesh.n_vertices)
    isl = islands[t.corner_face].astype(np.int64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    # count each (island, edge) pair; count 1 means boundary of that island
    key = (isl * n + lo) * n + hi
    uniq, counts = np.unique(key, return_counts=True)
    bnd = uniq[counts == 1]
    b_isl, rest = np.divmod(bnd, n * n)
    b_lo, b_hi = np.divmod(rest, n)
    sets = []
    order = np.argsort(b_isl, kind="stable")
    b_isl, b_lo, b_hi = b_isl[order], b_lo[order], b_hi[order]
    cut = np.flatnonzero(np.diff(b_isl)) + 1
    for lo_i, hi_i in zip(np.split(b_lo, cut), np.split(b_hi, cut)):
        sets.append(np.unique(np.concatenate([lo_i, hi_i])))
    return sets


def sheet_labels(mesh: Mesh, binding_faces: np.ndarray) -> np.ndarray:
    """(n,) int: connected patches of garment vertices that share a binding face.

    Two face-sharing garment vertices bound to the same body face are one patch of one
    sheet. A body face whose garment vertices fall into several patches is covered by
    several sheets: stacked layers, or both sides of a fold-over.
    """
    adj = mesh.topology.vertex_adjacency.tocoo()
    keep = binding_faces[adj.row] == binding_faces[adj.col]
    n = mesh.n_vertices
    g = sp.csr_matrix((np.ones(int(keep.sum())), (adj.row[keep], adj.col[keep])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def cluster_sets(binding_faces: np.ndarray, heights: np.ndarray | None = None,
                 sheets: np.ndarray | None = None) -> list[np.ndarray]:
    """Garment vertices grouped by the body face they are bound to.

    Parameters
    ----------
    binding_faces : (n,) int
        Body face of every garment vertex.
    heights : (n,) float, optional
        Signed offset above the body; used to order members so a subset keeps every layer.
    sheets : (n,) int, optional
        :func:`sheet_labels`; when given, only faces covered by two or more sheets form
        clusters (a single sheet is already held together by its one-rings).

    Returns
    -------
    list of (c_i,) int arrays with c_i >= 2, each ordered by height when given.
    """
    binding_faces = np.asarray(binding_faces)
    order = np.lexsort((heights if heights is not None else np.zeros(len(binding_faces)), binding_faces))
    f = binding_faces[order]
    cut = np.flatnonzero(np.diff(f)) + 1
    if sheets is not None:
        # faces whose members span >= 2 sheet patches
        pair = np.unique(np.stack([binding_faces, sheets], 1), axis=0)
        faces, n_sheets = np.unique(pair[:, 0], return_counts=True)
        multi = set(faces[n_sheets >= 2].tolist())
        groups = [g for g in np.split(order, cut) if g.size >= 2 and int(binding_faces[g[0]]) in multi]
        return groups
    return [g for g in np.split(order, cut) if g.size >= 2]


def spread_subsets(points: np.ndarray, members: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Give every member of a large set one vertex from each of ``k`` regions of the set.

    The set is split into ``k`` regions (farthest-point centres, nearest-centre
    assignment); member ``j`` takes the ``j``-th vertex of every region in turn. Each
    member's stencil still spans the whole set, and the load is even: every member is
    picked about ``k`` times. One subset shared by all members instead pins those few
    vertices to the set's affine map (hundreds of stencils each) and kinks the surface
    around them. The price is fill: the picks link the whole outline, so the Cholesky
    factor of a garment with seams is 2-3.5x slower to compute (0.6 -> 1.9 s at 50k
    vertices, 1.7 -> 6-7 s for the sample tshirt + hoodie); fewer, steadier rounds make
    the refit itself about as fast.

    Parameters
    ----------
    points : (n, 3) float
    members : (b,) int
        The set's vertex indices.
    k : int
        Regions (stencil members taken from the set per vertex).

    Returns
    -------
    rows, cols : (b * min(k, b),) int
        Pairs (member, appended vertex); a member may meet itself (stencils drop v).
    """
    members = np.asarray(members, dtype=np.int64)
    b = members.size
    if b <= k:
        return np.repeat(members, b), np.tile(members, b)
    p = points[members]
    centres = farthest_point_subset(p, k)
    dist = np.linalg.norm(p[:, None, :] - p[centres][None, :, :], axis=2)
    region = np.argmin(dist, axis=1)
    j = np.arange(b)
    cols = []
    for c in range(len(centres)):
        grp = members[region == c]  # never empty: holds its centre
        cols.append(grp[j % grp.size])
    return np.tile(members, len(centres)), np.concatenate(cols)


def _set_subset_ordered(members: np.ndarray, k: int) -> np.ndarray:
    """Evenly spaced members of an ordered set (height quantiles), at most k."""
    if members.size <= k:
        return members
    return members[np.round(np.linspace(0, members.size - 1, k)).astype(np.int64)]


def _append_sets(rows: list, cols: list, members: np.ndarray, subset: np.ndarray):
    r = np.repeat(members, subset.size)
    c = np.tile(subset, members.size)
    rows.append(r)
    cols.append(c)


def build_stencils(
    mesh: Mesh,
    *,
    seams: bool = True,
    binding_faces: np.ndarray | None = None,
    heights: np.ndarray | None = None,
    max_set_size: int = 24,
    max_cluster_size: int = 8,
) -> Stencils:
    """Stencils of every garment vertex: one-ring, plus seam sets and clusters if asked.

    Parameters
    ----------
    mesh : Mesh
        The garment (several garments concatenated for a layer group).
    seams : bool
        Append panel boundary sets (needs UVs; silently none without).
    binding_faces : (n,) int, optional
        Body face per garment vertex; when given, same-face clusters are appended.
    heights : (n,) float, optional
        Signed height above the body, to pick cluster subsets across layers.
    max_set_size, max_cluster_size : int
        Cost bounds (see module notes).
    """
    pattern = one_ring_pattern(mesh).tocoo()
    rows, cols = [pattern.row.astype(np.int64)], [pattern.col.astype(np.int64)]
    if seams:
        for members in panel_boundary_sets(mesh):
            r, c = spread_subsets(mesh.points, members, max_set_size)
            rows.append(r)
            cols.append(c)
    if binding_faces is not None:
        binding_faces = np.asarray(binding_faces)
        sheets = sheet_labels(mesh, binding_faces)
        for members in cluster_sets(binding_faces, heights, sheets):
            _append_sets(rows, cols, members, _set_subset_ordered(members, max_cluster_size))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    n = mesh.n_vertices
    m = sp.csr_matrix((np.ones(r.size), (r, c)), shape=(n, n))
    return Stencils.from_pattern(m)
