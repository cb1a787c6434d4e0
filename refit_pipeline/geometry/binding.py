"""Binding: exact closest points on a body surface.

Every garment vertex is bound to the closest point of the body: its polygon face, the
fan triangle inside that face, barycentric coordinates in that triangle, and the
displacement from that point to the vertex.

Closest-point candidates come from Embree's BVH point query (through adobe-lagrange's
``RayCaster.closest_point``; embreex exposes rays only; the query rate on the benchmark
body is in docs/BENCHMARKS.md, "Engine speed"). Embree works in float32, so each candidate triangle is re-solved exactly in
float64 (Ericson's point-triangle test): the returned point, coordinates and distance
are exact for the returned triangle. Only when two triangles lie within float32
round-off (~1e-7 of the body size) of the same distance may the other one be picked,
at a distance error of that same size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .concurrency import lazy_import
from .mesh import Mesh, Topology
from .util import row_dots

__all__ = [
    "SurfacePoints",
    "BodyProximity",
    "closest_points",
    "closest_points_brute_force",
    "closest_point_on_triangles",
]


@dataclass
class SurfacePoints:
    """Points on a body surface, given by fan triangle and barycentric coordinates.

    Attributes
    ----------
    triangle : (n,) int
        Fan-triangle index (see :attr:`Topology.triangles`).
    bary : (n,3) float
        Barycentric coordinates in that triangle (non-negative, sum to 1).
    point : (n,3) float
        The surface points.
    distance : (n,) float
        Distance from each query to its surface point.
    face : (n,) int
        Polygon face containing the triangle.
    """

    triangle: np.ndarray
    bary: np.ndarray
    point: np.ndarray
    distance: np.ndarray
    face: np.ndarray

    def evaluate(self, mesh: Mesh) -> np.ndarray:
        """(n,3) float: the same surface coordinates evaluated on another mesh of equal topology."""
        tri = mesh.triangles[self.triangle]
        p = mesh.points
        b = self.bary
        return b[:, :1] * p[tri[:, 0]] + b[:, 1:2] * p[tri[:, 1]] + b[:, 2:] * p[tri[:, 2]]


def closest_point_on_triangles(p, a, b, c):
    """Exact closest points on triangles (Ericson, Real-Time Collision Detection 5.1.5).

    Parameters
    ----------
    p, a, b, c : (n,3) float
        Query points and triangle corners.

    Returns
    -------
    point : (n,3) float
    bary : (n,3) float
        Barycentric coordinates of ``point`` with respect to (a, b, c).
    """
    p, a, b, c = (np.asarray(x, dtype=np.float64) for x in (p, a, b, c))
    ab, ac, ap = b - a, c - a, p - a
    d1 = row_dots(ab, ap)
    d2 = row_dots(ac, ap)
    bp = p - b
    d3 = row_dots(ab, bp)
    d4 = row_dots(ac, bp)
    cp = p - c
    d5 = row_dots(ab, cp)
    d6 = row_dots(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    # the Voronoi region of each query, in Ericson's order (the first that holds): corners
    # a, b, edge ab, corner c, edges ac, bc, else the interior; each region's coordinates
    # are then computed on its own queries only
    region = np.select([(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (vc <= 0) & (d1 >= 0) & (d3 <= 0),
                        (d6 >= 0) & (d5 <= d6), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
                        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)], [0, 1, 2, 3, 4, 5], 6)
    bary = np.zeros((p.shape[0], 3))
    for r, corner in ((0, 0), (1, 1), (3, 2)):
        bary[region == r, corner] = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        i = np.flatnonzero(region == 2)  # edge ab
        t = d1[i] / (d1[i] - d3[i])
        bary[i, 0], bary[i, 1] = 1 - t, t
        i = np.flatnonzero(region == 4)  # edge ac
        t = d2[i] / (d2[i] - d6[i])
        bary[i, 0], bary[i, 2] = 1 - t, t
        i = np.flatnonzero(region == 5)  # edge bc
        t = (d4[i] - d3[i]) / ((d4[i] - d3[i]) + (d5[i] - d6[i]))
        bary[i, 1], bary[i, 2] = 1 - t, t
        i = np.flatnonzero(region == 6)  # interior
        denom = va[i] + vb[i] + vc[i]
        v, w = vb[i] / denom, vc[i] / denom
        bary[i, 0], bary[i, 1], bary[i, 2] = 1 - v - w, v, w
    # degenerate (zero-area) triangles give NaN above: fall back to the nearest corner
    bad = ~np.all(np.isfinite(bary), axis=1)
    if bad.any():
        corners = np.stack([a[bad], b[bad], c[bad]], axis=1)
        k = np.argmin(np.linalg.norm(corners - p[bad, None], axis=2), axis=1)
        bary[bad] = np.eye(3)[k]
    point = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return point, bary


def _lagrange():
    try:
        return lazy_import("lagrange")  # imported on use
    except ImportError as exc:  # pragma: no cover - declared dependency
        raise ImportError(
            "closest-point queries and ray casts need adobe-lagrange (pip install adobe-lagrange)"
        ) from exc


def lagrange_mesh(points: np.ndarray, triangles: np.ndarray):
    """A lagrange ``SurfaceMesh`` of ``points`` (v,3) and ``triangles`` (t,3), in float32 and
    uint32 as lagrange's Embree ray caster takes them."""
    mesh = _lagrange().SurfaceMesh()
    mesh.add_vertices(np.ascontiguousarray(points, dtype=np.float32))
    mesh.add_triangles(np.ascontiguousarray(triangles, dtype=np.uint32))
    return mesh


