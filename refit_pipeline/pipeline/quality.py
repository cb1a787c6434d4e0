"""Fit-quality figures `run` records per task (``run --json``, the manifest).

The edge distortion is the figure ``validate`` gates with ``quality.edge_distortion_p95``
(:func:`refit_pipeline.validate.checks.edge_distortion`), computed here on the points the
refit just made, so a run says how close each task came to its gate without a
``validate`` pass. The other gates need ray casts against the target body and stay in
``validate``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def edge_distortion_p95(rests: list[np.ndarray], points: list[np.ndarray], edges: list[np.ndarray]) -> float:
    """95th percentile over a garment's edges of ``|r_e / median(r) - 1|``.

    Parameters
    ----------
    rests, points : per mesh piece of the garment, (n_i, 3) float
        The garment as modelled (on the source body) and refit, same frame, same space.
    edges : per piece, (e_i, 2) int
        Unique undirected edges of the piece. ``r_e`` is an edge's refit length over its
        modelled length (edges of zero modelled length are left out); dividing by the
        median leaves out the overall change of size (a child's shirt is smaller, not
        distorted). 0 for a garment without edges.
    """
    from refit_pipeline.geometry.metrics import edge_length_ratios

    ratios = [edge_length_ratios(rest, pts, e) for rest, pts, e in zip(rests, points, edges)]
    r = np.concatenate(ratios) if ratios else np.zeros(0)
    if not r.size:
        return 0.0
    med = float(np.median(r))
    return float(np.percentile(np.abs(r / med - 1.0), 95)) if med > 0 else 0.0


#: Figures within this relative difference of the largest are tied; the earliest frame wins.
#: The same pose repeated over frames gives figures 1e-10 apart whose order is the float32
#: write's round-off (``run`` and ``validate`` both measure the points as written, read back
#: in world space; their sums may still differ in the last bits).
TIE_RELATIVE = 1e-6


def worst_frame(values: dict) -> Any:
    """The frame whose figure is largest, the earliest of those tied with it.

    Parameters
    ----------
    values : {time: float}
        One figure per frame; times are time codes (float) or None for the default, which
        sorts first. ``run``'s figures and ``validate``'s go through this same rule.

    Returns
    -------
    The chosen time (a key of ``values``), or None when ``values`` is empty.
    """
    if not values:
        return None
    times = sorted(values, key=lambda t: float("-inf") if t is None else float(t))
    top = max(values.values())
    return next(t for t in times if values[t] >= top - TIE_RELATIVE * abs(top))


def quality_summary(stats: dict) -> dict[str, dict[str, Any]]:
    """Per garment, the worst frame's edge distortion: ``{garment: {"edge_distortion_p95", "worst_frame"}}``.

    ``stats`` is ``{time: {"edge_distortion_p95": {garment: float}, ...}}`` (one task's
    frames, :func:`~refit_pipeline.pipeline.execute.refit_unit`). Figures are rounded
    like the convergence records, so the manifest stays byte-identical between re-runs.
    """
    from refit_pipeline.usd.layers import CONVERGENCE_DIGITS, frame_key

    per_garment: dict[str, dict] = {}  # garment -> {time: figure}
    for t, s in stats.items():
        for garment, value in s.get("edge_distortion_p95", {}).items():
            per_garment.setdefault(garment, {})[t] = float(value)
    out: dict[str, dict[str, Any]] = {}
    for garment, values in per_garment.items():
        t = worst_frame(values)
        out[garment] = {"edge_distortion_p95": float(f"{values[t]:.{CONVERGENCE_DIGITS}g}"),
                        "worst_frame": frame_key(t)}
    return out


def refit_seconds(stats: dict) -> float:
    """Seconds one task's refits took over its frames (not the shared per-frame preparation)."""
    return float(sum(s.get("seconds", 0.0) for s in stats.values()))
