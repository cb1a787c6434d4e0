"""docs/sample_assets.png: all characters at rest, and each garment on its source body in every pose."""
from __future__ import annotations

import os

import numpy as np

from geom import quads_to_tris
from refit_pipeline.render import contact_sheet, render_meshes, save_png
from skel import POSE_NAMES

SKIN = (0.84, 0.72, 0.62)


def build(chars, garments, path):
    rows, labels = [], []
    bounds = [[-65, 0, -40], [65, 185, 40]]
    r, lab = [], []
    for name, ch in chars.items():
        T = quads_to_tris(ch.faces)
        r.append(render_meshes([(ch.rest, T, SKIN)], "front", 170, 300, bounds=bounds))
        lab.append(name)
    rows.append(r)
    labels.append(lab)
    r, lab = [], []
    for name, ch in chars.items():
        T = quads_to_tris(ch.faces)
        r.append(render_meshes([(ch.rest, T, SKIN)], "side", 170, 300, bounds=bounds))
        lab.append(f"{name} (side)")
    rows.append(r)
    labels.append(lab)
    pb = [[-95, 0, -75], [95, 190, 75]]
    combos = [("tshirt", ["tshirt"]), ("hoodie over tshirt", ["tshirt", "hoodie"]), ("jeans", ["jeans"]),
              ("skirt", ["skirt"])]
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
                r.append(render_meshes(meshes, view, 150, 220, bounds=pb))
                lab.append(f"{title} t={k + 1} {POSE_NAMES[k]} {view}" if view == "front" else view)
        rows.append(r)
        labels.append(lab)
    sheet = contact_sheet(rows, labels)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp.png"
    save_png(sheet, tmp)
    os.replace(tmp, path)
