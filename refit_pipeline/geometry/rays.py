"""Ray queries on a body through Embree (embreex): inside/outside tests.

A point is inside a closed body when a ray from it crosses the surface an odd number of
times. One ray can be fooled by grazing hits or small holes, so three rays in fixed
generic directions vote.
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh

__all__ = ["BodyRays", "points_inside", "exit_points"]

_DIRECTIONS = np.array([
    [0.5773, 0.5774, 0.5774],
    [-0.6574, 0.2611, -0.7069],
    [0.1352, -0.9431, 0.3037],
])


def _embree():
    try:
        import embreex.rtcore_scene as rtcs  # noqa: PLC0415 - optional accelerator, imported on use
        from embreex.mesh_construction import TriangleMesh  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover - declared dependency
        raise ImportError("ray queries need embreex (pip install embreex)") from exc
    return rtcs, TriangleMesh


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
        res = scene.run(org[idx], dirs[idx], output=1)
        hit = res["geomID"] >= 0
        count[idx[hit]] += 1
        alive[idx[~hit]] = False
        step = (res["tfar"][hit] + eps).astype(np.float32)
        org[idx[hit]] += dirs[idx[hit]] * step[:, None]
    return count


def _scene(body: Mesh):
    rtcs, TriangleMesh = _embree()
    centre = 0.5 * (body.points.min(0) + body.points.max(0))
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, (body.points - centre)[body.triangles].astype(np.float32))
    return scene, centre


class BodyRays:
    """An Embree scene of one body, built once for many inside/exit queries."""

    def __init__(self, body: Mesh):
        self.body = body
        self.scene, self.centre = _scene(body)
        self.eps = 1e-5 * max(body.bbox_diagonal(), 1e-12)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool, see :func:`points_inside`."""
        pts = np.asarray(points, dtype=np.float64) - self.centre
        votes = sum((_crossings(self.scene, pts, d, self.eps) % 2 == 1).astype(int) for d in _DIRECTIONS)
        return votes >= 2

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
    dirs = dirs / np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-300)
    scene, centre, eps = rays.scene, rays.centre, rays.eps
    org = pts - centre
    travelled = np.zeros(len(pts))
    out = pts.copy()
    found = np.zeros(len(pts), dtype=bool)
    todo = np.arange(len(pts))
    for _ in range(max_hits):
        if todo.size == 0:
            break
        res = scene.run(np.ascontiguousarray(org[todo], dtype=np.float32),
                        np.ascontiguousarray(dirs[todo], dtype=np.float32), output=1)
        hit = res["geomID"] >= 0
        todo = todo[hit]
        t = res["tfar"][hit].astype(np.float64)
        travelled[todo] += t
        cand = pts[todo] + dirs[todo] * (travelled[todo] + clearance)[:, None]
        outside = ~rays.inside(cand)
        out[todo[outside]] = cand[outside]
        found[todo[outside]] = True
        todo = todo[~outside]
        travelled[todo] += eps
        org[todo] = pts[todo] - centre + dirs[todo] * travelled[todo][:, None]
    return out, found


def points_inside(body: Mesh, points: np.ndarray) -> np.ndarray:
    """Which points lie inside the (closed) body surface.

    Parameters
    ----------
    body : Mesh
        A closed surface (its fan triangulation is ray-cast).
    points : (n,3) float

    Returns
    -------
    (n,) bool
    """
    return BodyRays(body).inside(points)
