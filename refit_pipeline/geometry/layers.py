"""Layer stacks: how high each outer-layer vertex sits over the garment layers under it.

A layer group (a t-shirt under a hoodie) is refit as one garment, inner layer first. Its
order is measured on the inner layer's own surface: each outer vertex is paired, in the
source pose, with its closest point on the layers under it (its partner, kept as surface
coordinates), and its height over that point along their normal there, turned away from the
body, says which side of them it is on at any pose.

Heights over the *body* do not compare layers where the body folds (a seated waist, a raised
arm): the two layers' closest body points fall on different body parts, and the difference of
their heights flags outer vertices that lie well above the inner layer and misses some that
lie below it (docs/BENCHMARKS.md, "Animated sequences").

Used by the intersection post-pass (:mod:`.collisions`) to find and lift outer vertices that
sank into the layer under them, and by the benchmarks' layer-order figure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .binding import closest_points
from .mesh import Mesh, connected_components
from .util import row_dots, row_lengths, unitize

__all__ = ["Layer", "LayerHeights", "layer_stack", "FACING"]

#: a vertex is over (or under) a layer where its offset from its partner point on the layer
#: is within 45 degrees of the layer's normal there; past the layer's edge it points sideways
FACING = np.sqrt(0.5)


@dataclass(frozen=True)
class LayerHeights:
    """Outer-layer vertices over their partner points on the layers under them, at some pose.

    Attributes
    ----------
    point : (m,3) float
        The partner point on the inner layers.
    normal : (m,3) float
        The inner layers' unit normal there, pointing away from the body.
    height : (m,) float
        Signed height of the vertex over that point along ``normal`` (negative: below).
    distance : (m,) float
        Distance from the vertex to that point.
    """

    point: np.ndarray
    normal: np.ndarray
    height: np.ndarray
    distance: np.ndarray

    @property
    def facing(self) -> np.ndarray:
        """(m,) bool: the vertex lies across the inner surface (its offset within 45° of
        ``normal``), not beside its edge."""
        return np.abs(self.height) >= FACING * self.distance

    @property
    def lateral(self) -> np.ndarray:
        """(m,) float: each vertex's distance from its partner across the normal (along the layer)."""
        return np.sqrt(np.maximum(self.distance ** 2 - self.height ** 2, 0.0))


class Layer:
    """One outer layer of a group and the layers under it, each outer vertex paired in the source.

    Each outer vertex's partner is its closest point on the layers under it in the source
    pose, kept as surface coordinates (a triangle and barycentrics): the layers move together,
    so the partner stays the point beneath it, and a refit's fold cannot pair it with another
    sheet of the inner layer (the torso's side of a raised arm's armpit instead of the
    sleeve's), as a closest point looked up again would.

    Parameters
    ----------
    outer : (m,) int
        The outer layer's vertices in the group's concatenated points (unused points left out).
    inner : Mesh
        The layers under it (the concatenation's prefix, so its vertex indices are the
        group's), at the source pose.
    away : (p,) float
        +1 or -1 per inner vertex: the sign that turns its vertex normal away from the body
        (one per connected piece of the inner layers).
    source_points : (n,3) float
        The group at the source pose.

    Attributes
    ----------
    corners : (m,3) int
        The inner vertices of each partner's triangle.
    bary : (m,3) float
        Its barycentric coordinates there.
    paired : (m,) bool
        Outer vertices across the inner layers' surface from their partner in the source (not
        beside its edge, as a hoodie's sleeve past the t-shirt's is): the ones a side is read for.
    tucked : (m,) bool
        Paired outer vertices under the inner layers in the source: left there, as tucked-in
        vertices are left inside the body.
    """

    def __init__(self, outer: np.ndarray, inner: Mesh, away: np.ndarray, source_points: np.ndarray):
        self.outer, self.inner, self.away = outer, inner, away
        found = closest_points(inner, source_points[outer])
        self.corners, self.bary = inner.triangles[found.triangle], found.bary
        source = self.heights(source_points)
        self.paired = source.facing
        self.tucked = source.facing & (source.height < 0)

    def heights(self, points: np.ndarray) -> LayerHeights:
        """The outer vertices' heights over their partners with the group at ``points`` (n,3)."""
        partner = np.einsum("mc,mcd->md", self.bary, points[self.corners])
        vertex_normals = self.inner.with_points(points[:self.inner.n_vertices]).vertex_normals() * self.away[:, None]
        normal = unitize(np.einsum("mc,mcd->md", self.bary, vertex_normals[self.corners]), 1e-300)
        offset = points[self.outer] - partner
        return LayerHeights(partner, normal, row_dots(offset, normal), row_lengths(offset))


def _away_from_body(inner: Mesh, body_normals: np.ndarray) -> np.ndarray:
    """(p,) ±1: per connected piece of ``inner``, the sign that turns its vertex normals away from
    the body, by an area-weighted vote of its vertices (one sign per piece, as its faces turn
    together: a vertex's own vote flips where the body's normal at its binding does, under a
    raised arm)."""
    normals, areas = inner.vertex_normals_and_areas()
    vote = areas * row_dots(normals, body_normals)
    _, piece = connected_components(inner.topology.vertex_adjacency)
    return np.where(np.bincount(piece, vote)[piece] < 0, -1.0, 1.0)


def layer_stack(garments: list[Mesh], points: np.ndarray, body_normals: np.ndarray) -> list[Layer]:
    """Every outer layer of a group with the layers under it.

    Parameters
    ----------
    garments : list of Mesh
        The group, inner first; ``points`` (n,3) are their points concatenated in that order.
    points : (n,3) float
        The group at the source pose.
    body_normals : (n,3) float
        Unit body normals at each vertex's binding: which way is away from the body.

    Returns
    -------
    list of Layer (empty for a single garment).
    """
    if len(garments) < 2:
        return []
    sizes = np.cumsum([0] + [g.n_vertices for g in garments])
    layers = []
    for k in range(1, len(garments)):
        inner = garments[0] if k == 1 else Mesh.concatenate(garments[:k])
        inner = inner.with_points(points[:sizes[k]])
        away = _away_from_body(inner, body_normals[:sizes[k]])
        layers.append(Layer(sizes[k] + garments[k].topology.used_vertices, inner, away, points))
    return layers
