"""The report's pictures: a tile per refit (source | refit | heat map) and a detail sheet.

Pure numpy + the Embree renderer (:mod:`refit_pipeline.render`); no pxr here.
"""

from __future__ import annotations

import numpy as np

from refit_pipeline.render import RayScene, contact_sheet, heat_colors

__all__ = ["HEAT_METRICS", "GARMENT_COLORS", "SKIN", "INSIDE", "garment_bounds", "heat_values", "GarmentScene",
           "tile", "strip", "detail_sheet", "DETAIL_ROWS"]

SKIN = (0.87, 0.72, 0.60)
BODY_UNDER_HEAT = (0.80, 0.80, 0.80)  # neutral body, so the heat colours read on their own
INSIDE = np.array([0.85, 0.0, 0.85])  # magenta: vertex inside the target body (gap map)
GARMENT_COLORS = [(0.93, 0.93, 0.90), (0.75, 0.12, 0.12), (0.20, 0.30, 0.60), (0.50, 0.30, 0.60),
                  (0.25, 0.55, 0.35), (0.85, 0.60, 0.15), (0.35, 0.35, 0.38), (0.15, 0.55, 0.65)]

#: heat map name -> (what is painted, the quality gate that sets the top of its scale)
HEAT_METRICS = {
    "gap": ("change of the distance to the body", "tightness_deviation_p95"),
    "distortion": ("edge-length distortion", "edge_distortion_p95"),
}


def garment_bounds(points: np.ndarray, pad: float = 0.12) -> np.ndarray:
    """(2, 3) box around a garment's (n, 3) points, grown by ``pad`` x its diagonal.

    Every picture is framed on its own garment, so a child's refit is as legible as the
    adult source; the body outside the box is cropped.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    g = pad * float(np.linalg.norm(hi - lo))
    return np.stack([lo - g, hi + g])


def heat_values(quality, metric: str) -> np.ndarray:
    """(n,) per-vertex values of ``metric`` ('gap' or 'distortion') from a FitQuality."""
    if metric == "gap":
        return quality.gap_error
    if metric == "distortion":
        return quality.vertex_distortion
    raise ValueError(f"unknown heat metric {metric!r}; expected one of {', '.join(HEAT_METRICS)}")


def _heat_rgb(quality, metric: str, vmax: float) -> np.ndarray:
    """(n, 3) float colours of ``metric`` from 0 (blue) to ``vmax`` (red); magenta inside the body (gap)."""
    rgb = heat_colors(heat_values(quality, metric), 0.0, vmax)
    if metric == "gap":
        rgb[quality.inside] = INSIDE
    return rgb


class GarmentScene:
    """A garment on a body in one BVH, pictured shaded or as heat maps, from any view and size.

    Parameters
    ----------
    body_points : (b, 3) float; body_triangles : (s, 3) int
    points : (n, 3) float; triangles : (t, 3) int
        The garment.
    color : RGB triple, the garment's colour.
    quality : validate.checks.FitQuality, optional
        Needed for the heat maps.
    heat_max : {'gap': float, 'distortion': float}, optional
        Value at the red end of each heat map (the metric's quality gate).
    """

    def __init__(self, body_points, body_triangles, points, triangles, color, quality=None, heat_max=None):
        self.scene = RayScene([(body_points, body_triangles, SKIN), (points, triangles, color)])
        self.bounds = garment_bounds(points)
        self.quality, self.heat_max = quality, heat_max or {}
        self._heat: dict[str, np.ndarray] = {}
        self._shots: dict[tuple, np.ndarray] = {}

    def shot(self, kind: str, view: str, width: int, height: int) -> np.ndarray:
        """(height, width, 3) uint8 picture; ``kind`` is 'shaded', 'gap' or 'distortion'
        (magenta marks vertices inside the body on the gap map). Rendered once per arguments."""
        key = (kind, view, width, height)
        if key not in self._shots:
            self._shots[key] = self._render(kind, view, width, height)
        return self._shots[key]

    def heat_colors(self, kind: str) -> np.ndarray:
        """(n, 3) float per-vertex colours of the garment's ``kind`` heat map (computed once)."""
        if kind not in self._heat:
            if self.quality is None:
                raise ValueError(f"a {kind!r} heat map needs the refit's quality")
            self._heat[kind] = _heat_rgb(self.quality, kind, self.heat_max[kind])
        return self._heat[kind]

    def _render(self, kind: str, view: str, width: int, height: int) -> np.ndarray:
        colors = None if kind == "shaded" else [BODY_UNDER_HEAT, self.heat_colors(kind)]
        return self.scene.render(view, width=width, height=height, bounds=self.bounds, margin=0.0, colors=colors)


def tile(*images: np.ndarray, gap: int = 2) -> np.ndarray:
    """Images of one height side by side with ``gap`` white pixels between them."""
    h = images[0].shape[0]
    sep = np.full((h, gap, 3), 255, dtype=np.uint8)
    parts = [images[0]]
    for im in images[1:]:
        parts += [sep, im]
    return np.concatenate(parts, axis=1)


DETAIL_ROWS = (("shaded", "refit"), ("gap", "gap change"), ("distortion", "distortion"))


def strip(source_front: np.ndarray, refit: "GarmentScene", *, width: int, height: int) -> np.ndarray:
    """One row for the report's worst cases: source front | refit front, side, back | both heat maps (front)."""
    shots = [("shaded", "front"), ("shaded", "side"), ("shaded", "back"), ("gap", "front"), ("distortion", "front")]
    return tile(source_front, *(refit.shot(k, v, width, height) for k, v in shots), gap=4)


def detail_sheet(source: dict, refit: "GarmentScene", *, views, width: int, height: int, source_name: str,
                 target: str) -> np.ndarray:
    """A labelled sheet: rows source / refit / gap map / distortion map, one column per view.

    ``source`` maps each view to the source picture (same size), ``refit`` is the refit's
    :class:`GarmentScene`.
    """
    rows = [[source[v] for v in views]] + [[refit.shot(k, v, width, height) for v in views] for k, _ in DETAIL_ROWS]
    labels = [[f"{source_name} (source), {v}" for v in views]] + [
        [f"{target}: {label}, {v}" for v in views] for _, label in DETAIL_ROWS]
    return contact_sheet(rows, labels=labels)


def skinned_sheet(refit: "GarmentScene", skinned: "GarmentScene", *, views, width: int, height: int, target: str,
                  frame: str) -> np.ndarray:
    """A labelled sheet for a skinned refit at one frame: row 1 the per-pose refit, row 2
    the rest shape skinned by UsdSkel with the target's animation, one column per view."""
    rows = [[refit.shot("shaded", v, width, height) for v in views], [skinned.shot("shaded", v, width, height)
                                                                       for v in views]]
    labels = [[f"{target} frame {frame}: per-pose refit, {v}" for v in views],
              [f"{target} frame {frame}: skinned (UsdSkel), {v}" for v in views]]
    return contact_sheet(rows, labels=labels)
