"""Tiny orthographic Embree ray-cast renderer for previews, reports and contact sheets.

Depends on numpy and embreex only; Pillow is imported lazily by :func:`save_png` and
:func:`contact_sheet`. No pxr import: callers pass plain arrays.

A :class:`RayScene` builds the Embree BVH once and renders it from several views (the report
renders every refit from front, side and back); :func:`render_meshes` is the one-shot form.
Colours are per mesh (an RGB triple) or per vertex (an ``(n, 3)`` array, interpolated with
the hit's barycentric coordinates), which is how :func:`heat_colors` maps show on a garment.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

__all__ = ["RayScene", "render_meshes", "triangulate", "heat_colors", "HEAT_STOPS", "save_png",
           "contact_sheet", "VIEWS"]

#: view name -> (direction the camera looks along, camera up vector), Y-up scenes
VIEWS = {
    "front": (np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0])),
    "back": (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),
    "side": (np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),  # from the character's left (+X)
    "right": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    "three_quarter": (np.array([-0.5, -0.15, -0.85]), np.array([0.0, 1.0, 0.0])),
    "top": (np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0])),
}

#: colour stops of the heat map, low to high (blue, pale yellow, red), in [0, 1] RGB
HEAT_STOPS = np.array([[0.19, 0.33, 0.75], [0.45, 0.72, 0.90], [0.98, 0.95, 0.75],
                       [0.97, 0.55, 0.25], [0.75, 0.08, 0.12]])


def triangulate(face_vertex_counts: Sequence[int], face_vertex_indices: Sequence[int]) -> np.ndarray:
    """Fan-triangulate a polygon mesh given USD-style counts and indices.

    Parameters
    ----------
    face_vertex_counts : sequence of int, shape (F,)
        Number of vertices of each face (>= 3).
    face_vertex_indices : sequence of int, shape (sum(counts),)
        Concatenated vertex indices of all faces.

    Returns
    -------
    numpy.ndarray of int64, shape (T, 3)
        Triangles ``(v0, vk, vk+1)`` for each face, in face order.
    """
    from refit_pipeline.geometry.mesh import Topology  # noqa: PLC0415 - pure numpy, no pxr

    idx = np.asarray(face_vertex_indices, dtype=np.int64)
    if idx.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    return Topology(face_vertex_counts, idx, int(idx.max()) + 1).triangles


def heat_colors(values: np.ndarray, vmin: float = 0.0, vmax: float = 1.0) -> np.ndarray:
    """Map scalars to heat-map colours (blue = low, red = high) for per-vertex shading.

    Parameters
    ----------
    values : (n,) float
        Values per vertex; NaN maps to grey.
    vmin, vmax : float
        Values at the two ends of the scale; values outside are clamped.

    Returns
    -------
    (n, 3) float
        RGB in [0, 1].
    """
    v = np.asarray(values, dtype=np.float64)
    span = vmax - vmin if vmax > vmin else 1.0
    s = np.clip((v - vmin) / span, 0.0, 1.0) * (len(HEAT_STOPS) - 1)
    s = np.nan_to_num(s, nan=0.0)
    i = np.minimum(s.astype(np.int64), len(HEAT_STOPS) - 2)
    f = (s - i)[:, None]
    rgb = (1 - f) * HEAT_STOPS[i] + f * HEAT_STOPS[i + 1]
    rgb[~np.isfinite(v)] = 0.6
    return rgb


def _basis(view):
    if isinstance(view, str):
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}; expected one of {', '.join(VIEWS)}")
        d, up = VIEWS[view]
    else:
        d, up = view
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d)
    up = np.asarray(up, dtype=np.float64)
    right = np.cross(d, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    return d, up, right


def _as_rgb(color, n_points: int) -> np.ndarray:
    """(3,) per-mesh or (n, 3) per-vertex colour as floats in [0, 1]."""
    c = np.asarray(color, dtype=np.float64)
    if c.ndim == 2 and c.shape != (n_points, 3):
        raise ValueError(f"per-vertex colours have shape {c.shape}, expected ({n_points}, 3)")
    if c.ndim not in (1, 2) or c.shape[-1] != 3:
        raise ValueError(f"colour must be an RGB triple or an (n, 3) array, got shape {c.shape}")
    return c / 255.0 if c.size and c.max() > 1.0 else c


class RayScene:
    """Triangle meshes in one Embree BVH, rendered with orthographic cameras and Lambert shading.

    Parameters
    ----------
    meshes : list of (points, triangles, color)
        ``points`` is an (n, 3) float array, ``triangles`` an (m, 3) int array of indices into
        ``points`` (see :func:`triangulate` for polygon meshes) and ``color`` an RGB triple
        (floats in [0, 1] or ints in [0, 255]) or an (n, 3) array of per-vertex colours.
        Meshes are two-sided.
    """

    def __init__(self, meshes):
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        self._scene = rtcs.EmbreeScene()
        self._tris: list[np.ndarray] = []   # per Embree geometry: (m, 3, 3) float64 corners
        self._faces: list[np.ndarray] = []  # per Embree geometry: (m, 3) vertex indices
        self._colors: list[np.ndarray] = []
        self._geometry_of: list[int | None] = []  # input mesh -> Embree geometry id (None: empty)
        self._sizes: list[int] = []
        pts_all = []
        for p, t, c in meshes:
            p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
            t = np.asarray(t, dtype=np.int64).reshape(-1, 3)
            pts_all.append(p)
            self._sizes.append(len(p))
            if len(t) == 0:
                self._geometry_of.append(None)
                continue
            self._geometry_of.append(len(self._tris))
            TriangleMesh(self._scene, p.astype(np.float32), t.astype(np.int32))  # indexed: half the build time
            self._tris.append(p[t])
            self._faces.append(t)
            self._colors.append(_as_rgb(c, len(p)))
        allp = np.concatenate(pts_all) if pts_all else np.zeros((0, 3))
        self._points = allp  # depth range of the rays
        self.bounds = np.stack([allp.min(0), allp.max(0)]) if len(allp) else np.zeros((2, 3))

    def render(self, view="front", width=400, height=800, background=(255, 255, 255), light=None,
               margin=0.04, bounds=None, ambient=0.25, colors=None) -> np.ndarray:
        """Render one view.

        Parameters
        ----------
        view : {'front', 'side', 'back', 'right', 'three_quarter', 'top'} or (direction, up)
            Camera orientation for a Y-up scene whose characters face +Z. ``'front'`` looks
            along -Z, ``'side'`` looks at the character's left side (along -X).
        width, height : int
            Image size in pixels.
        background : 3-tuple of int
            Background colour (0-255).
        light : (3,) array-like, optional
            Direction towards the light in world space; defaults to a key light above-left of
            the camera.
        margin : float
            Fraction of the framed extent left empty around the bounding box.
        bounds : (2, 3) array-like, optional
            World-space box to frame instead of the meshes' own bounding box (use the same box
            for several renders to keep a common scale).
        ambient : float
            Ambient term added to the Lambert term.
        colors : list, optional
            One colour (or None to keep the scene's) per input mesh, in the order given to
            the constructor: the same BVH renders shaded and heat-map versions of a scene.

        Returns
        -------
        (height, width, 3) uint8
            The image, row 0 at the top.
        """
        palette = list(self._colors)
        if colors is not None:
            if len(colors) != len(self._geometry_of):
                raise ValueError(f"colors has {len(colors)} entries for {len(self._geometry_of)} meshes")
            for gid, size, c in zip(self._geometry_of, self._sizes, colors):
                if gid is not None and c is not None:
                    palette[gid] = _as_rgb(c, size)
        d, up, right = _basis(view)
        lo, hi = np.asarray(bounds if bounds is not None else self.bounds, dtype=np.float64)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        cu, cr, cd = corners @ up, corners @ right, corners @ d
        su, sr = cu.max() - cu.min(), cr.max() - cr.min()
        scale = max(su / height, sr / width, 1e-12) * (1 + 2 * margin)  # world units per pixel
        cu0, cr0 = 0.5 * (cu.max() + cu.min()), 0.5 * (cr.max() + cr.min())
        # start rays well in front of everything: the framed box may crop the scene
        sd = self._points @ d if len(self._points) else cd
        depth0 = min(cd.min(), sd.min()) - 1.0 - 0.1 * (max(cd.max(), sd.max()) - min(cd.min(), sd.min()))

        img = np.empty((height * width, 3), dtype=np.float64)
        img[:] = np.asarray(background, dtype=np.float64) / 255.0
        if not self._tris:
            return (img.reshape(height, width, 3) * 255).round().astype(np.uint8)
        jj, ii = np.meshgrid(np.arange(width), np.arange(height))
        r = (jj.ravel() + 0.5 - width / 2) * scale + cr0
        u = (height / 2 - (ii.ravel() + 0.5)) * scale + cu0
        origins = (r[:, None] * right + u[:, None] * up + depth0 * d).astype(np.float32)
        dirs = np.tile(d.astype(np.float32), (len(origins), 1))
        res = self._scene.run(origins, dirs, output=1)
        geom, prim = np.asarray(res["geomID"]), np.asarray(res["primID"])
        bu, bv = np.asarray(res["u"], dtype=np.float64), np.asarray(res["v"], dtype=np.float64)
        hit = geom >= 0
        if light is None:
            light = -d + 0.6 * up - 0.4 * right
        light = np.asarray(light, dtype=np.float64)
        light /= np.linalg.norm(light)
        for gid in np.unique(geom[hit]):
            sel = hit & (geom == gid)
            tri = self._tris[gid][prim[sel]]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            shade = ambient + (1 - ambient) * (0.75 * np.abs(n @ light) + 0.25 * np.abs(n @ d))
            color = palette[gid]
            if color.ndim == 2:  # per vertex: barycentric blend of the hit triangle's corners
                f = self._faces[gid][prim[sel]]
                w1, w2 = bu[sel, None], bv[sel, None]
                color = (1 - w1 - w2) * color[f[:, 0]] + w1 * color[f[:, 1]] + w2 * color[f[:, 2]]
            img[sel] = np.clip(shade[:, None] * color, 0, 1)
        return (img.reshape(height, width, 3) * 255).round().astype(np.uint8)


def render_meshes(meshes, view="front", width=400, height=800, background=(255, 255, 255),
                  light=None, margin=0.04, bounds=None, ambient=0.25):
    """Render triangle meshes once: ``RayScene(meshes).render(view, ...)``.

    See :class:`RayScene` for ``meshes`` and :meth:`RayScene.render` for the other
    parameters. One primary ray per pixel through an Embree scene (``embreex``); shading is
    ``ambient + (1 - ambient) * (0.75 |n.l| + 0.25 |n.d|)`` with the geometric face normal,
    so inverted normals do not turn black. The camera frames the bounding box with equal
    scale on both axes.

    Returns
    -------
    (height, width, 3) uint8
    """
    return RayScene(meshes).render(view, width=width, height=height, background=background, light=light,
                                   margin=margin, bounds=bounds, ambient=ambient)


def save_png(image: np.ndarray, path: str, optimize: bool = True) -> None:
    """Write an (H, W, 3) uint8 array to ``path`` as PNG (needs Pillow).

    ``optimize=False`` encodes ~3x faster for ~10 % larger files (the report's choice).
    """
    from PIL import Image

    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path, optimize=optimize)


def save_animated_png(images: Sequence[np.ndarray], path: str, durations_ms: Sequence[int]) -> None:
    """Write (H, W, 3) uint8 frames of one size to ``path`` as an animated PNG (APNG, needs Pillow).

    Browsers play it with no script; viewers without APNG support show the first frame.
    ``durations_ms`` gives each frame's display time; the animation loops.
    """
    from PIL import Image

    frames = [Image.fromarray(np.asarray(im, dtype=np.uint8)) for im in images]
    frames[0].save(path, format="PNG", save_all=True, append_images=frames[1:], duration=list(durations_ms),
                   loop=0, optimize=False)


def contact_sheet(rows: Iterable[Sequence[np.ndarray]], labels=None, pad=6, background=(255, 255, 255),
                  label_height=18):
    """Tile images (equal heights per row) into one sheet, with optional text labels.

    Parameters
    ----------
    rows : iterable of sequences of (H, W, 3) uint8 arrays
        Images of one row must share their height.
    labels : iterable of sequences of str, optional
        One label per image, drawn above it (Pillow's default font).
    pad : int
        Pixels between tiles.

    Returns
    -------
    numpy.ndarray of uint8, shape (H, W, 3)
    """
    from PIL import Image, ImageDraw

    rows = [list(r) for r in rows]
    labels = [list(row) for row in labels] if labels is not None else [[""] * len(r) for r in rows]
    lh = label_height if any(any(row) for row in labels) else 0
    widths = [sum(im.shape[1] for im in r) + pad * (len(r) + 1) for r in rows]
    heights = [max(im.shape[0] for im in r) + lh + pad for r in rows]
    W, H = max(widths), sum(heights) + pad
    sheet = Image.new("RGB", (W, H), tuple(background))
    draw = ImageDraw.Draw(sheet)
    y = pad
    for r, lab, h in zip(rows, labels, heights):
        x = pad
        for im, text in zip(r, lab):
            if text:
                draw.text((x + 2, y + 2), text, fill=(20, 20, 20))
            sheet.paste(Image.fromarray(im), (x, y + lh))
            x += im.shape[1] + pad
        y += h
    return np.asarray(sheet)
