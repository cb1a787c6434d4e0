"""Fit-quality metrics: how a refit garment differs from its source fit.

All functions compare a garment's source positions with refit positions of the same
topology (and, where needed, the source and target bodies). Per-element arrays are
returned so callers pick their statistics (mean, p95...).
"""

from __future__ import annotations

import numpy as np

from .binding import closest_points
from .mesh import Mesh

__all__ = [
    "edge_length_ratios",
    "edge_length_distortion",
    "area_distortion",
    "dihedral_change",
    "gap_change",
    "panel_affine_deviation",
    "laplacian_growth",
    "triangle_dihedrals",
    "signed_gaps",
    "stacked_pairs",
    "popping",
]


def edge_length_ratios(rest: np.ndarray, points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(e,) float64: each edge's length in ``points`` over its length in ``rest`` ((n, 3) each;
    ``edges`` (e, 2) int); edges of zero rest length are left out."""
    rest = np.asarray(rest, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    l0 = np.linalg.norm(rest[e[:, 1]] - rest[e[:, 0]], axis=1)
    l1 = np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1)
    ok = l0 > 0
    return l1[ok] / l0[ok]


def edge_length_distortion(garment: Mesh, points: np.ndarray) -> np.ndarray:
    """(e,) float: |l / l0 - 1| for every mesh edge (0 = edge spans kept)."""
    return np.abs(edge_length_ratios(garment.points, points, garment.topology.edges) - 1.0)


def area_distortion(garment: Mesh, points: np.ndarray) -> np.ndarray:
    """(f,) float: |A / A0 - 1| for every face with non-zero rest area."""
    a0 = garment.face_areas()
    a1 = garment.with_points(points).face_areas()
    ok = a0 > 0
    return np.abs(a1[ok] / a0[ok] - 1.0)


def triangle_dihedrals(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Angles between the normals of fan triangles sharing an edge.

    Returns
    -------
    pairs : (p,2) int
        Triangle index pairs sharing an edge (manifold edges only).
    angles : (p,) float
        Angle between their normals, radians (0 = flat).
    """
    tri = mesh.triangles
    e = np.sort(np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(len(tri)), 3)
    _, inv, counts = np.unique(e[:, 0] * np.int64(mesh.n_vertices) + e[:, 1], return_inverse=True,
                               return_counts=True)
    inv = inv.reshape(-1)
    twice = counts[inv] == 2  # manifold interior edges
    order = np.argsort(inv[twice], kind="stable")
    own = owner[twice][order]
    pairs = np.stack([own[0::2], own[1::2]], axis=1)
    return pairs, _pair_angles(mesh, pairs)


def _pair_angles(mesh: Mesh, pairs: np.ndarray) -> np.ndarray:
    n = mesh.triangle_normals()
    return np.arccos(np.clip(np.sum(n[pairs[:, 0]] * n[pairs[:, 1]], axis=1), -1.0, 1.0))


def dihedral_change(garment: Mesh, points: np.ndarray) -> np.ndarray:
    """(p,) float: |change of dihedral angle| in degrees at every interior edge (bending)."""
    pairs, a0 = triangle_dihedrals(garment)
    a1 = _pair_angles(garment.with_points(points), pairs)
    return np.degrees(np.abs(a1 - a0))


