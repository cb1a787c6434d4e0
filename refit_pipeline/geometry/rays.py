"""Ray queries on a body through Embree (embreex): inside/outside tests.

A point is inside a closed body when a ray from it crosses the surface an odd number of
times. One ray can be fooled by grazing hits or small holes, so three rays in fixed
generic directions vote.
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh

__all__ = ["points_inside"]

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
    rtcs, TriangleMesh = _embree()
    centre = 0.5 * (body.points.min(0) + body.points.max(0))
    tris = (body.points - centre)[body.triangles].astype(np.float32)
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, tris)
    pts = np.asarray(points, dtype=np.float64) - centre
    eps = 1e-5 * max(body.bbox_diagonal(), 1e-12)
    votes = sum((_crossings(scene, pts, d, eps) % 2 == 1).astype(int) for d in _DIRECTIONS)
    return votes >= 2