def lagrange_caster(points: np.ndarray, triangles: np.ndarray):
    """lagrange's Embree ray caster of one triangle mesh (:func:`lagrange_mesh`), committed,
    and the mesh's index in it (for ``update_vertices``)."""
    caster = _lagrange().raycasting.RayCaster()
    index = caster.add_mesh(lagrange_mesh(points, triangles))
    caster.commit_updates()
    return caster, index


class BodyProximity:
    """Closest-point queries on one body surface (a BVH built once, updatable).

    Parameters
    ----------
    body : Mesh
        The body; its fan triangulation is what is queried.

    Notes
    -----
    For another pose or character with the same connectivity, call :meth:`update`
    instead of building a new index (Embree refits the BVH).
    """

    def __init__(self, body: Mesh):
        self.topology: Topology = body.topology
        self._tri32 = np.ascontiguousarray(self.topology.triangles, dtype=np.uint32)
        self._set_points(body.points, first=True)

    def _set_points(self, points: np.ndarray, first: bool = False):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        # float32 BVH around the body's centre keeps round-off relative to body size
        self._origin = 0.5 * (self.points.min(0) + self.points.max(0))
        if first:
            self._caster, self._mesh_index = lagrange_caster(self.points - self._origin, self._tri32)
        else:
            self._caster.update_vertices(self._mesh_index, lagrange_mesh(self.points - self._origin, self._tri32))
            self._caster.commit_updates()

    @classmethod
    def follow(cls, previous: "BodyProximity | None", body: Mesh) -> "BodyProximity":
        """An index of ``body`` in its current pose: ``previous`` (an index of a body of the
        same connectivity, e.g. its last pose) moved to ``body``'s points, or a new index
        when there is none. For a loop over a body's poses."""
        if previous is None:
            return cls(body)
        previous.update(body)
        return previous

    def update(self, body: Mesh) -> None:
        """Move the indexed surface to ``body``'s points (same connectivity required)."""
        if not body.topology.same_as(self.topology):
            raise ValueError("BodyProximity.update needs a body with the same connectivity")
        self._set_points(body.points)

    def query(self, queries: np.ndarray) -> SurfacePoints:
        """Closest surface point of every query.

        Parameters
        ----------
        queries : (n,3) float

        Returns
        -------
        SurfacePoints
        """
        q = np.ascontiguousarray(np.asarray(queries, dtype=np.float64).reshape(-1, 3))
        q32 = np.ascontiguousarray(q - self._origin, dtype=np.float32)
        if q.shape[0] == 0:
            e = np.zeros(0, dtype=np.int64)
            return SurfacePoints(e, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), e)
        hits = self._caster.closest_point(q32 if q.shape[0] > 1 else q32.reshape(1, 3))
        tri_idx = np.asarray(hits.facet_index, dtype=np.int64).reshape(-1)
        ok = np.asarray(hits.hit, dtype=bool).reshape(-1)
        if not ok.all():  # pragma: no cover - Embree point queries on a non-empty mesh always hit
            fallback = closest_points_brute_force(self.points, self.topology.triangles, q[~ok])
            tri_idx[~ok] = fallback.triangle
        tri = self.topology.triangles[tri_idx]
        p = self.points
        point, bary = closest_point_on_triangles(q, p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]])
        dist = np.linalg.norm(q - point, axis=1)
        return SurfacePoints(tri_idx, bary, point, dist, self.topology.triangle_face[tri_idx])


def closest_points(body: Mesh, queries: np.ndarray) -> SurfacePoints:
    """Closest point on ``body`` for every query (one-off; builds a :class:`BodyProximity`)."""
    return BodyProximity(body).query(queries)


def closest_points_brute_force(points: np.ndarray, triangles: np.ndarray, queries: np.ndarray,
                               chunk: int = 256) -> SurfacePoints:
    """Reference closest points by testing every triangle (O(n·t); for tests only).

    Parameters
    ----------
    points : (v,3) float
    triangles : (t,3) int
    queries : (n,3) float
    """
    points = np.asarray(points, dtype=np.float64)
    queries = np.asarray(queries, dtype=np.float64)
    a, b, c = (points[triangles[:, i]] for i in range(3))
    t = triangles.shape[0]
    best_tri = np.empty(queries.shape[0], dtype=np.int64)
    best_d = np.empty(queries.shape[0])
    for s in range(0, queries.shape[0], chunk):
        q = queries[s:s + chunk]
        qq = np.repeat(q, t, axis=0)
        pt, _ = closest_point_on_triangles(qq, np.tile(a, (len(q), 1)), np.tile(b, (len(q), 1)),
                                           np.tile(c, (len(q), 1)))
        d = np.linalg.norm(qq - pt, axis=1).reshape(len(q), t)
        best_tri[s:s + chunk] = np.argmin(d, axis=1)
        best_d[s:s + chunk] = d[np.arange(len(q)), best_tri[s:s + chunk]]
    tri = triangles[best_tri]
    point, bary = closest_point_on_triangles(queries, points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]])
    return SurfacePoints(best_tri, bary, point, best_d, np.full(best_tri.shape, -1))


def body_proximity(body: Mesh, proximity: BodyProximity | None = None) -> BodyProximity:
    """``proximity``, the closest-point index the caller already built on ``body`` in its
    current pose (the caller vouches for it), or a new one.

    Parameters
    ----------
    body : Mesh
    proximity : BodyProximity, optional

    Returns
    -------
    BodyProximity
    """
    return proximity if proximity is not None else BodyProximity(body)
