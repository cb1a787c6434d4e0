"""Tiny orthographic Embree ray-cast renderer for previews and contact sheets.

Depends on numpy and embreex only; Pillow is imported lazily by :func:`save_png` and
:func:`contact_sheet`. No pxr import: callers pass plain arrays.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

__all__ = ["render_meshes", "triangulate", "save_png", "contact_sheet", "VIEWS"]

#: view name -> (direction the camera looks along, camera up vector), Y-up scenes
VIEWS = {
    "front": (np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0])),
    "back": (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),
    "side": (np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),  # from the character's left (+X)
    "right": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    "three_quarter": (np.array([-0.5, -0.15, -0.85]), np.array([0.0, 1.0, 0.0])),
    "top": (np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0])),
}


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


def _basis(view):
    if isinstance(view, str):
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


def render_meshes(meshes, view="front", width=400, height=800, background=(255, 255, 255),
                  light=None, margin=0.04, bounds=None, ambient=0.25):
    """Render triangle meshes with an orthographic camera and Lambert shading.

    Parameters
    ----------
    meshes : list of (points, triangles, rgb)
        ``points`` is an (n, 3) float array, ``triangles`` an (m, 3) int array of indices into
        ``points`` (see :func:`triangulate` for polygon meshes) and ``rgb`` a 3-sequence of
        floats in [0, 1] or ints in [0, 255]. Meshes are two-sided.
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

    Returns
    -------
    numpy.ndarray of uint8, shape (height, width, 3)
        The image, row 0 at the top.

    Notes
    -----
    One primary ray per pixel through an Embree scene (``embreex``); shading is
    ``ambient + (1 - ambient) * |n . l|`` with the geometric face normal, so inverted
    normals do not turn black. The camera frames the bounding box with equal scale on
    both axes.
    """
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    d, up, right = _basis(view)
    pts_all = [np.asarray(m[0], dtype=np.float64) for m in meshes]
    if bounds is None:
        allp = np.concatenate([p.reshape(-1, 3) for p in pts_all]) if pts_all else np.zeros((1, 3))
        lo, hi = allp.min(0), allp.max(0)
    else:
        lo, hi = np.asarray(bounds, dtype=np.float64)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    cu, cr, cd = corners @ up, corners @ right, corners @ d
    su, sr = cu.max() - cu.min(), cr.max() - cr.min()
    scale = max(su / height, sr / width) * (1 + 2 * margin)  # world units per pixel
    scale = max(scale, 1e-9)
    cu0, cr0 = 0.5 * (cu.max() + cu.min()), 0.5 * (cr.max() + cr.min())
    depth0 = cd.min() - 1.0 - 0.1 * (cd.max() - cd.min())

    img = np.empty((height, width, 3), dtype=np.float64)
    img[:] = np.asarray(background, dtype=np.float64) / 255.0
    if not meshes:
        return (img * 255).round().astype(np.uint8)

    scene = rtcs.EmbreeScene()
    tri_all, colors = [], []
    for i, (p, t, c) in enumerate(meshes):
        t = np.asarray(t, dtype=np.int64).reshape(-1, 3)
        p = np.asarray(p, dtype=np.float32)
        if len(t) == 0:
            tri_all.append(np.zeros((0, 3, 3)))
            colors.append(np.zeros(3))
            continue
        TriangleMesh(scene, p[t])
        tri_all.append(p[t].astype(np.float64))
        c = np.asarray(c, dtype=np.float64)
        colors.append(c / 255.0 if c.max() > 1.0 else c)
    nonempty = [i for i, t in enumerate(tri_all) if len(t)]
    geom_ids = {gid: i for gid, i in enumerate(nonempty)}

    jj, ii = np.meshgrid(np.arange(width), np.arange(height))
    r = (jj.ravel() + 0.5 - width / 2) * scale + cr0
    u = (height / 2 - (ii.ravel() + 0.5)) * scale + cu0
    origins = (r[:, None] * right + u[:, None] * up + depth0 * d).astype(np.float32)
    dirs = np.tile(d.astype(np.float32), (len(origins), 1))
    res = scene.run(origins, dirs, output=1)
    geom = np.asarray(res["geomID"])
    prim = np.asarray(res["primID"])
    hit = geom >= 0
    if light is None:
        light = -d + 0.6 * up - 0.4 * right
    light = np.asarray(light, dtype=np.float64)
    light /= np.linalg.norm(light)
    out = img.reshape(-1, 3)
    for gid, mi in geom_ids.items():
        sel = hit & (geom == gid)
        if not sel.any():
            continue
        tri = tri_all[mi][prim[sel]]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        lam = np.abs(n @ light)
        facing = np.abs(n @ d)
        shade = ambient + (1 - ambient) * (0.75 * lam + 0.25 * facing)
        out[sel] = np.clip(shade[:, None] * colors[mi][None, :], 0, 1)
    return (img * 255).round().astype(np.uint8)


def save_png(image: np.ndarray, path: str) -> None:
    """Write an (H, W, 3) uint8 array to ``path`` as PNG (needs Pillow)."""
    from PIL import Image

    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path, optimize=True)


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
    labels = [list(l) for l in labels] if labels is not None else [[""] * len(r) for r in rows]
    lh = label_height if any(any(l) for l in labels) else 0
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
