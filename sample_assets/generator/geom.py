"""Geometry helpers for the garment generator: closest points, inside tests, surface nets, smoothing."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

import lagrange


def quads_to_tris(quads):
    q = np.asarray(quads)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def _surface_mesh(V, T):
    m = lagrange.SurfaceMesh()
    m.add_vertices(np.ascontiguousarray(V, dtype=np.float64))
    m.add_triangles(np.ascontiguousarray(T, dtype=np.uint32))
    return m


class ClosestPoint:
    """Closest point queries on a triangle mesh (lagrange / Embree)."""

    def __init__(self, V, T):
        self.V = np.asarray(V, dtype=np.float64)
        self.T = np.asarray(T, dtype=np.int64)
        self.rc = lagrange.raycasting.RayCaster()
        self.rc.add_mesh(_surface_mesh(self.V, self.T))
        self.rc.commit_updates()

    def query(self, P):
        """Return (closest points (N,3), triangle ids (N,), barycentrics (N,3))."""
        P = np.ascontiguousarray(P, dtype=np.float32)
        out_p = np.zeros((len(P), 3))
        out_f = np.zeros(len(P), dtype=np.int64)
        out_b = np.zeros((len(P), 3))
        step = 200000
        for s in range(0, len(P), step):
            h = self.rc.closest_point(P[s:s + step])
            f = np.asarray(h.facet_index, dtype=np.int64)
            uv = np.asarray(h.barycentric_coord, dtype=np.float64)
            b = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
            b = np.clip(b, 0, 1)
            b /= b.sum(1, keepdims=True)
            tri = self.V[self.T[f]]
            out_p[s:s + step] = np.einsum("nk,nkd->nd", b, tri)
            out_f[s:s + step] = f
            out_b[s:s + step] = b
        return out_p, out_f, out_b


class Inside:
    """Inside test by fast winding number (robust to the body's small holes: eyes, mouth)."""

    def __init__(self, V, T):
        self.fw = lagrange.winding.FastWindingNumber(_surface_mesh(V, T))

    def __call__(self, P):
        return np.asarray(self.fw.is_inside(np.ascontiguousarray(P, dtype=np.float64)), dtype=bool)


def vertex_normals(V, faces):
    """Area-weighted vertex normals of a polygon mesh given as (F,k) array or triangles."""
    F = np.asarray(faces)
    tris = quads_to_tris(F) if F.shape[1] == 4 else F
    n = np.cross(V[tris[:, 1]] - V[tris[:, 0]], V[tris[:, 2]] - V[tris[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, tris[:, k], n)
    return N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)


def surface_nets(f, origin, h):
    """Quad mesh of the zero level set of a sampled field (surface nets).

    f: (nx, ny, nz) values at nodes origin + h*(i,j,k); negative = inside.
    Returns vertices (n,3) and quads (m,4) oriented with normals towards positive f.
    """
    nx, ny, nz = f.shape
    inside = f < 0
    # cells with a sign change
    c = [inside[i:nx - 1 + i, j:ny - 1 + j, k:nz - 1 + k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    cnt = sum(x.astype(np.int8) for x in c)
    active = (cnt > 0) & (cnt < 8)
    cell_id = -np.ones(active.shape, dtype=np.int64)
    ids = np.nonzero(active)
    cell_id[ids] = np.arange(len(ids[0]))
    # vertex = mean of edge crossings of the cell
    acc = np.zeros((len(ids[0]), 3))
    num = np.zeros(len(ids[0]))
    ci, cj, ck = ids
    corners = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if sum(abs(np.subtract(corners[a], corners[b]))) == 1]
    for a, b in edges:
        pa, pb = corners[a], corners[b]
        fa = f[ci + pa[0], cj + pa[1], ck + pa[2]]
        fb = f[ci + pb[0], cj + pb[1], ck + pb[2]]
        m = (fa < 0) != (fb < 0)
        t = np.where(m, fa / np.where(m, fa - fb, 1.0), 0.0)
        pos = (np.stack([ci, cj, ck], 1) + np.asarray(pa) + t[:, None] * (np.asarray(pb) - np.asarray(pa)))
        acc[m] += pos[m]
        num[m] += 1
    verts = origin + h * (acc / num[:, None])
    quads = []
    # x edges: between node (i,j,k) and (i+1,j,k); cells sharing it: (i, j-1|j, k-1|k)
    for axis in range(3):
        sl0 = [slice(None)] * 3
        sl1 = [slice(None)] * 3
        sl0[axis] = slice(0, -1)
        sl1[axis] = slice(1, None)
        a = inside[tuple(sl0)]
        b = inside[tuple(sl1)]
        cross = a != b
        o1, o2 = [x for x in range(3) if x != axis]
        # restrict to edges with all 4 neighbouring cells existing
        idx = np.nonzero(cross)
        e = np.stack(idx, 1)
        ok = (e[:, o1] >= 1) & (e[:, o2] >= 1) & (e[:, o1] <= f.shape[o1] - 2) & (e[:, o2] <= f.shape[o2] - 2)
        e = e[ok]
        flip = a[tuple(e.T)]  # inside at the lower node -> normal points +axis
        cells = []
        for d1, d2 in ((-1, -1), (0, -1), (0, 0), (-1, 0)):
            q = e.copy()
            q[:, o1] += d1
            q[:, o2] += d2
            cells.append(cell_id[q[:, 0], q[:, 1], q[:, 2]])
        Q = np.stack(cells, 1)
        # orientation: (o1, o2, axis) right-handed ordering gives normal along +axis for this winding
        right_handed = (o1, o2, axis) in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
        rev = flip != right_handed
        Q[rev] = Q[rev][:, ::-1]
        quads.append(Q)
    quads = np.concatenate(quads)
    quads = quads[(quads >= 0).all(1)]
    return verts, quads


def compact(V, Q, keep_faces):
    Q = Q[keep_faces]
    used = np.unique(Q)
    remap = -np.ones(len(V), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[Q], used


def face_components(Q, n):
    """Connected components of faces sharing vertices; returns per-face label."""
    F = len(Q)
    rows = np.repeat(np.arange(F), Q.shape[1])
    A = sp.csr_matrix((np.ones(len(rows)), (rows, Q.reshape(-1))), shape=(F, n))
    G = A @ A.T
    ncomp, lab = sp.csgraph.connected_components(G, directed=False)
    return lab


def adjacency(Q, n):
    """Symmetric vertex adjacency (edges of polygons)."""
    k = Q.shape[1]
    a = np.concatenate([Q[:, i] for i in range(k)])
    b = np.concatenate([Q[:, (i + 1) % k] for i in range(k)])
    A = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    return A


def boundary_edges(Q):
    k = Q.shape[1]
    e = np.concatenate([np.stack([Q[:, i], Q[:, (i + 1) % k]], 1) for i in range(k)])
    s = np.sort(e, 1)
    uniq, inv, cnt = np.unique(s, axis=0, return_inverse=True, return_counts=True)
    return e[cnt[inv.reshape(-1)] == 1]


def boundary_loops(Q):
    """Ordered boundary loops (list of vertex id arrays)."""
    be = boundary_edges(Q)
    nxt = {}
    for a, b in be:
        nxt.setdefault(int(a), []).append(int(b))
    loops, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        cur = start
        while True:
            cands = [x for x in nxt.get(cur, []) if x not in seen]
            if not cands:
                break
            cur = cands[0]
            seen.add(cur)
            loop.append(cur)
        loops.append(np.asarray(loop))
    return loops


def nonmanifold_vertices(Q, n):
    """Vertices whose faces do not form a single fan (bow-ties), to be removed before use."""
    be = boundary_edges(Q)
    cnt = np.bincount(be[:, 0], minlength=n)
    return np.nonzero(cnt > 1)[0]
