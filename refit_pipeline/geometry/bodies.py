"""Checks of a body mesh as studios ship it, before anything is bound to it.

Most defects of production bodies are handled where they matter: holes and several
pieces by the inside test (:mod:`.rays`), points no face uses by the bounding box
(:meth:`.mesh.Mesh.bbox_diagonal`) and the frame field (:func:`.frames.direction_field`),
slivers and mixed polygons by the polygon operators. What cannot be handled is refused
here with one line naming the body and the defect.
"""

from __future__ import annotations

import numpy as np

from ..errors import TopologyError
from .mesh import Mesh

__all__ = ["check_body"]


def check_body(body: Mesh, role: str = "body") -> None:
    """Refuse a body whose faces are wound inconsistently.

    Two faces that share an edge and run along it the same way face opposite sides: their
    normals cancel in the vertex normals the binding, the warp and the transport rest on,
    and the refit drifts (measured on the sample tshirt with half the faces flipped: 1.6x
    the clean refit's gap error, the round cap instead of 5 rounds). Non-manifold edges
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
