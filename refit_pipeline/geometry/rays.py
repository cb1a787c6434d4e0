"""Inside/outside tests and ray queries on a body (Embree through adobe-lagrange's ray caster).

Closed bodies (every edge shared by exactly two faces, in opposite directions) take the
fast path: a point is inside when a ray from it crosses the surface an odd number of
times; one ray can be fooled by grazing hits, so three rays in fixed generic directions
vote. Bodies as studios ship them are often open (a neck where the head is a separate
mesh, eye sockets, cut wrists), in several pieces or non-manifold; a ray leaving through
a hole counts one crossing too few. For those the test is the generalised winding number
(Jacobson et al. 2013): w(q) = Σ_t Ω_t(q) / 4π over the triangles' solid angles, 1 inside,
0 outside, and close to either across holes much smaller than the body. It is summed
exactly over nearby triangles and by each distant cluster's dipole (Barill et al. 2018's
far field, on a two-level cluster tree), so it costs O(points × clusters) plus the near field.
"""

from __future__ import annotations

import numpy as np

from .binding import lagrange_caster
from .concurrency import helper_threads, in_thread
from .mesh import Mesh
from .pose_cache import RAYS_SIZE, PoseCache, pose_key
from .util import row_dots, row_lengths, unitize

__all__ = ["BodyRays", "body_rays", "points_inside", "exit_points", "is_closed", "winding_numbers"]

_DIRECTIONS = np.array([
    [0.5773, 0.5774, 0.5774],
    [-0.6574, 0.2611, -0.7069],
    [0.1352, -0.9431, 0.3037],
])


class _Caster:
    """Embree's first hits of rays on one triangle mesh, through adobe-lagrange's ray caster
    (a batch of rays is cast in parallel, on Embree's SIMD packets)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        self._caster, _ = lagrange_caster(vertices, triangles)

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether each ray ``origins`` (m,3) + t ``directions`` (m,3) hits, m >= 1, and its
        first hit's t: (m,) bool, (m,) float32 (meaningless on a miss)."""
        hits = self._caster.cast(np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3),
                                 np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3))
        return (np.asarray(hits.hit, dtype=bool).reshape(-1),
                np.asarray(hits.ray_depth, dtype=np.float32).reshape(-1))


def _crossings(scene, origins: np.ndarray, direction: np.ndarray, eps: float, max_hits: int = 64) -> np.ndarray:
    n = origins.shape[0]
    dirs = np.ascontiguousarray(np.tile(direction / np.linalg.norm(direction), (n, 1)), dtype=np.float32)
    org = np.ascontiguousarray(origins, dtype=np.float32).copy()
    count = np.zeros(n, dtype=np.int64)
    alive = np.ones(n, dtype=bool)
    for _ in range(max_hits):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        hit, t = scene.first_hits(org[idx], dirs[idx])
        count[idx[hit]] += 1
        alive[idx[~hit]] = False
        step = (t[hit] + eps).astype(np.float32)
        org[idx[hit]] += dirs[idx[hit]] * step[:, None]
    return count


