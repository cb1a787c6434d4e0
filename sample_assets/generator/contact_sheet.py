"""docs/sample_assets.png: all characters at rest, each garment on its source body in every pose
(the low-poly ones last), and each garment's sewing panels (UV islands) on the garment and in UV space."""
from __future__ import annotations

import colorsys
import os

import numpy as np

from geom import quads_to_tris
from refit_pipeline.render import contact_sheet, render_meshes, save_png
from skel import POSE_NAMES

SKIN = (0.84, 0.72, 0.62)


def _panel_colors(names, base):
    h0, l0, s0 = colorsys.rgb_to_hls(*base)
    out = {}
    for i, n in enumerate(sorted(names)):
        h = (h0 + 0.13 * i) % 1.0
        out[n] = colorsys.hls_to_rgb(h, 0.45 + 0.1 * (i % 3), max(0.45, s0))
    return out


def _uv_image(g, size=260):
    from PIL import Image, ImageDraw

    st, idx = g.st()
    img = Image.new("RGB", (size, size), (250, 250, 250))
    dr = ImageDraw.Draw(img)
    lo = st.min(0)
    span = max(float((st.max(0) - lo).max()), 1e-9)
    scale = (size - 12) / span
    cols = _panel_colors(set(g.panel), g.color)
    corners = idx.reshape(-1, 4)
    for f, c in enumerate(corners):
        pts = [(6 + (st[k, 0] - lo[0]) * scale, size - 6 - (st[k, 1] - lo[1]) * scale) for k in c]
        col = tuple(int(255 * x) for x in cols[g.panel[f]])
        dr.polygon(pts, fill=col)
    dr.rectangle([0, 0, size - 1, size - 1], outline=(180, 180, 180))
    return np.asarray(img)


def build(chars, garments, path):
    rows, labels = [], []
    bounds = [[-62, 0, -40], [62, 185, 40]]
    for view in ("front", "side"):
        r, lab = [], []
        for name, ch in chars.items():
            T = quads_to_tris(ch.faces)
            r.append(render_meshes([(ch.rest, T, SKIN)], view, 195, 320, bounds=bounds))
            lab.append(f"{name} ({ch.height:.0f} cm)" if view == "front" else f"{name} side")
        rows.append(r)
        labels.append(lab)
    pb = [[-85, 0, -70], [85, 195, 70]]
    combos = [("tshirt", ["tshirt"]), ("hoodie over tshirt", ["tshirt", "hoodie"]), ("jeans", ["jeans"]),
              ("skirt", ["skirt"]), ("outfit", ["jeans", "tshirt", "hoodie"]),
              ("tshirt_lowpoly", ["tshirt_lowpoly"]), ("skirt_lowpoly", ["skirt_lowpoly"])]
    for title, names in combos:
        src = garments[names[0]].source
        ch = chars[src]
        T = quads_to_tris(ch.faces)
        r, lab = [], []
        for k, pd in enumerate(ch.pose_data()):
            for view in ("front", "side") if k else ("front", "side", "back"):
                meshes = [(pd["points"], T, SKIN)]
                for n in names:
                    g = garments[n]
                    meshes.append((g.posed[k], quads_to_tris(g.faces), g.color))
                r.append(render_meshes(meshes, view, 152, 250, bounds=pb))
                if view == "front":
                    lab.append(f"{title}: t={k + 1} {POSE_NAMES[k]}" if k == 0 else f"t={k + 1} {POSE_NAMES[k]}")
                else:
                    lab.append(view)
        rows.append(r)
        labels.append(lab)
    # sewing panels: 3/4 view coloured by panel + UV layout (dense garments, then the low-poly ones)
    for group in (("tshirt", "hoodie", "jeans", "skirt"), ("tshirt_lowpoly", "skirt_lowpoly")):
        _panel_row(garments, group, rows, labels)
    sheet = contact_sheet(rows, labels)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp.png"
    save_png(sheet, tmp)
    os.replace(tmp, path)


def _panel_row(garments, names, rows, labels):
    r, lab = [], []
    for n in names:
        g = garments[n]
        cols = _panel_colors(set(g.panel), g.color)
        meshes = []
        for pname in sorted(set(g.panel)):
            F = g.faces[np.asarray([p == pname for p in g.panel])]
            meshes.append((g.V, quads_to_tris(F), cols[pname]))
        lo, hi = g.V.min(0) - 2, g.V.max(0) + 2
        r.append(render_meshes(meshes, "three_quarter", 180, 260, bounds=[lo, hi]))
        lab.append(f"{n}: {len(g.V)} verts, panels")
        r.append(_uv_image(g))
        lab.append(f"{n} UV islands ({len(set(g.panel))})")
    rows.append(r)
    labels.append(lab)
