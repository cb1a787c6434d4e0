"""Stencils and vertex sets: which garment vertices are kept affinely consistent.

Two kinds of terms keep the garment's shape, each up to an affine map:

- one-ring stencils N_v (:func:`one_ring_stencils`): the vertices sharing a face with v
  (local shape, edge spans); one term per vertex;
- whole vertex sets, each ONE term with its own affine fit (:mod:`.affine`,
  :func:`~.affine.affine_set_terms`), never folded into a vertex's one-ring:

  - seam sets (:func:`panel_outlines`): the boundary of every sewing panel (UV island),
    so panels keep their outline up to an affine map and seams stay matched;
  - layer clusters (:func:`layer_clusters`): the garment vertices bound near one body
    vertex, where two or more garment sheets cover it (layers, both sides of a
    fold-over), so stacked sheets keep their order and spacing.

A set of B members costs O(B) matrix entries (its affine fit enters the system as a few
auxiliary unknowns), so no set is thinned: a 2k-vertex and a 200k-vertex version of a
garment have the same sets over the same surface.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


from .mesh import Mesh, connected_components

__all__ = [
    "Stencils",
    "one_ring_pattern",
    "one_ring_stencils",
    "panel_boundary_sets",
    "panel_outlines",
    "sheet_labels",
    "layer_clusters",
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


def _panel_boundary_edges(mesh: Mesh):
    """Boundary edges of every UV island: (islands, island of each edge, lo, hi), by island.

    A panel's boundary is made of the mesh edges that only one face of the panel uses:
    seams (where the neighbour face belongs to another panel) and open borders (hems).
    Returns None without UVs.
    """
    islands = mesh.uv_islands()
    if islands is None:
        return None
    t = mesh.topology
    a = t.face_vertex_indices
    b = t.face_vertex_indices[t.corner_next]
    n = np.int64(mesh.n_vertices)
    isl = islands[t.corner_face].astype(np.int64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    # count each (island, edge) pair; count 1 means boundary of that island
    key = (isl * n + lo) * n + hi
    uniq, counts = np.unique(key, return_counts=True)
    bnd = uniq[counts == 1]  # sorted, so grouped by island
    b_isl, rest = np.divmod(bnd, n * n)
    b_lo, b_hi = np.divmod(rest, n)
    return islands, b_isl, b_lo, b_hi


def panel_boundary_sets(mesh: Mesh) -> list[np.ndarray]:
    """Boundary vertices of every UV island (sewing panel).

    Returns
    -------
    list of (b_i,) int arrays, one per panel with a boundary; empty without UVs.
    """
    return [v for v, _, _ in panel_outlines(mesh)]


def panel_outlines(mesh: Mesh) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Every sewing panel's outline, with the quadrature weights of a line integral.

    Returns
    -------
    list of (vertices, lengths, area), one per panel with a boundary (empty without UVs):
    vertices (b,) int the outline's vertices, lengths (b,) float each vertex's share of
    the outline (half its outline edges' lengths), area the panel's area.
    """
    edges = _panel_boundary_edges(mesh)
    if edges is None:
        return []
    islands, b_isl, b_lo, b_hi = edges
    face_area = np.bincount(islands, weights=mesh.face_areas())
    length = np.linalg.norm(mesh.points[b_lo] - mesh.points[b_hi], axis=1)
    out = []
    cut = np.flatnonzero(np.diff(b_isl)) + 1
    for isl, lo_i, hi_i, len_i in zip(np.split(b_isl, cut), np.split(b_lo, cut), np.split(b_hi, cut),
                                      np.split(length, cut)):
        verts, inv = np.unique(np.concatenate([lo_i, hi_i]), return_inverse=True)
        share = np.bincount(inv, weights=np.concatenate([len_i, len_i]) * 0.5, minlength=verts.size)
        out.append((verts, share, float(face_area[isl[0]])))
    return out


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
    return connected_components(g)[1]


_RINGS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # Topology -> its one-ring Stencils
_RINGS_LOCK = threading.Lock()  # refits on threads (a dask worker) may share the cache


def one_ring_stencils(mesh: Mesh) -> Stencils:
    """One-ring stencils of every vertex: all vertices sharing a face with it (connectivity
    alone: built once per :class:`.mesh.Topology`, shared by every pose; not to be modified)."""
    with _RINGS_LOCK:
        rings = _RINGS.get(mesh.topology)
        if rings is None:
            rings = _RINGS[mesh.topology] = Stencils.from_pattern(one_ring_pattern(mesh))
    return rings


def layer_clusters(mesh: Mesh, body_topology, binding_faces: np.ndarray) -> list[np.ndarray]:
    """Garment vertices bound around one body vertex, where several sheets cover it.

    A body face is covered by several sheets when its bound garment vertices fall into two
    or more patches (:func:`sheet_labels`): stacked layers or both sides of a fold-over.
    Each body vertex of such a face gives one cluster: every garment vertex bound to a
    face around that body vertex. Clusters over a vertex's faces rather than one face
    keep enough members for an affine fit on a coarse garment, and their extent is the
    body's, so it does not shrink as the garment gets denser.

    Parameters
    ----------
    mesh : Mesh
        The garment (a layer group concatenated).
    body_topology : Topology
        Connectivity of the body the garment is bound to.
    binding_faces : (n,) int
        Body face of every garment vertex.

    Returns
    -------
    list of (c_i,) int arrays with c_i >= 5 (fewer points always fit an affine map).
    Points no face uses belong to no sheet and to no cluster: a few of them bound to one
    body face (a modelling leftover, often on a line) would make a set whose affine fit is
    degenerate and whose weight ~ 1/R⁴ is huge, so the system's definiteness would hang on
    round-off.
    """
    binding_faces = np.asarray(binding_faces, dtype=np.int64)
    used = mesh.topology.used_vertices
    sheets = sheet_labels(mesh, binding_faces)
    pair = np.unique(np.stack([binding_faces[used], sheets[used]], 1), axis=0)
    faces, n_sheets = np.unique(pair[:, 0], return_counts=True)
    multi = faces[n_sheets >= 2]
    if multi.size == 0:
        return []
    t = body_topology
    face_vertex = t.vertex_face_incidence.T.tocsr()  # (faces, body vertices)
    hubs = np.unique(face_vertex[multi].indices)  # body vertices of multi-sheet faces
    n = mesh.n_vertices
    bound = sp.csr_matrix((np.ones(used.size), (binding_faces[used], used)), shape=(t.n_faces, n))
    members = (face_vertex[:, hubs].T @ bound).tocsr()  # (hubs, n): garment vertices around each hub
    members.sort_indices()
    sizes = np.diff(members.indptr)
    return [members.indices[members.indptr[k]:members.indptr[k + 1]].astype(np.int64)
            for k in np.flatnonzero(sizes >= 5)]