def _odd_crossings_two_ways(scene, origins: np.ndarray, directions: np.ndarray, eps: float,
                            min_threaded: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Odd crossing counts (n,) bool along two directions, the second in a thread of its own."""
    if len(origins) < min_threaded or not helper_threads():
        return tuple(_crossings(scene, origins, d, eps) % 2 == 1 for d in directions)
    second = in_thread(lambda: _crossings(scene, origins, directions[1], eps) % 2 == 1, "refit-rays")
    try:
        first = _crossings(scene, origins, directions[0], eps) % 2 == 1
    finally:
        odd_second = second.result()
    return first, odd_second


def _scene(body: Mesh, triangles: np.ndarray | None = None):
    """A ray caster of ``body`` (or of the triangle soup ``triangles`` (t,3,3)) around its centre."""
    centre = 0.5 * (body.points.min(0) + body.points.max(0))
    if triangles is None:  # indexed: the body's own vertices
        return _Caster(body.points - centre, body.triangles), centre
    soup = (np.asarray(triangles, dtype=np.float64) - centre).reshape(-1, 3)
    return _Caster(soup, np.arange(len(soup)).reshape(-1, 3)), centre


def is_closed(body: Mesh) -> bool:
    """Whether every edge of ``body`` is shared by exactly two faces in opposite directions.

    Such a surface (watertight, manifold along edges, consistently oriented) bounds a
    volume, and ray parity is exact on it. Points no face uses do not matter. Computed
    once per connectivity (:attr:`.mesh.Topology.closed`): every pose shares it.
    """
    return body.topology.closed


def _capped(body: Mesh) -> np.ndarray | None:
    """(t,3,3) triangles of ``body`` with every hole closed by a fan to its loop's centroid.

    Only for a surface whose sole defect is holes (edges manifold and consistently
    oriented, boundary vertices on one loop each); None otherwise or when capping does not
    give a closed surface. A capped neck or wrist makes ray parity exact again, at the
    closed body's speed.
    """
    t = body.topology
    a = t.face_vertex_indices
    b = a[t.corner_next]
    n = np.int64(max(body.n_vertices, 1))
    directed = a * n + b
    if np.unique(directed).size != directed.size:
        return None
    open_ = ~np.isin(b * n + a, directed)
    if not open_.any():
        return body.points[body.triangles]
    # boundary edges are the missing twins, walked b -> a so the caps face like the surface
    start, end = b[open_], a[open_]
    if np.unique(start).size != start.size:  # a vertex where two holes touch
        return None
    nxt = dict(zip(start.tolist(), end.tolist()))
    caps, seen = [], set()
    for v0 in nxt:
        if v0 in seen:
            continue
        loop, v = [], v0
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt.get(v, -1)
            if v < 0:
                return None
        if v != v0:
            return None
        ring = body.points[loop]
        c = ring.mean(0)
        caps.append(np.stack([ring, np.roll(ring, -1, axis=0), np.broadcast_to(c, ring.shape)], axis=1))
    return np.concatenate([body.points[body.triangles]] + caps)


def _soup_closed(tri: np.ndarray) -> bool:
    """Whether a triangle soup (t,3,3) is closed and oriented (edges matched by exact points)."""
    pts, inv = np.unique(tri.reshape(-1, 3), axis=0, return_inverse=True)
    f = inv.reshape(-1, 3).astype(np.int64)
    a, b = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)
    n = np.int64(len(pts))
    directed = a * n + b
    return np.unique(directed).size == directed.size and bool(np.all(np.isin(b * n + a, directed)))


def _solid_angles(q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Signed solid angles of triangles (a, b, c) seen from q (van Oosterom & Strackee).

    All arguments broadcast to (..., 3); returns (...) float.
    """
    va, vb, vc = a - q, b - q, c - q
    la, lb, lc = (np.sqrt(np.einsum("...k,...k->...", v, v)) for v in (va, vb, vc))
    num = np.einsum("...k,...k->...", va, np.cross(vb, vc))
    den = (la * lb * lc + np.einsum("...k,...k->...", va, vb) * lc + np.einsum("...k,...k->...", vb, vc) * la
           + np.einsum("...k,...k->...", vc, va) * lb)
    return 2.0 * np.arctan2(num, den)


class _WindingTree:
    """Triangles of a body in a two-level cluster tree for fast winding numbers.

    Leaves: spatial clusters of at most ``leaf`` triangles (a k-d tree's leaves, in
    depth-first order), padded with degenerate triangles (solid angle 0). Parents: runs of
    ``fan`` consecutive leaves (subtrees, so spatially compact). Per cluster: the
    area-weighted centroid, the summed area vector (the dipole) and the radius around it.
    """

    def __init__(self, points: np.ndarray, triangles: np.ndarray, leaf: int = 16, fan: int = 16):
        tri = points[triangles]  # (t,3,3)
        centres = tri.mean(axis=1)
        groups, stack = [], [np.arange(len(tri))]
        while stack:  # median splits along the longest axis, depth first
            ids = stack.pop()
            if ids.size <= leaf:
                groups.append(ids)
                continue
            c = centres[ids]
            axis = int(np.argmax(c.max(0) - c.min(0)))
            order = ids[np.argsort(c[:, axis], kind="stable")]
            half = order.size // 2
            stack += [order[half:], order[:half]]
        n_par = -(-len(groups) // fan)
        g = n_par * fan  # leaves, padded with empty ones (no dipole, no radius, no triangles)
        self.fan = fan
        self.tris = np.zeros((g, leaf, 3, 3))
        self.tris[:] = centres.mean(0)
        area_vec = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(area_vec, axis=1)
        self.centre = np.zeros((g, 3))
        self.centre[:] = centres.mean(0)
        self.dipole = np.zeros((g, 3))
        self.radius = np.zeros(g)
        members = [np.zeros(0, dtype=np.int64)] * g
        for k, ids in enumerate(groups):
            members[k] = ids
            self.tris[k, :ids.size] = tri[ids]
            self.centre[k], self.dipole[k], self.radius[k] = _cluster(tri[ids], centres[ids], area[ids],
                                                                      area_vec[ids])
        self.p_centre = np.empty((n_par, 3))
        self.p_dipole = np.empty((n_par, 3))
        self.p_radius = np.empty(n_par)
        for k in range(n_par):
            ids = np.concatenate(members[k * fan:(k + 1) * fan])
            self.p_centre[k], self.p_dipole[k], self.p_radius[k] = _cluster(tri[ids], centres[ids], area[ids],
                                                                            area_vec[ids])

    def winding(self, q: np.ndarray, beta: float = 2.0, chunk: int = 2048) -> np.ndarray:
        """(n,) float generalised winding numbers of points q (n,3)."""
        out = np.empty(len(q))
        fan = self.fan
        for s in range(0, len(q), chunk):
            qs = q[s:s + chunk]
            # parents: far ones by their dipole Ω ≈ (c - q)·N / |c - q|³
            # (a parent's dipole is a coarser summary: it needs 1.5x the distance for the same error)
            w = _dipoles(qs, self.p_centre, self.p_dipole, self.p_radius, 1.5 * beta)
            qi, pi = np.nonzero(_near(qs, self.p_centre, self.p_radius, 1.5 * beta))
            # near parents: their leaves, far ones by dipole, near ones triangle by triangle
            qi = np.repeat(qi, fan)
            li = (pi[:, None] * fan + np.arange(fan)).reshape(-1)
            rel = self.centre[li] - qs[qi]
            dist = row_lengths(rel)
            near = dist <= beta * self.radius[li]
            far = ~near & (dist > 0)
            w += np.bincount(qi[far], weights=row_dots(rel[far], self.dipole[li[far]]) / dist[far] ** 3,
                             minlength=len(qs))
            a_all, b_all = qi[near], li[near]
            step = max(1, 200_000 // self.tris.shape[1])
            for p in range(0, a_all.size, step):
                a, b = a_all[p:p + step], b_all[p:p + step]
                t = self.tris[b]  # (p,leaf,3,3)
                om = _solid_angles(qs[a][:, None], t[:, :, 0], t[:, :, 1], t[:, :, 2]).sum(axis=1)
                w += np.bincount(a, weights=om, minlength=len(qs))
            out[s:s + chunk] = w / (4.0 * np.pi)
        return out


def _cluster(tri, centres, area, area_vec):
    """(centroid (3,), dipole (3,), radius) of a cluster of triangles (k,3,3)."""
    if len(tri) == 0:
        return np.zeros(3), np.zeros(3), 0.0
    cen = (area @ centres) / area.sum() if area.sum() > 0 else centres.mean(0)
    return cen, area_vec.sum(0), float(np.sqrt(np.max(np.sum((tri - cen) ** 2, axis=2))))


def _near(qs, centre, radius, beta):
    rel = centre[None] - qs[:, None]
    return np.einsum("mgk,mgk->mg", rel, rel) <= (beta * radius[None]) ** 2


def _dipoles(qs, centre, dipole, radius, beta):
    """(m,) summed far-field dipole terms of the clusters farther than ``beta`` radii."""
    rel = centre[None] - qs[:, None]  # (m,g,3)
    d2 = np.einsum("mgk,mgk->mg", rel, rel)
    far = d2 > (beta * radius[None]) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        term = np.einsum("mgk,gk->mg", rel, dipole) / (d2 * np.sqrt(d2))
    return np.where(far, term, 0.0).sum(axis=1)


def winding_numbers(body: Mesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding numbers of ``points`` with respect to ``body``'s surface.

    Parameters
    ----------
    body : Mesh
        Any polygon mesh (open, several pieces, non-manifold); faces are fan-triangulated.
    points : (n,3) float

    Returns
    -------
    (n,) float
        About 1 inside a closed, outward-oriented body, 0 outside, 0.5 on the surface; a
        hole lowers it smoothly near the hole only.
    """
    return _WindingTree(np.asarray(body.points, dtype=np.float64), body.triangles).winding(
        np.asarray(points, dtype=np.float64))


class BodyRays:
    """An Embree scene of one body, built once for many inside/exit queries.

    ``method`` says which inside test runs: ``"parity"`` on a closed body (also pieces
    whose open edges meet at equal point positions), ``"capped"``
    (ray parity on a second scene whose holes are closed by fans) on a body whose only
    defect is holes, ``"winding"`` (the generalised winding number, cluster tree built on
    first use) on anything else. Exits are always cast against the body itself.
    """

    def __init__(self, body: Mesh):
        self.body = body
        self.scene, self.centre = _scene(body)
        self.eps = 1e-5 * max(body.bbox_diagonal(), 1e-12)
        self.closed = is_closed(body)
        self._tree = None
        self._parity_scene = self.scene
        self.method = "parity"
        if not self.closed and _soup_closed(body.points[body.triangles]):
            # pieces that meet along seams (a head sharing the neck's point positions)
            self.closed = True
        if not self.closed:
            capped = _capped(body)
            if capped is not None and _soup_closed(capped):
                self._parity_scene = _scene(body, capped)[0]
                self.method = "capped"
            else:
                self.method = "winding"

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool, see :func:`points_inside`."""
        if self.method == "winding":
            if self._tree is None:
                self._tree = _WindingTree(self.body.points - self.centre, self.body.triangles)
            return self._tree.winding(np.asarray(points, dtype=np.float64) - self.centre) > 0.5
        pts = np.asarray(points, dtype=np.float64) - self.centre
        # two rays first, each on its own core (Embree runs without the GIL); the third
        # decides only where they disagree: the same majority of three, a third fewer rays
        first, second = _odd_crossings_two_ways(self._parity_scene, pts, _DIRECTIONS[:2], self.eps)
        inside = first & second
        split = np.flatnonzero(first != second)
        if split.size:
            inside[split] = _crossings(self._parity_scene, pts[split], _DIRECTIONS[2], self.eps) % 2 == 1
        return inside

    def exits(self, points, directions, clearance, max_hits=6):
        """See :func:`exit_points`."""
        return _exit_points(self, points, directions, clearance, max_hits)


def exit_points(body: Mesh, points: np.ndarray, directions: np.ndarray, clearance: float,
                max_hits: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Where rays from inside points leave the body, plus ``clearance``.

    A body whose parts interpenetrate (a bent knee, a folded arm) has regions inside one
    part but next to another: the exit along a direction is the first surface crossing
    after which the point is outside, not the first crossing.

    Parameters
    ----------
    body : Mesh
    points : (n,3) float
    directions : (n,3) float
        Unit directions to leave along (e.g. the body normal at the closest point).
    clearance : float
        Distance past the exit crossing.

    Returns
    -------
    exits : (n,3) float
        Exit points (the input point where no exit was found).
    found : (n,) bool
    """
    return _exit_points(BodyRays(body), points, directions, clearance, max_hits)


def _exit_points(rays: "BodyRays", points, directions, clearance, max_hits):
    pts = np.asarray(points, dtype=np.float64)
    dirs = np.asarray(directions, dtype=np.float64)
    dirs = unitize(dirs, 1e-300)
    scene, centre, eps = rays.scene, rays.centre, rays.eps
    org = pts - centre
    travelled = np.zeros(len(pts))
    out = pts.copy()
    found = np.zeros(len(pts), dtype=bool)
    todo = np.arange(len(pts))
    for _ in range(max_hits):
        if todo.size == 0:
            break
        hit, t = scene.first_hits(org[todo], dirs[todo])
        todo = todo[hit]
        travelled[todo] += t[hit].astype(np.float64)
        cand = pts[todo] + dirs[todo] * (travelled[todo] + clearance)[:, None]
        outside = ~rays.inside(cand)
        out[todo[outside]] = cand[outside]
        found[todo[outside]] = True
        todo = todo[~outside]
        travelled[todo] += eps
        org[todo] = pts[todo] - centre + dirs[todo] * travelled[todo][:, None]
    return out, found


_RAYS = PoseCache(size=RAYS_SIZE)  # one ray scene per target pose (size: see .pose_cache)


def body_rays(body: Mesh) -> BodyRays:
    """:class:`BodyRays` of ``body``, shared by every query on the same body pose.

    A batch refits every garment unit to the same target poses; the scene is built once per
    pose instead of once per refit. Keyed
    by the points and the connectivity (:mod:`.pose_cache`); the last few poses are kept.
    """
    return _RAYS.get((pose_key(body),), lambda: BodyRays(body))


def points_inside(body: Mesh, points: np.ndarray) -> np.ndarray:
    """Which points lie inside the body surface.

    Parameters
    ----------
    body : Mesh
        Closed: ray parity on its fan triangulation. Open, in several pieces or
        non-manifold: generalised winding number above 0.5.
    points : (n,3) float

    Returns
    -------
    (n,) bool
    """
    return body_rays(body).inside(points)
