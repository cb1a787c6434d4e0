"""Pure numpy checks on mesh arrays (USD layout); no pxr here.

Every function takes plain arrays and returns plain arrays or numbers, so the USD
validators and the refit quality gates share them and tests can call them directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refit_pipeline.geometry.mesh import Topology, polygon_vector_areas
from refit_pipeline.geometry.metrics import edge_length_ratios

__all__ = [
    "topology_problems",
    "nonfinite_points",
    "face_areas",
    "degenerate_faces",
    "edge_face_counts",
    "nonmanifold_edges",
    "unique_edges",
    "edge_distortion",
    "FitQuality",
    "fit_quality",
    "primvar_expected_size",
    "percentile",
]


def topology_problems(counts: np.ndarray, indices: np.ndarray, num_points: int) -> list[str]:
    """Reasons the connectivity is malformed (empty list = valid).

    Parameters
    ----------
    counts : (f,) int
        faceVertexCounts.
    indices : (k,) int
        faceVertexIndices.
    num_points : int
        Number of points.

    Returns
    -------
    list of str, one line per problem.
    """
    counts = np.asarray(counts, dtype=np.int64).ravel()
    indices = np.asarray(indices, dtype=np.int64).ravel()
    out = []
    if counts.size == 0:
        out.append("no faces (faceVertexCounts is empty)")
    if (counts < 3).any():
        out.append(f"{int((counts < 3).sum())} faces have fewer than 3 vertices (first: face {int(np.argmax(counts < 3))})")
    if counts.sum() != indices.size:
        out.append(f"faceVertexCounts sum to {int(counts.sum())} but faceVertexIndices has {indices.size} entries")
    bad = (indices < 0) | (indices >= num_points)
    if bad.any():
        out.append(f"{int(bad.sum())} faceVertexIndices are out of range [0, {num_points}) "
                   f"(first: {int(indices[np.argmax(bad)])})")
    return out


def nonfinite_points(points: np.ndarray) -> np.ndarray:
    """Indices of points with a NaN or infinite coordinate.

    Parameters
    ----------
    points : (n, 3) float

    Returns
    -------
    (m,) int64
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return np.flatnonzero(~np.isfinite(p).all(axis=1))


def _face_starts(counts: np.ndarray) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)