def signed_gaps(body: Mesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Height of points above the body along the normal of their closest body triangle.

    Returns
    -------
    heights : (n,) float
        Positive outside (for an outward-facing body).
    closest : (n,3) float
        The closest body points.
    """
    cp = closest_points(body, points)
    n = body.triangle_normals()[cp.triangle]
    return np.sum((np.asarray(points) - cp.point) * n, axis=1), cp.point


def stacked_pairs(garment: Mesh, body: Mesh, vertices: np.ndarray, *, radius: float, min_height: float,
                  min_hops: int = 6, k: int = 16) -> np.ndarray:
    """Pairs of garment vertices stacked over the same spot of the body on different sheets.

    Used to check that a fold-over (a rolled cuff) or a layer stays stacked in order.

    Parameters
    ----------
    garment : Mesh
    body : Mesh
        The body the garment is fitted on.
    vertices : (m,) int
        The garment vertices to consider (e.g. a cuff region).
    radius : float
        Largest distance between the two vertices' closest body points.
    min_height : float
        Smallest height difference above the body.
    min_hops : int
        Smallest edge distance along the garment, so both lie on different sheets.

    Returns
    -------
    (p,2) int
        (lower, upper) pairs, as indices into ``vertices``.
    """
    from scipy.sparse.csgraph import shortest_path  # noqa: PLC0415
    from scipy.spatial import cKDTree  # noqa: PLC0415

    vertices = np.asarray(vertices)
    hops = shortest_path(garment.topology.vertex_adjacency[vertices][:, vertices], unweighted=True, directed=False)
    h, p = signed_gaps(body, garment.points[vertices])
    dist, nn = cKDTree(p).query(p, k=min(k, len(vertices)))
    pairs = [(i, j) for i in range(len(vertices)) for j, dd in zip(nn[i], dist[i])
             if dd < radius and h[j] > h[i] + min_height and hops[i, j] > min_hops]
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def gap_change(garment: Mesh, points: np.ndarray, source_body: Mesh, target_body: Mesh) -> np.ndarray:
    """(n,) float: |distance to target body - distance to source body| per vertex (tightness kept)."""
    g0 = closest_points(source_body, garment.points).distance
    g1 = closest_points(target_body, points).distance
    return np.abs(g1 - g0)


def panel_affine_deviation(garment: Mesh, points: np.ndarray) -> np.ndarray:
    """Per UV panel: how far the refit panel is from an affine image of the source panel.

    The best affine map (least squares) from the panel's source vertices to its refit
    vertices is fitted; the RMS residual is divided by the panel's RMS radius.

    Returns
    -------
    (k,) float, one value per panel (empty without UVs).
    """
    islands = garment.uv_islands()
    if islands is None:
        return np.zeros(0)
    t = garment.topology
    out = []
    corner_island = islands[t.corner_face]
    for island in np.unique(islands):
        verts = np.unique(t.face_vertex_indices[corner_island == island])
        if verts.size < 4:
            continue
        x0 = garment.points[verts]
        x1 = points[verts]
        h = np.hstack([x0, np.ones((len(verts), 1))])
        coef, *_ = np.linalg.lstsq(h, x1, rcond=None)
        resid = x1 - h @ coef
        radius = np.sqrt(np.mean(np.sum((x1 - x1.mean(0)) ** 2, axis=1)))
        out.append(np.sqrt(np.mean(np.sum(resid ** 2, axis=1))) / max(radius, 1e-300))
    return np.asarray(out)


def _umbrella_offsets(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    """(n,) |x_v - mean of its edge neighbours| in median edge lengths of ``points``."""
    e = mesh.topology.edges
    n = mesh.n_vertices
    acc = np.zeros((n, 3))
    np.add.at(acc, e[:, 0], points[e[:, 1]])
    np.add.at(acc, e[:, 1], points[e[:, 0]])
    deg = np.bincount(e.ravel(), minlength=n).astype(np.float64)
    med = float(np.median(np.linalg.norm(points[e[:, 1]] - points[e[:, 0]], axis=1)))
    off = np.linalg.norm(points - acc / np.maximum(deg, 1.0)[:, None], axis=1)
    off[deg == 0] = 0.0
    return off / max(med, 1e-300)


def laplacian_growth(garment: Mesh, points: np.ndarray) -> np.ndarray:
    """(n,) float: how much farther each vertex sits from its neighbours' centroid than modelled.

    ``|x_v - avg(x_N(v))|`` in median edge lengths, refit minus modelled (so a uniform
    scale or a rotation gives 0 and curvature the model already has is not counted). Smooth
    refits stay well below 1; a spike or kink the model does not have reaches 1 and more.
    """
    points = np.asarray(points, dtype=np.float64)
    return _umbrella_offsets(garment, points) - _umbrella_offsets(garment, garment.points)


def _surface_at(points: np.ndarray, triangles: np.ndarray, binding) -> np.ndarray:
    """(n,3) float: ``binding``'s surface points on a body pose with vertex ``points`` (b,3)."""
    tri = triangles[binding.triangle]
    return np.einsum("nk,nkc->nc", binding.bary, points[tri])


def popping(refit: np.ndarray, source: np.ndarray, binding, source_bodies: np.ndarray,
            target_bodies: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(n,) float: how far each refit vertex jumps between two frames more than the source moved.

    The source garment's motion against its body, carried to the target body at the same
    surface coordinates, is the motion a coherent refit makes:
    Δs − Δb_S + Δb_T, with Δs the source garment's motion, Δb_S the source body's at each
    vertex's binding and Δb_T the target body's there. Popping is |Δx − that| for the refit's
    motion Δx. A refit that moves with its inputs pops by about the change of the body's
    shape under the garment; one that changes its mind (a vertex rebound to the other leg)
    pops by the jump. The transported motion moves a vertex's offset from the body without
    turning it: where a body part turns by θ between frames, a garment standing d off it
    scores up to about θ·d without popping, so denser frames measure more exactly.

    Parameters
    ----------
    refit, source : (2,n,3) float
        The refit and the source garment at frames t and t+1.
    binding : SurfacePoints
        The source garment's binding (closest points) on the source body at frame t.
    source_bodies, target_bodies : (2,b,3) float
        Body vertex positions at t and t+1 (same connectivity).
    triangles : (s,3) int
        The bodies' fan triangles (:attr:`.mesh.Topology.triangles`), as ``binding`` uses.
    """
    moved_source = source[1] - source[0]
    moved_source_body = _surface_at(source_bodies[1], triangles, binding) - _surface_at(source_bodies[0], triangles,
                                                                                        binding)
    moved_target_body = _surface_at(target_bodies[1], triangles, binding) - _surface_at(target_bodies[0], triangles,
                                                                                        binding)
    transported = moved_source - moved_source_body + moved_target_body
    return np.linalg.norm(refit[1] - refit[0] - transported, axis=1)
