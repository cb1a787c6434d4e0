"""Midpoint subdivision: the same surface with more vertices.

Every polygon of n corners becomes n quads (corner, next edge midpoint, face centre,
previous edge midpoint), so a quad splits into 4 and a triangle into 3. Points are
linear blends of the old ones (no smoothing), the original vertices keep their index and
position, and faceVarying UVs are split the same way, so UV islands (sewing panels)
survive. Used to check that a refit does not depend on how finely a garment is meshed.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import Mesh

__all__ = ["subdivide"]


def _split(counts: np.ndarray, corner_ids: np.ndarray, n: int, nxt: np.ndarray, face: np.ndarray):
    """New corner ids and the (m, n) blend matrix for one corner-indexed attribute.

    ``corner_ids`` are indices into an attribute of ``n`` values (points or uvs); returns
    the new faces' corner ids (4 per old corner) and the sparse matrix that makes the
    subdivided attribute from the old one.
    """
    a, b = corner_ids, corner_ids[nxt]
    key = np.minimum(a, b).astype(np.int64) * n + np.maximum(a, b)
    edges, edge_of_corner = np.unique(key, return_inverse=True)
    e_lo, e_hi = np.divmod(edges, n)
    n_edges, n_faces = edges.size, counts.size
    prev = np.empty_like(nxt)
    prev[nxt] = np.arange(nxt.size)
    mid = n + edge_of_corner                      # midpoint of edge (c, next c)
    centre = n + n_edges + face                   # centre of c's face
    quads = np.stack([corner_ids, mid, centre, mid[prev]], axis=1).reshape(-1)
    rows = np.concatenate([np.arange(n), n + np.arange(n_edges), n + np.arange(n_edges),
                           n + n_edges + face])
    cols = np.concatenate([np.arange(n), e_lo, e_hi, corner_ids])
    vals = np.concatenate([np.ones(n), np.full(2 * n_edges, 0.5), 1.0 / counts[face]])
    blend = sp.csr_matrix((vals, (rows, cols)), shape=(n + n_edges + n_faces, n))
    return quads, blend


def subdivide(mesh: Mesh, levels: int = 1) -> tuple[Mesh, sp.csr_matrix]:
    """Midpoint-subdivide a polygon mesh ``levels`` times.

    Parameters
    ----------
    mesh : Mesh
    levels : int
        Number of subdivision steps (each multiplies the vertex count by about 4).

    Returns
    -------
    fine : Mesh
        All quads; vertices ``0..mesh.n_vertices-1`` are the original ones, unchanged.
    blend : (m, n) scipy.sparse.csr_matrix
        ``fine.points == blend @ mesh.points``; use it to carry per-vertex data (tightness
        weights) to the fine mesh.
    """
    total = sp.identity(mesh.n_vertices, format="csr")
    for _ in range(levels):
        t = mesh.topology
        quads, blend = _split(t.face_vertex_counts, t.face_vertex_indices, mesh.n_vertices,
                              t.corner_next, t.corner_face)
        uv = uvi = None
        if mesh.uv is not None:
            uvi, uv_blend = _split(t.face_vertex_counts, mesh.uv_indices, mesh.uv.shape[0],
                                   t.corner_next, t.corner_face)
            uv = uv_blend @ mesh.uv
        counts = np.full(quads.size // 4, 4, dtype=np.int64)
        mesh = Mesh(blend @ mesh.points, counts, quads, uv, uvi, mesh.name)
        total = (blend @ total).tocsr()
    return mesh, total
