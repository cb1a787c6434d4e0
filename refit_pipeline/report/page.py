"""The report's HTML page: one self-contained file (inline CSS, no network).

Its one script, ``3d/viewer.js`` beside it, adds the 3D views; without it (or without
JavaScript) the page is whole, its "3D" buttons stay hidden.

Takes plain records (:class:`Cell`) so it can be tested without rendering anything.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field

from refit_pipeline.render import HEAT_STOPS

__all__ = ["Cell", "GarmentSection", "METRICS", "MotionView", "Playback", "badge_state", "write_page"]

#: gated metric -> (badge label, unit suffix, format)
METRICS = {
    "edge_distortion_p95": ("distortion p95", "", "{:.3f}"),
    "inside_percent": ("inside", " %", "{:.2f}"),
    "tightness_deviation_p95": ("gap change p95", "", "{:.3f}"),
}
NEAR = 0.8  # a value above NEAR x its limit is flagged amber
VIEWS_3D = "3d"  # the 3D views' folder in the report: viewer.js, bodies/, one folder per garment
VIEWER_SCRIPT = f"{VIEWS_3D}/viewer.js"  # relative to the page


@dataclass
class Cell:
    """One garment x target x frame of the report."""

    garment: str
    target: str
    frame: str                      # "1", or "static"
    values: dict[str, float] = field(default_factory=dict)   # METRICS key -> value
    limits: dict[str, float] = field(default_factory=dict)   # METRICS key -> quality gate
    tile: str = ""                  # image paths relative to the page
    detail: str = ""
    strip: str = ""                 # one-row summary picture (worst cases)
    links: dict[str, str] = field(default_factory=dict)      # label -> relative href (USD files)
    problem: str = ""               # set when there is no refit to show
    state: str = ""                 # manifest state of the task: "up to date" / "stale"
    view3d: dict[str, str] = field(default_factory=dict)     # the 3D view's data attributes (viewer.js)

    @property
    def severity(self) -> float:
        """Largest value / limit over the gates (inf for a missing refit, 0 with no gates)."""
        if self.problem:
            return float("inf")
        return max((self.values[k] / self.limits[k] for k in self.values if self.limits.get(k)), default=0.0)

    def worst_text(self) -> str:
        """'inside 0.45 % (gate 2 %)': the metric closest to (or furthest over) its gate."""
        if self.problem:
            return "missing"
        gated = [k for k in self.values if self.limits.get(k)]
        if not gated:
            return ""
        k = max(gated, key=lambda k: self.values[k] / self.limits[k])
        label, unit, fmt = METRICS[k]
        return f"{label} {fmt.format(self.values[k])}{unit} (gate {self.limits[k]:g}{unit})"

    @property
    def failed(self) -> list[str]:
        return [k for k in self.values if self.limits.get(k) is not None and self.values[k] > self.limits[k]]


@dataclass
class Playback:
    """One garment on one target played over its frames, and how much it pops."""

    target: str
    image: str             # animated PNG, relative to the page
    pop_p99: float         # popping (:func:`refit_pipeline.geometry.metrics.popping`), % of the target's height
    pop_max: float
    worst: tuple[str, str]  # the frame pair of pop_max


@dataclass
class MotionView:
    """A skinned refit at the worst frame of its character's own animation."""

    target: str
    image: str   # relative to the page
    text: str    # the worst frames' figures


@dataclass
class GarmentSection:
    name: str
    source: str
    unit: str
    frames: list[str]
    cells: list[Cell]
    vertices: int = 0
    playback: list[Playback] = field(default_factory=list)  # animations (3 frames or more)
    motion: list[MotionView] = field(default_factory=list)  # skinned refits: their range of motion

    @property
    def severity(self) -> float:
        return max((c.severity for c in self.cells), default=0.0)


def badge_state(value: float, limit: float | None) -> str:
    """'ok', 'near' (above 80 % of the limit) or 'fail'."""
    if limit is None:
        return "ok"
    return "fail" if value > limit else ("near" if value > NEAR * limit else "ok")


_CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:24px;color:#222;background:#fafafa}
h1{font-size:22px;margin:0 0 4px} h2{font-size:18px;margin:28px 0 6px} .sub{color:#666}
table{border-collapse:collapse} td,th{padding:6px;vertical-align:top;text-align:left}
th{font-weight:600;color:#444} .grid td{background:#fff;border:1px solid #e3e3e3}
.cell img,.worst img{display:block;border:1px solid #ddd;background:#fff}
.badges{margin-top:4px;display:flex;flex-wrap:wrap;gap:3px}
.b{font-size:11px;padding:1px 5px;border-radius:8px;white-space:nowrap}
.ok{background:#dff3e3;color:#185c2b}.near{background:#fdf0cf;color:#7a5200}.fail{background:#fbd9d9;color:#8d1111}
.missing{width:300px;height:120px;display:flex;align-items:center;justify-content:center;color:#8d1111;
background:#fff4f4;border:1px dashed #d99;padding:6px;text-align:center}
.links a{font-size:11px;margin-right:6px;color:#246} .state{font-size:11px;color:#888}
.legend{display:inline-block;width:180px;height:12px;vertical-align:middle;border:1px solid #ccc}
.summary td{border-bottom:1px solid #e3e3e3} .worst{display:flex;flex-direction:column;gap:12px}
.worst figure{margin:0;background:#fff;border:1px solid #e3e3e3;padding:8px}
.play{display:flex;flex-wrap:wrap;gap:12px} .play figure{margin:0;background:#fff;border:1px solid #e3e3e3;padding:8px}
.v3d-open{font:inherit;font-size:11px;margin:2px 0;padding:1px 8px;border:1px solid #999;border-radius:8px;background:#fff;
cursor:pointer}
#v3d{position:fixed;inset:0;background:#f6f6f4;z-index:10;display:flex;flex-direction:column}
#v3d[hidden]{display:none} #v3d canvas{flex:1;width:100%;min-height:0;touch-action:none;cursor:grab}
.v3d-bar{display:flex;gap:8px;align-items:center;padding:6px 10px;border-bottom:1px solid #ddd;background:#fff}
.v3d-bar button{font:inherit;padding:2px 10px} .v3d-status{color:#a33}
"""


def _badges(c: Cell) -> str:
    out = []
    for k, (label, unit, fmt) in METRICS.items():
        if k not in c.values:
            continue
        lim = c.limits.get(k)
        title = f"limit {lim:g}{unit}" if lim is not None else "no limit"
        out.append(f'<span class="b {badge_state(c.values[k], lim)}" title="{title}">'
                   f'{label} {fmt.format(c.values[k])}{unit}</span>')
    return f'<div class="badges">{"".join(out)}</div>'


def _links(c: Cell) -> str:
    a = "".join(f'<a href="{html.escape(href)}">{html.escape(label)}</a>' for label, href in c.links.items())
    state = f' <span class="state">{html.escape(c.state)}</span>' if c.state else ""
    return f'<div class="links">{a}{state}</div>'


def _view3d_button(c: Cell) -> str:
    """A hidden "3D" button carrying the view's meshes; viewer.js shows it and opens the view."""
    if not c.view3d:
        return ""
    attrs = "".join(f' data-{k}="{html.escape(v)}"' for k, v in sorted(c.view3d.items()))
    return f'<button type="button" class="v3d-open" hidden{attrs}>3D</button>'


def _cell(c: Cell, tile_size: tuple[int, int]) -> str:
    if c.problem:
        return f'<div class="missing">{html.escape(c.problem)}</div>{_links(c)}'
    w, h = tile_size
    alt = f"{c.garment} on {c.target}, frame {c.frame}: source, refit, heat map"
    return (f'<div class="cell"><a href="{html.escape(c.detail)}"><img src="{html.escape(c.tile)}" width="{w}" '
            f'height="{h}" alt="{html.escape(alt)}"></a>{_badges(c)}{_view3d_button(c)}{_links(c)}</div>')


def _legend(heat: str, heat_label: str) -> str:
    stops = ",".join(f"rgb({int(r * 255)},{int(g * 255)},{int(b * 255)})" for r, g, b in HEAT_STOPS)
    inside = ' <span class="b" style="background:#d900d9;color:#fff">inside the body</span>' if heat == "gap" else ""
    return (f'<p>Tiles: source fit | refit | {html.escape(heat_label)} '
            f'<span class="legend" style="background:linear-gradient(to right,{stops})"></span> '
            f'0 to the garment\'s gate{inside}. Click a tile for front, side and back views with both '
            f'heat maps; <i>3D</i> turns the refit around on its body (drag, wheel; keys s, h, b).</p>')


def _figure_row(intro: str, figures: list[tuple[str, str, str, str]]) -> str:
    """A row of pictures (image, alt text, target, caption) under one explaining line; '' for none."""
    if not figures:
        return ""
    e = html.escape
    items = "".join(f'<figure><img src="{e(image)}" alt="{e(alt)}"><figcaption><b>{e(target)}</b>: {e(caption)}'
                    '</figcaption></figure>' for image, alt, target, caption in figures)
    return f'<p class="sub">{e(intro)}</p><div class="play">{items}</div>'


def write_page(path, *, title: str, config: str, refits_dir: str, sections: list[GarmentSection], worst: list[Cell],
               heat: str, heat_label: str, tile_size: tuple[int, int], strip_width: int, version: str) -> str:
    """Write the page to ``path`` (atomically) and return its text.

    Sections are shown worst first; within a section, targets (rows) are sorted worst
    first and frames (columns) keep their order.
    """
    from refit_pipeline.files import write_text_atomic

    e = html.escape
    cells = [c for s in sections for c in s.cells]
    n_fail = sum(bool(c.failed) for c in cells)
    n_missing = sum(bool(c.problem) for c in cells)
    parts = [f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{e(title)}</title>'
             f'<meta name="viewport" content="width=device-width"><style>{_CSS}</style></head><body>',
             f'<h1>{e(title)}</h1><div class="sub">config {e(config)} &middot; refits in {e(refits_dir)} &middot; '
             f'refit-pipeline {e(version)}</div>',
             f'<p><b>{len(cells)}</b> refits (garment &times; target &times; frame): '
             f'<b>{n_fail}</b> over a quality gate, <b>{n_missing}</b> missing.</p>',
             _legend(heat, heat_label)]
    parts.append('<table class="summary"><tr><th>garment</th><th>source</th><th>refits</th><th>over a gate</th>'
                 '<th>missing</th><th>worst</th></tr>')
    for s in sections:
        bad = [c for c in s.cells if c.failed]
        top = max(s.cells, key=lambda c: c.severity, default=None)
        worst_txt = "" if top is None else f"{top.target} frame {top.frame}: {top.worst_text()}"
        parts.append(f'<tr><td><a href="#g-{e(s.name)}">{e(s.name)}</a></td><td>{e(s.source)}</td>'
                     f'<td>{len(s.cells)}</td><td>{len(bad)}</td><td>{sum(bool(c.problem) for c in s.cells)}</td>'
                     f'<td>{e(worst_txt)}</td></tr>')
    parts.append("</table>")
    if worst:
        parts.append('<h2 id="worst">Worst cases</h2><p class="sub">Largest value / gate first. Each row: '
                     'source | refit front, side, back | gap change | distortion. Click for the full sheet.</p>'
                     '<div class="worst">')
        for c in worst:
            body = (f'<div class="missing">{e(c.problem)}</div>' if c.problem else
                    f'<a href="{e(c.detail)}"><img src="{e(c.strip)}" width="{strip_width}" '
                    f'alt="{e(c.garment)} on {e(c.target)}, frame {e(c.frame)}: source, refit views, heat maps">'
                    f'</a>')
            parts.append(f'<figure><figcaption><b>{e(c.garment)}</b> on <b>{e(c.target)}</b>, frame {e(c.frame)}'
                         f'</figcaption>{body}{"" if c.problem else _badges(c)}{_links(c)}</figure>')
        parts.append("</div>")
    for s in sections:
        parts.append(f'<h2 id="g-{e(s.name)}">{e(s.name)}</h2><div class="sub">modelled on {e(s.source)}'
                     f'{" (layer group " + e(s.unit) + ")" if s.unit != s.name else ""} &middot; {s.vertices:,} '
                     f'vertices</div>')
        parts.append(_figure_row(
            "Played over the frames (source | refit | heat). Popping: how far a refit vertex jumps between two frames "
            "more than the source garment moved against its body (carried to the target), % of the target's height.",
            [(pb.image, f"{s.name} on {pb.target}, every frame", pb.target,
              f"popping p99 {pb.pop_p99:.3f} %, max {pb.pop_max:.2f} % (frames {pb.worst[0]} to {pb.worst[1]})")
             for pb in s.playback]))
        parts.append(_figure_row(
            "Range of motion: the skinned refit posed by UsdSkel through every frame of the character's own "
            "animation, at its worst frame (vertices inside the posed body), beside the refit of the nearest garment "
            "frame.", [(mv.image, f"{s.name} on {mv.target}: skinned at the worst animation frame, and the refit",
                        mv.target, mv.text) for mv in s.motion]))
        rows: dict[str, list[Cell]] = {}
        for c in s.cells:
            rows.setdefault(c.target, []).append(c)
        order = sorted(rows, key=lambda t: -max(c.severity for c in rows[t]))
        parts.append('<table class="grid"><tr><th>target</th>' + "".join(f"<th>frame {e(f)}</th>" for f in s.frames)
                     + "</tr>")
        for t in order:
            by_frame = {c.frame: c for c in rows[t]}
            parts.append(f"<tr><th>{e(t)}</th>" + "".join(
                f"<td>{_cell(by_frame[f], tile_size) if f in by_frame else ''}</td>" for f in s.frames) + "</tr>")
        parts.append("</table>")
    if any(c.view3d for c in cells):
        parts.append(f'<script src="{VIEWER_SCRIPT}"></script>')
    parts.append("</body></html>\n")
    text = "".join(parts)
    write_text_atomic(path, text)
    return text
