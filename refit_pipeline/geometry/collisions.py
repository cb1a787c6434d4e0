"""Post-process: move garment vertices out of the target body, smoothly.

The talk removed garment/body intersections with a proprietary cloth simulator; this is
our open replacement. Each round:

1. find garment vertices inside the target body (Embree ray parity, :mod:`.rays`) that
   were not inside the source body (a tucked belt stays tucked), and, for layer groups,
   outer-layer vertices that sank below the inner layer;
2. give each offender a target just outside (closest body point + ``clearance`` along the
   body normal, or the inner layer's height + clearance), with its weight boosted;
3. solve for the smallest affine-invariant change that moves them there: every other vertex
   is pulled to stay put, and the change spreads through the same energy the refit
   minimises, so the garment stays smooth instead of getting a per-vertex snap.

The modified system L + diag(w), w boosted on the pinned vertices, differs from the
refit's own matrix only on the pinned diagonal, so it is solved with the refit's factor
through the Woodbury identity (:class:`.solver.DiagonalUpdate`: one back-substitution per
newly pinned vertex, kept across rounds); above ``MAX_LOW_RANK`` pinned vertices it is
factored anew. Conjugate gradients preconditioned with the refit's factor needed too many
iterations at the boost that pins vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .binding import BodyProximity
from .mesh import Mesh
from .rays import BodyRays
from .solver import DiagonalUpdate

MAX_LOW_RANK = 1500  # pinned vertices solved through the refit's factor; more: refactor

__all__ = ["IntersectionReport", "resolve_intersections"]


@dataclass
class IntersectionReport:
    """What the post-pass did.

    Attributes
    ----------
    inside_before, inside_after : int
        Garment vertices inside the target body that were outside the source body.
    layer_before, layer_after : int
        Outer-layer vertices below the inner layer (layer groups only).
    rounds : int
    moved : int
        Vertices given a push target in any round.
    """

    inside_before: int
    inside_after: int
    layer_before: int
    layer_after: int
    rounds: int
    moved: int


def _layer_offenders(refitter, points, proximity, normals_tri, clearance):
    """Outer-layer vertices lying over an inner layer but not above it by ``clearance``.

    Returns (indices, target heights above the body) for the offenders.
    """
    if len(refitter.garment_sizes) < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    from scipy.spatial import cKDTree  # noqa: PLC0415 - 0.2 s to import; layer groups only

    parts = np.cumsum([0] + refitter.garment_sizes)
    cp = proximity.query(points)
    n = normals_tri[cp.triangle]
    height = np.sum((points - cp.point) * n, axis=1)
    idx_out, need = [], []
    for k in range(1, len(refitter.garment_sizes)):
        inner = np.arange(parts[0], parts[k])
        outer = np.arange(parts[k], parts[k + 1])
        dist, nn = cKDTree(cp.point[inner]).query(cp.point[outer])
        over = dist < 4 * clearance
        base = height[inner][nn]
        # detect below half the clearance, lift to the full clearance: hysteresis, so a
        # lifted vertex is not flagged again by the solve's last fraction of a millimetre
        bad = over & (height[outer] < base + 0.5 * clearance)
        idx_out.append(outer[bad])
        need.append(base[bad] + clearance)
    return np.concatenate(idx_out), np.concatenate(need)


def resolve_intersections(refitter, points: np.ndarray, target_body: Mesh, *, clearance: float | None = None,
                          rounds: int = 6, boost: float = 1000.0,
                          max_push_ratio: float = 5.0,
                          proximity: BodyProximity | None = None) -> tuple[np.ndarray, IntersectionReport]:
    """Push refit garment vertices out of the target body (and outer layers above inner ones).

    Parameters
    ----------
    refitter : GarmentRefitter
        The refitter that produced ``points`` (its system matrix and factor are reused).
    points : (n,3) float
        Refit positions (``RefitResult.points``).
    target_body : Mesh
    clearance : float, optional
        Distance kept from the body (and between layers); default 0.15 % of the target's
        bounding-box diagonal (about 3 mm on a 1.8 m character).
    rounds : int
        Detect/push/solve rounds.
    boost : float
        Weight multiplier of pushed vertices relative to their tightness.
    max_push_ratio : float
        Longest push, in clearances, for a vertex caught where body parts interpenetrate.
    proximity : BodyProximity, optional
        Closest-point index of ``target_body`` if the caller has one (the refit does).

    Returns
    -------
    points : (n,3) float
    report : IntersectionReport
    """
    if refitter.solver is None:
        raise ValueError("resolve_intersections needs a relaxation refitter (mode 'full' or 'relax')")
    if clearance is None:
        clearance = 1.5e-3 * target_body.bbox_diagonal()
    max_push = max_push_ratio * clearance
    x = np.array(points, dtype=np.float64)
    inside_src = refitter.inside_source()
    proximity = proximity or BodyProximity(target_body)
    rays = BodyRays(target_body)
    tri_normals = target_body.triangle_normals()
    m = refitter.mass
    pinned = np.zeros(len(x), dtype=bool)
    push = np.zeros_like(x)
    update = DiagonalUpdate(refitter.solver)
    before = after = layer_before = layer_after = None
    done = 0
    for _ in range(rounds + 1):
        inside = rays.inside(x) & ~inside_src
        lay_idx, lay_h = _layer_offenders(refitter, x, proximity, tri_normals, clearance)
        if before is None:
            before, layer_before = int(inside.sum()), int(lay_idx.size)
        after, layer_after = int(inside.sum()), int(lay_idx.size)
        if done == rounds or (not inside.any() and lay_idx.size == 0):
            break
        done += 1
        # push targets: out of the body along the normal of the closest point...
        y = x.copy()
        idx = np.flatnonzero(inside)
        if idx.size:
            cp = proximity.query(x[idx])
            n = tri_normals[cp.triangle]
            y[idx] = cp.point + clearance * n
            # where that is still inside (interpenetrating body parts), leave along the
            # same normal to the first crossing after which the point is outside
            still = rays.inside(y[idx])
            if still.any():
                ex, ok = rays.exits(x[idx][still], n[still], clearance)
                sub = idx[still]
                # exits through a whole limb would drag the garment by centimetres: a
                # vertex squeezed between two body parts is left for a simulator
                ok &= np.linalg.norm(ex - x[sub], axis=1) <= max_push
                y[sub[ok]] = ex[ok]
                keep = sub[~ok]
                y[keep] = x[keep]
                idx = np.setdiff1d(idx, keep)
        # ...and outer layers back above the inner one
        if lay_idx.size:
            cp = proximity.query(x[lay_idx])
            y[lay_idx] = cp.point + lay_h[:, None] * tri_normals[cp.triangle]
        moved_now = np.zeros(len(x), dtype=bool)
        moved_now[idx] = True
        moved_now[lay_idx] = True
        push[moved_now] = y[moved_now] - x[moved_now]
        pinned |= moved_now
        # solve (L + W) δ = W (y - x): pinned vertices go to their target (earlier pushes
        # are held: δ = 0 pulls them to stay), every other vertex is pulled to stay
        w = m.copy()
        w[pinned] *= boost
        goal = np.where(moved_now[:, None], push, 0.0)

        pin = np.flatnonzero(pinned)
        if pin.size <= MAX_LOW_RANK:
            delta = update.solve(pin, w[pin] - m[pin], w[:, None] * goal)
        else:
            delta = refitter.factor(w).solve(w[:, None] * goal)
        x = x + delta
    report = IntersectionReport(before, after, layer_before, layer_after, done, int(pinned.sum()))
    return x, report
