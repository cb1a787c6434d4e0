"""Polygon meshes in USD layout, and the per-mesh quantities the refit needs.

A :class:`Mesh` holds points plus USD-style connectivity (``faceVertexCounts`` and
``faceVertexIndices``); polygons of any degree are allowed. Connectivity-only data
(the fan triangulation, edges, adjacency) lives in a :class:`Topology` that meshes with
the same connectivity share, so a batch of target bodies costs one triangulation.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..errors import ConnectivityMismatchError, TopologyError

__all__ = ["Mesh", "Topology", "check_same_connectivity", "connected_components", "polygon_vector_areas"]


class Topology:
    """Connectivity of a polygon mesh, independent of point positions.

    Parameters
    ----------
    face_vertex_counts : (f,) int
        Number of vertices of each face (>= 3).
    face_vertex_indices : (k,) int
        Vertex index of each face corner, ``k == face_vertex_counts.sum()``.
    n_vertices : int
        Number of points of the mesh.
    """

    def __init__(self, face_vertex_counts, face_vertex_indices, n_vertices: int):
        counts = np.ascontiguousarray(face_vertex_counts, dtype=np.int64).reshape(-1)
        indices = np.ascontiguousarray(face_vertex_indices, dtype=np.int64).reshape(-1)
        if counts.size == 0:
            raise TopologyError("mesh has no faces")
        if counts.min() < 3:
            bad = int(np.argmin(counts))
            raise TopologyError(f"face {bad} has {int(counts[bad])} vertices (need at least 3)")
        if int(counts.sum()) != indices.size:
            raise TopologyError(
                f"faceVertexCounts sum to {int(counts.sum())} but there are "
                f"{indices.size} faceVertexIndices"
            )
        if indices.min() < 0 or indices.max() >= n_vertices:
            raise TopologyError(
                f"faceVertexIndices reference vertex {int(indices.max() if indices.max() >= n_vertices else indices.min())}"
                f" outside 0..{n_vertices - 1}"
            )
        self.face_vertex_counts = counts
        self.face_vertex_indices = indices
        self.n_vertices = int(n_vertices)
        self.n_faces = counts.size
        self.face_offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
        counts.setflags(write=False)
        indices.setflags(write=False)

    @cached_property
    def fingerprint(self) -> str:
        """SHA-1 of the connectivity (counts, indices, vertex count): equal iff same topology."""
        h = hashlib.sha1()
        h.update(np.int64(self.n_vertices).tobytes())
        h.update(self.face_vertex_counts.tobytes())
        h.update(self.face_vertex_indices.tobytes())
        return h.hexdigest()

    @cached_property
    def used_vertices(self) -> np.ndarray:
        """(u,) int: sorted indices of the vertices some face uses."""
        return np.unique(self.face_vertex_indices)

    @cached_property
    def all_used(self) -> bool:
        """Whether every vertex is used by a face."""
        return self.used_vertices.size == self.n_vertices

    @cached_property
    def corner_face(self) -> np.ndarray:
        """(k,) int: face of each face corner."""
        return np.repeat(np.arange(self.n_faces), self.face_vertex_counts)

    @cached_property
    def corner_next(self) -> np.ndarray:
        """(k,) int: corner index of the next corner around the same face."""
        k = np.arange(self.face_vertex_indices.size)
        start = self.face_offsets[self.corner_face]
        return start + (k - start + 1) % self.face_vertex_counts[self.corner_face]

    @cached_property
    def triangles(self) -> np.ndarray:
        """(t,3) int: fan triangulation of every face (a quad gives two triangles)."""
        counts, offs, idx = self.face_vertex_counts, self.face_offsets, self.face_vertex_indices
        n_tri = counts - 2
        tri_face = np.repeat(np.arange(self.n_faces), n_tri)
        # j-th triangle of a face uses corners 0, j+1, j+2
        j = np.arange(tri_face.size) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
        base = offs[tri_face]
        return np.stack([idx[base], idx[base + j + 1], idx[base + j + 2]], axis=1)

    @cached_property
    def triangle_face(self) -> np.ndarray:
        """(t,) int: polygon face each triangle of :attr:`triangles` came from."""
        return np.repeat(np.arange(self.n_faces), self.face_vertex_counts - 2)

    @cached_property
    def edges(self) -> np.ndarray:
        """(e,2) int: unique undirected edges, sorted (i < j)."""
        a = self.face_vertex_indices
        b = self.face_vertex_indices[self.corner_next]
        lo, hi = np.minimum(a, b).astype(np.int64), np.maximum(a, b).astype(np.int64)
        # one int64 key per edge: np.unique(axis=0) on pairs sorts them as structured rows, far slower
        # (docs/BENCHMARKS.md, "Speed against issue #18's goals")
        n = np.int64(max(self.n_vertices, 1))
        key = np.unique(lo * n + hi)
        return np.stack([key // n, key % n], axis=1)

    @cached_property
    def closed(self) -> bool:
        """Whether every edge is shared by exactly two faces in opposite directions (see :func:`.rays.is_closed`)."""
        a = self.face_vertex_indices.astype(np.int64)
        b = a[self.corner_next]
        n = np.int64(max(self.n_vertices, 1))
        directed = a * n + b
        if np.unique(directed).size != directed.size:  # an edge used twice the same way round
            return False
        return bool(np.all(np.isin(b * n + a, directed)))  # every edge has its twin

    @cached_property
    def vertex_face_incidence(self) -> sp.csr_matrix:
        """(n,f) sparse 0/1: vertex v is a corner of face f."""
        ones = np.ones(self.face_vertex_indices.size)
        m = sp.csr_matrix(
            (ones, (self.face_vertex_indices, self.corner_face)), shape=(self.n_vertices, self.n_faces)
        )
        m.data[:] = 1.0  # repeated corners (degenerate faces) count once
        return m

    @cached_property
    def vertex_adjacency(self) -> sp.csr_matrix:
        """(n,n) sparse 0/1: vertices sharing at least one face, diagonal excluded."""
        inc = self.vertex_face_incidence
        adj = (inc @ inc.T).tocsr()
        adj.setdiag(0)
        adj.eliminate_zeros()
        adj.data[:] = 1.0
        return adj

    @cached_property
    def vertex_corners(self) -> sp.csr_matrix:
        """(n,k) sparse 0/1: corner c is at vertex v. ``vertex_corners @ x`` sums per-corner
        values per vertex, in corner order (as ``np.add.at`` would, and much faster)."""
        k = self.face_vertex_indices.size
        return sp.csr_matrix((np.ones(k), (self.face_vertex_indices, np.arange(k))), shape=(self.n_vertices, k))

    @cached_property
    def adjacency_pairs(self) -> tuple[np.ndarray, np.ndarray, sp.csr_matrix]:
        """The directed pairs of :attr:`vertex_adjacency` and a matrix that sums over them.

        Returns
        -------
        i, j : (p,) int
            Pair p goes from vertex i[p] to j[p], in row order.
        sum_into_i : (n,p) sparse 0/1
            ``sum_into_i @ x`` sums per-pair values into their first vertex.
        """
        adj = self.vertex_adjacency.tocoo()
        i, j = adj.row.astype(np.int64), adj.col.astype(np.int64)
        s = sp.csr_matrix((np.ones(i.size), (i, np.arange(i.size))), shape=(self.n_vertices, i.size))
        return i, j, s

    def same_as(self, other: "Topology") -> bool:
        return self is other or (
            self.n_vertices == other.n_vertices
            and np.array_equal(self.face_vertex_counts, other.face_vertex_counts)
            and np.array_equal(self.face_vertex_indices, other.face_vertex_indices)
        )


@dataclass(eq=False)
class Mesh:
    """A polygon mesh in USD layout.

    Parameters
    ----------
    points : (n,3) float
        Vertex positions.
    face_vertex_counts : (f,) int
        Vertices per face (USD ``faceVertexCounts``).
    face_vertex_indices : (k,) int
        Corner vertex indices (USD ``faceVertexIndices``).
    uv : (m,2) float, optional
        faceVarying texture coordinates (USD ``primvars:st``). Their islands are the
        garment's sewing panels.
    uv_indices : (k,) int, optional
        Index into ``uv`` for every face corner (``primvars:st:indices``). When ``uv`` has
        one value per corner (``m == k``) it may be omitted.
    name : str, optional
        Used in error messages.
    topology : Topology, optional
        Share an existing topology (must match the counts/indices); used by
        :meth:`with_points`.
    """

    points: np.ndarray
    face_vertex_counts: np.ndarray
    face_vertex_indices: np.ndarray
    uv: np.ndarray | None = None
    uv_indices: np.ndarray | None = None
    name: str = "mesh"
    topology: Topology | None = field(default=None, repr=False)

    def __post_init__(self):
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise TopologyError(f"{self.name}: points must have shape (n,3), got {pts.shape}")
        if pts.shape[0] == 0:
            raise TopologyError(f"{self.name}: mesh has no points")
        if not np.all(np.isfinite(pts)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])
            raise TopologyError(f"{self.name}: point {bad} is not finite")
        self.points = np.ascontiguousarray(pts)
        if self.topology is None:
            try:
                self.topology = Topology(self.face_vertex_counts, self.face_vertex_indices, pts.shape[0])
            except TopologyError as exc:
                raise TopologyError(f"{self.name}: {exc}") from None
        elif self.topology.n_vertices != pts.shape[0]:
            raise TopologyError(f"{self.name}: {pts.shape[0]} points for a {self.topology.n_vertices}-vertex topology")
        self.face_vertex_counts = self.topology.face_vertex_counts
        self.face_vertex_indices = self.topology.face_vertex_indices
        if self.uv is not None:
            uv = np.asarray(self.uv, dtype=np.float64)
            if uv.ndim != 2 or uv.shape[1] != 2:
                raise TopologyError(f"{self.name}: uv must have shape (m,2), got {uv.shape}")
            k = self.face_vertex_indices.size
            if self.uv_indices is None:
                if uv.shape[0] != k:
                    raise TopologyError(
                        f"{self.name}: {uv.shape[0]} uv values need uv_indices (faceVarying needs {k})"
                    )
                uvi = np.arange(k)
            else:
                uvi = np.asarray(self.uv_indices, dtype=np.int64).reshape(-1)
                if uvi.size != k:
                    raise TopologyError(f"{self.name}: {uvi.size} uv_indices for {k} face corners")
                if uvi.size and (uvi.min() < 0 or uvi.max() >= uv.shape[0]):
                    raise TopologyError(f"{self.name}: uv_indices out of range 0..{uv.shape[0] - 1}")
            self.uv, self.uv_indices = uv, uvi

    # -- construction helpers -------------------------------------------------
    def with_points(self, points) -> "Mesh":
        """Same connectivity (shared :class:`Topology`) and UVs, new points."""
        return Mesh(points, self.face_vertex_counts, self.face_vertex_indices, self.uv,
                    self.uv_indices, self.name, self.topology)

    @classmethod
    def concatenate(cls, meshes: list["Mesh"], name: str = "garments") -> "Mesh":
        """Join meshes into one (vertex indices offset; UVs kept where all have them)."""
        offs = np.cumsum([0] + [m.n_vertices for m in meshes])
        pts = np.concatenate([m.points for m in meshes])
        counts = np.concatenate([m.face_vertex_counts for m in meshes])
        idx = np.concatenate([m.face_vertex_indices + o for m, o in zip(meshes, offs)])
        uv = uvi = None
        if all(m.uv is not None for m in meshes):
            uoffs = np.cumsum([0] + [m.uv.shape[0] for m in meshes])
            uv = np.concatenate([m.uv for m in meshes])
            uvi = np.concatenate([m.uv_indices + o for m, o in zip(meshes, uoffs)])
        return cls(pts, counts, idx, uv, uvi, name)

    # -- basic properties ------------------------------------------------------
    @property
    def n_vertices(self) -> int:
        return self.points.shape[0]

    @property
    def n_faces(self) -> int:
        return self.topology.n_faces

    @property
    def triangles(self) -> np.ndarray:
        """(t,3) int fan triangulation (see :attr:`Topology.triangles`)."""
        return self.topology.triangles

    @property
    def fingerprint(self) -> str:
        return self.topology.fingerprint

    def bbox_diagonal(self) -> float:
        """Length of the axis-aligned bounding box diagonal of the points faces use.

        Points no face uses (leftovers of a removed head, stray points far away) would
        otherwise set every length derived from it (relaxation length, tolerance, clearance).
        """
        pts = self.points if self.topology.all_used else self.points[self.topology.used_vertices]
        return float(np.linalg.norm(pts.max(0) - pts.min(0)))

    def face_vector_areas(self) -> np.ndarray:
        """(f,3) float: area-weighted normal of each polygon (see :func:`polygon_vector_areas`)."""
        return polygon_vector_areas(self.points, self.topology)

    def face_areas(self) -> np.ndarray:
        """(f,) float polygon areas."""
        return np.linalg.norm(self.face_vector_areas(), axis=1)

    def vertex_areas(self) -> np.ndarray:
        """(n,) float: each face's area shared equally by its corners (barycentric areas)."""
        return self._vertex_areas(self.face_areas())

    def vertex_normals(self) -> np.ndarray:
        """(n,3) float unit normals: area-weighted average of incident face normals."""
        return self._vertex_normals(self.face_vector_areas())

    def vertex_normals_and_areas(self) -> tuple[np.ndarray, np.ndarray]:
        """(:meth:`vertex_normals`, :meth:`vertex_areas`) from one pass over the faces."""
        vector_areas = self.face_vector_areas()
        return self._vertex_normals(vector_areas), self._vertex_areas(np.linalg.norm(vector_areas, axis=1))

    def _vertex_areas(self, face_areas: np.ndarray) -> np.ndarray:
        t = self.topology
        share = (face_areas / t.face_vertex_counts)[t.corner_face]
        return np.bincount(t.face_vertex_indices, weights=share, minlength=self.n_vertices)

    def _vertex_normals(self, face_vector_areas: np.ndarray) -> np.ndarray:
        t = self.topology
        return _normalize(t.vertex_corners @ face_vector_areas[t.corner_face])

    def triangle_normals(self) -> np.ndarray:
        """(t,3) float unit normals of the fan triangles."""
        tri = self.triangles
        p = self.points
        return _normalize(np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]]))

    def uv_islands(self) -> np.ndarray | None:
        """(f,) int: UV island (sewing panel) id of every face, or None without UVs.

        Two faces are in one island when they share a UV-space edge, i.e. two corners
        with the same uv indices (or equal uv values).
        """
        if self.uv is None:
            return None
        t = self.topology
        # weld uv values so islands do not depend on whether st is indexed
        welded = np.ascontiguousarray(np.round(self.uv, 9) + 0.0)  # +0.0 folds -0.0 into 0.0
        _, uv_id = np.unique(welded.view(np.complex128).reshape(-1), return_inverse=True)
        cu = uv_id.reshape(-1)[self.uv_indices]
        # a corner is identified by (vertex, uv value); an edge by its two corners
        _, corner_key = np.unique(t.face_vertex_indices * (cu.max() + 1) + cu, return_inverse=True)
        a, b = corner_key, corner_key[t.corner_next]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        _, einv = np.unique(lo * (corner_key.max() + 1) + hi, return_inverse=True)
        # faces sharing an edge in (vertex, uv) space are joined
        m = sp.csr_matrix((np.ones(einv.size), (einv, t.corner_face)), shape=(einv.max() + 1, t.n_faces))
        ff = (m.T @ m).tocsr()
        _, labels = connected_components(ff)
        return labels


