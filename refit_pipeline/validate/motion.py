"""Range of motion: a skinned refit posed by UsdSkel through its character's own animation.

:func:`range_of_motion` poses the garment at every time sample of the target's animation
(whether or not the garment has a refit there) and measures each frame: new vertices inside
the posed body (outside it in the bind pose) in %, their depth in % of the body's height,
and the p95 stretch of the edges against the rest shape. ``validate`` gates the worst frame
of each (:mod:`.worker`); the report shows the worst frame's posed garment.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["MotionFrame", "RangeOfMotion", "animation_times", "range_of_motion"]

METRICS = ("inside", "depth", "stretch")


@dataclass
class MotionFrame:
    """One animation frame of a skinned garment."""

    time: float
    inside: float   # % of the garment's vertices inside the posed body, not inside it as bound
    depth: float    # the deepest of them, % of the body's height (0 when none)
    stretch: float  # p95 over edges of |l / l_rest - 1|


@dataclass
class RangeOfMotion:
    """Every animation frame's figures, and the posed garment and body at any of them."""

    frames: list[MotionFrame] = field(default_factory=list)
    posed: dict = field(default_factory=dict)    # time -> (n, 3) world points of the skinned garment
    body: object = None                          # the target's execute._Body

    def worst(self, metric: str) -> MotionFrame | None:
        """The frame with the largest ``metric`` (the first of equals), or None without frames."""
        return max(self.frames, key=lambda f: getattr(f, metric), default=None)


def animation_times(body) -> list[float]:
    """The garment time codes of every time sample of ``body``'s animation (execute._Body)."""
    return [t / body.time_scale for t in body.evaluator.time_samples()]


def range_of_motion(stage, prims: list[str], body, up: int, edges: np.ndarray,
                    posed: dict | None = None) -> RangeOfMotion:
    """Pose the skinned ``prims`` of ``stage`` (their ``points`` are the rest shape) through every
    time sample of ``body``'s animation.

    Parameters
    ----------
    stage : the assembly (or task) stage with the target's variant selected
    prims : skinned Mesh prim paths, concatenated in this order
    body : the target's opened body (:func:`refit_pipeline.pipeline.execute.open_body`)
    up : the up axis index (1 for Y, 2 for Z), for the body's height
    edges : (e, 2) int edges of the concatenated garment
    posed : {time: (n, 3) world points}, optional
        The garment already posed by UsdSkel at some of the :func:`animation_times` (the
        caller's own checks); the others are posed here.

    Returns
    -------
    RangeOfMotion, with no frames when the body has no animation.
    """
    from refit_pipeline.geometry.binding import BodyProximity
    from refit_pipeline.geometry.rays import points_inside
    from refit_pipeline.usd.mesh import apply_matrix, local_to_world
    from refit_pipeline.usd.skinning import skinned_world_points
    from refit_pipeline.validate.checks import edge_stretch
    from pxr import Usd

    out = RangeOfMotion(body=body)
    times = animation_times(body)
    if not times:
        return out
    rest = []
    for p in prims:
        prim = stage.GetPrimAtPath(p)
        pts = np.asarray(prim.GetAttribute("points").Get(), dtype=np.float64)
        rest.append(apply_matrix(pts, local_to_world(prim, Usd.TimeCode.Default())))
    rest = np.concatenate(rest)
    inside_at_bind = points_inside(body.mesh(None), rest)  # tucked in as bound: not the rig's doing
    posed = dict(posed or {})
    missing = [t for t in times if t not in posed]
    if missing:
        per_prim = [skinned_world_points(stage, p, missing) for p in prims]
        posed.update({t: np.concatenate([pp[t] for pp in per_prim]) for t in missing})
    prox = None
    for t in times:
        pts = posed[t]
        bmesh = body.mesh(t)
        height = float(np.ptp(bmesh.points[:, up]))
        inside = points_inside(bmesh, pts) & ~inside_at_bind
        depth = 0.0
        if inside.any():
            prox = BodyProximity.follow(prox, bmesh)
            depth = float(prox.query(pts[inside]).distance.max()) / height * 100
        out.frames.append(MotionFrame(t, float(inside.mean() * 100), depth,
                                      float(np.percentile(edge_stretch(rest, pts, edges), 95))))
        out.posed[t] = pts
    return out