def face_areas(points: np.ndarray, counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Polygon areas (the geometry core's vector areas), valid topology assumed.

    Parameters
    ----------
    points : (n, 3) float
    counts : (f,) int
    indices : (k,) int

    Returns
    -------
    (f,) float64
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return np.linalg.norm(polygon_vector_areas(p, Topology(counts, indices, len(p))), axis=1)


def degenerate_faces(points: np.ndarray, counts: np.ndarray, indices: np.ndarray,
                     rel_area: float = 1e-6) -> np.ndarray:
    """Faces that repeat a vertex or whose area is (nearly) zero.

    A face is degenerate when it uses a vertex twice, or its area is below
    ``rel_area`` times the median face area (absolute zero when all are zero).

    Parameters
    ----------
    points : (n, 3) float
    counts : (f,) int
    indices : (k,) int
    rel_area : float
        Threshold relative to the median face area.

    Returns
    -------
    (m,) int64 face indices.
    """
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    areas = face_areas(points, counts, indices)
    med = float(np.median(areas)) if areas.size else 0.0
    small = areas <= rel_area * med if med > 0 else areas <= 0
    face = np.repeat(np.arange(counts.size), counts)
    # repeated vertex inside one face: sort (face, vertex) pairs and look for equal neighbours
    key = face * (int(indices.max(initial=0)) + 1) + indices
    s = np.sort(key)
    dup_faces = np.unique(s[1:][s[1:] == s[:-1]] // (int(indices.max(initial=0)) + 1))
    bad = small.copy()
    bad[dup_faces] = True
    return np.flatnonzero(bad)


def _edges_per_corner(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    starts = _face_starts(counts)
    face = np.repeat(np.arange(counts.size), counts)
    corner = np.arange(indices.size)
    nxt = np.where(corner - starts[face] == counts[face] - 1, starts[face], corner + 1)
    return np.stack([indices, indices[nxt]], axis=1)


def edge_face_counts(counts: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges and how many face sides use each.

    Returns
    -------
    edges : (e, 2) int64, sorted vertex pairs
    uses : (e,) int64
    """
    e = np.sort(_edges_per_corner(counts, indices), axis=1)
    edges, uses = np.unique(e, axis=0, return_counts=True)
    return edges, uses


def nonmanifold_edges(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Edges shared by more than two faces, or used twice in the same direction.

    The second case (two faces with opposite winding across an edge) also breaks a
    manifold, orientable surface.

    Returns
    -------
    (m, 2) int64 vertex pairs.
    """
    directed = _edges_per_corner(counts, indices)
    edges, uses = edge_face_counts(counts, indices)
    d_unique, d_uses = np.unique(directed, axis=0, return_counts=True)
    flipped = np.sort(d_unique[d_uses > 1], axis=1)
    bad = edges[uses > 2]
    if flipped.size:
        bad = np.unique(np.concatenate([bad, flipped]), axis=0)
    return bad


def unique_edges(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(e, 2) int64 undirected edges of a polygon mesh (valid topology assumed)."""
    indices = np.asarray(indices, dtype=np.int64)
    return Topology(counts, indices, int(indices.max(initial=-1)) + 1).edges


def edge_distortion(rest: np.ndarray, points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per-edge length change relative to the garment's overall scale change.

    ``|r_e / median(r) - 1|`` with ``r_e = |edge_e(points)| / |edge_e(rest)|``: a refit
    to a smaller character scales the garment as a whole, which is not distortion;
    stretching one region against the rest is.

    Parameters
    ----------
    rest : (n, 3) float
        The garment as modelled (on the source body, same frame).
    points : (n, 3) float
        The refit garment.
    edges : (e, 2) int

    Returns
    -------
    (e,) float64; zero-length rest edges are left out.
    """
    r = edge_length_ratios(rest, points, edges)
    if r.size == 0:
        return r
    med = float(np.median(r))
    return np.abs(r / med - 1.0) if med > 0 else np.full(r.size, np.inf)


def edge_stretch(rest: np.ndarray, points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(e,) float64 ``|l / l_rest - 1|`` per edge (zero-length rest edges left out): how much
    posing a skinned garment stretches or squashes it against its rest shape."""
    return np.abs(edge_length_ratios(rest, points, edges) - 1.0)



@dataclass
class FitQuality:
    """How one refit garment (one frame) compares with the garment as modelled.

    The summary numbers are what ``refit-pipeline validate`` gates on (``quality:`` in the
    config); the per-vertex arrays are what the report paints as heat maps.

    Attributes
    ----------
    vertex_distortion : (n,) float
        Largest :func:`edge_distortion` of the edges at each vertex (0 for isolated vertices).
    gap_error : (n,) float
        ``|distance to the target body - distance to the source body|`` per vertex, scene units.
    inside : (n,) bool
        Vertices inside the target body.
    edge_distortion_p95 : float
        95th percentile of the per-edge distortion.
    """

    vertex_distortion: np.ndarray
    gap_error: np.ndarray
    inside: np.ndarray
    edge_distortion_p95: float

    @property
    def inside_percent(self) -> float:
        return 100.0 * float(self.inside.mean()) if self.inside.size else 0.0

    @property
    def tightness_deviation_p95(self) -> float:
        return percentile(self.gap_error, 95)

    def summary(self) -> dict[str, float]:
        """The gated numbers, keyed like the config's ``quality:`` block."""
        return {"edge_distortion_p95": self.edge_distortion_p95, "inside_percent": self.inside_percent,
                "tightness_deviation_p95": self.tightness_deviation_p95}


def fit_quality(rest: np.ndarray, points: np.ndarray, edges: np.ndarray, source_gap: np.ndarray,
                target_gap: np.ndarray, inside: np.ndarray) -> FitQuality:
    """Distortion, tightness change and body penetration of a refit garment.

    Parameters
    ----------
    rest : (n, 3) float
        The garment as modelled (on the source body, same frame).
    points : (n, 3) float
        The refit garment.
    edges : (e, 2) int
        Undirected edges (:func:`unique_edges`).
    source_gap, target_gap : (n,) float
        Distance of each vertex to the source body (modelled) and target body (refit).
    inside : (n,) bool
        Refit vertices inside the target body.

    Returns
    -------
    FitQuality
    """
    rest = np.asarray(rest, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    kept = edges[np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1) > 0]
    dist = edge_distortion(rest, points, kept)
    per_vertex = np.zeros(len(rest))
    if dist.size:
        np.maximum.at(per_vertex, kept[:, 0], dist)
        np.maximum.at(per_vertex, kept[:, 1], dist)
    gap = np.abs(np.asarray(target_gap, dtype=np.float64) - np.asarray(source_gap, dtype=np.float64))
    return FitQuality(per_vertex, gap, np.asarray(inside, dtype=bool), percentile(dist, 95))


def primvar_expected_size(interpolation: str, num_points: int, num_faces: int, num_corners: int) -> int | None:
    """Number of elements a primvar of this interpolation needs on a mesh (None: unknown)."""
    return {"constant": 1, "uniform": num_faces, "vertex": num_points, "varying": num_points,
            "faceVarying": num_corners}.get(interpolation)


def percentile(values: np.ndarray, q: float) -> float:
    """``np.percentile`` that gives 0 for an empty array."""
    values = np.asarray(values, dtype=np.float64)
    return float(np.percentile(values, q)) if values.size else 0.0