def polygon_vector_areas(points: np.ndarray, topology: Topology) -> np.ndarray:
    """(f,3) float: area-weighted normal of each polygon, half the sum of its corner crosses.

    Works on any points (non-finite ones give non-finite areas), so checkers can use it
    before a :class:`Mesh` would accept the data.
    """
    p = np.asarray(points, dtype=np.float64)
    a = p[topology.face_vertex_indices]
    b = p[topology.face_vertex_indices[topology.corner_next]]
    return 0.5 * np.add.reduceat(np.cross(a, b), topology.face_offsets, axis=0)


def connected_components(graph: sp.spmatrix) -> tuple[int, np.ndarray]:
    """Connected components of an undirected graph, numbered as scipy's ``connected_components``.

    Roots are hooked under the smaller root across every edge, then paths are halved until
    every vertex points at its root (the smallest vertex of its component), so components
    are numbered by their smallest vertex, as scipy's breadth-first search numbers them.
    Here because ``scipy.sparse.csgraph`` imports ``scipy.linalg`` and more, a cost every
    CLI call would pay (docs/BENCHMARKS.md).

    Parameters
    ----------
    graph : (n,n) scipy.sparse matrix
        Any non-zero (i, j) joins i and j, whichever its direction.

    Returns
    -------
    n_components : int
    labels : (n,) int
    """
    coo = sp.coo_matrix(graph)
    n = coo.shape[0]
    i, j = coo.row.astype(np.int64), coo.col.astype(np.int64)
    keep = i != j
    i, j = i[keep], j[keep]
    parent = np.arange(n, dtype=np.int64)
    while True:
        pi, pj = parent[i], parent[j]  # roots: every vertex points at one after the jumps below
        cross = pi != pj
        if not cross.any():
            break
        lo, hi = np.minimum(pi[cross], pj[cross]), np.maximum(pi[cross], pj[cross])
        np.minimum.at(parent, hi, lo)
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
    roots, labels = np.unique(parent, return_inverse=True)
    return len(roots), labels.astype(np.int32)


def check_same_connectivity(source: Mesh, target: Mesh, what: str = "target body") -> None:
    """Raise :class:`ConnectivityMismatchError` unless both meshes share connectivity."""
    if source.topology.same_as(target.topology):
        return
    s, t = source.topology, target.topology
    if s.n_vertices != t.n_vertices:
        detail = f"{t.n_vertices} vertices vs {s.n_vertices}"
    elif s.n_faces != t.n_faces:
        detail = f"{t.n_faces} faces vs {s.n_faces}"
    else:
        detail = "faceVertexIndices differ"
    raise ConnectivityMismatchError(
        f"{what} '{target.name}' does not share connectivity with source body '{source.name}' ({detail})"
    )


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)
