"""Checks of a body mesh as studios ship it, before anything is bound to it.

Most defects of production bodies are handled where they matter: holes and several
pieces by the inside test (:mod:`.rays`), points no face uses by the bounding box
(:meth:`.mesh.Mesh.bbox_diagonal`) and the frame field (:func:`.frames.direction_field`),
slivers and mixed polygons by the polygon operators. What cannot be handled is refused
here with one line naming the body and the defect.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError, TopologyError
from .mesh import Mesh

__all__ = ["check_body", "check_garment_reach", "check_target_scale", "MAX_GARMENT_REACH", "MAX_SCALE_RATIO"]

#: Farthest a garment point any face uses may lie from the source body's bounding box, in
#: the body's bounding-box diagonals. A real garment lies within a fraction of one; a
#: damaged file that still parses as finite numbers gives points like 1e23, which would
#: leave the relaxation's definiteness to round-off (weights spanning 1e90).
MAX_GARMENT_REACH = 1e3

#: Largest ratio between the source and a target body's sizes (bounding-box diagonals), either
#: way. Characters differ by a few times at most (units are converted before); a body 1e30
#: times its source's size is damaged values, and its closest-point queries leave Embree's
#: float32 range (every query then misses and falls back to a search over all triangles).
MAX_SCALE_RATIO = 1e3


def check_body(body: Mesh, role: str = "body") -> None:
    """Refuse a body whose faces are wound inconsistently.

    Two faces that share an edge and run along it the same way face opposite sides: their
    normals cancel in the vertex normals the binding, the warp and the transport rest on,
    and the refit drifts: the gap error grows and the loop runs to the round cap instead of
    converging (docs/BENCHMARKS.md, "Bodies as studios ship them"). Non-manifold edges
    (three or more faces) are allowed and not counted.

    Parameters
    ----------
    body : Mesh
    role : str
        What the mesh is ("source body"), for the message.

    Raises
    ------
    TopologyError
        Naming the body, the number of such edges and one of them.
    """
    t = body.topology
    a = t.face_vertex_indices
    b = a[t.corner_next]
    n = np.int64(max(body.n_vertices, 1))
    key = np.minimum(a, b) * n + np.maximum(a, b)
    forward = a < b
    order = np.argsort(key, kind="stable")
    k, f = key[order], forward[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    uses = np.diff(np.r_[starts, k.size])
    n_forward = np.add.reduceat(f.astype(np.int64), starts)
    bad = (uses == 2) & (n_forward != 1)
    if bad.any():
        e = int(k[starts[np.flatnonzero(bad)[0]]])
        raise TopologyError(
            f"{body.name or role}: {int(bad.sum())} edges join faces wound in opposite directions "
            f"(e.g. vertices {e // n}-{e % n}); the {role}'s faces must be consistently oriented")


def check_garment_reach(garment: Mesh, body: Mesh, role: str = "garment") -> None:
    """Refuse a garment whose used points lie absurdly far from the body it is fitted on.

    Parameters
    ----------
    garment : Mesh
        Points no face uses are not checked (they follow the warp and touch no system).
    body : Mesh
        The source body.
    role : str
        What the garment is, for the message when it has no name.

    Raises
    ------
    InputError
        Naming the garment, how far its farthest point lies and the limit, in the body's
        size (:data:`MAX_GARMENT_REACH` bounding-box diagonals).
    """
    pts = garment.points[garment.topology.used_vertices]
    if pts.size == 0:
        return
    lo, hi = body.points.min(0), body.points.max(0)
    size = float(np.linalg.norm(hi - lo))
    # distance of each point to the body's bounding box (0 inside it)
    reach = float(np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0.0), axis=1).max())
    if not reach <= MAX_GARMENT_REACH * size:
        raise InputError(
            f"{garment.name or role}: points lie up to {reach:.3g} from the source body's bounding box, more than "
            f"{MAX_GARMENT_REACH:g} times the body's size ({size:.3g}): damaged point values, or a garment of "
            "another scene")


def check_target_scale(source: Mesh, target: Mesh) -> None:
    """Refuse a target body whose size is absurd next to the source body's.

    Raises
    ------
    InputError
        Naming the target and both sizes, when the ratio of the bounding-box diagonals
        exceeds :data:`MAX_SCALE_RATIO` either way (or is not finite).
    """
    a, b = source.bbox_diagonal(), target.bbox_diagonal()
    if not (b <= MAX_SCALE_RATIO * a and a <= MAX_SCALE_RATIO * b):
        raise InputError(f"{target.name or 'target body'}: its size ({b:.3g}) is more than {MAX_SCALE_RATIO:g} "
                         f"times from the source body's ({a:.3g}): damaged point values, or a body of another scene")
