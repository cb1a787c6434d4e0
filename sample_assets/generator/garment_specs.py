"""The sample garments (four dense, two low-poly): shapes, clip functions, panels (UV islands),
regions and tightness."""
from __future__ import annotations

import numpy as np

from garments import CATS, LevelSetGarment, polyline_coord, smoothstep
from geom import ClosestPoint, boundary_loops

UV_SCALE = 1.0 / 260.0  # centimetres of cloth -> UV units
ARMC = (CATS.index("arm"), CATS.index("hand"))


class Garment:
    """Plain container: rest points, faces, corner UVs, regions, tightness."""

    def __init__(self, name, prim, source, V, faces):
        self.name, self.prim, self.source = name, prim, source
        self.V = np.asarray(V, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.panel = None  # per-face panel name
        self.region = None  # per-face region name
        self.corner_uv = None  # (F, 4, 2) in cm
        self.face_tight = None
        self.layer_group, self.layer_index = None, 0
        self.color = (0.5, 0.5, 0.5)
        self.min_clearance = 0.3

    # ----------------------------------------------------------------- derived data
    def st(self):
        """Pack panels into UV space; returns (values (n,2), indices (4F,)) with islands = panels."""
        names = sorted(set(self.panel))
        uv = self.corner_uv.reshape(-1, 2).copy()
        pid = np.repeat(np.array([names.index(p) for p in self.panel]), 4)
        vid = self.faces.reshape(-1)
        # shelf packing, tallest panels first, rows about as wide as the layout is tall
        ext = {}
        for i, n in enumerate(names):
            m = pid == i
            lo, hi = uv[m].min(0), uv[m].max(0)
            ext[n] = (lo, (hi - lo) * UV_SCALE)
        area = sum(float(w * h) for _, (w, h) in ext.values())
        row_w = max(max(float(e[1][0]) for e in ext.values()), 1.15 * np.sqrt(area))
        offs = {}
        x = y = 0.0
        row_h = 0.0
        for n in sorted(names, key=lambda n: (-round(float(ext[n][1][1]), 6), n)):
            lo, (w, h) = ext[n]
            if x + w > row_w and x > 0:
                x, y = 0.0, y + row_h + 0.02
                row_h = 0.0
            offs[n] = (lo, np.array([x, y]))
            x += w + 0.02
            row_h = max(row_h, h)
        out = np.zeros_like(uv)
        for i, n in enumerate(names):
            m = pid == i
            lo, o = offs[n]
            out[m] = (uv[m] - lo) * UV_SCALE + o
        out *= 0.98 / max(float(out.max()), 1e-9)  # fill the unit square (uniform scale: no distortion)
        out += 0.01
        key = np.concatenate([pid[:, None], vid[:, None], np.round(out * 1e5).astype(np.int64)], 1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        vals = uniq[:, 2:].astype(np.float64) / 1e5
        return vals, inv.reshape(-1)

    def subsets(self):
        fams = {}
        for fam, lab in (("region", self.region), ("panel", self.panel)):
            d = {}
            for i, n in enumerate(lab):
                d.setdefault(n, []).append(i)
            fams[fam] = d
        return fams

    def tightness(self):
        n = len(self.V)
        acc = np.zeros(n)
        cnt = np.zeros(n)
        for k in range(self.faces.shape[1]):
            np.add.at(acc, self.faces[:, k], self.face_tight)
            np.add.at(cnt, self.faces[:, k], 1)
        return acc / np.maximum(cnt, 1)


def _arm_frame(a, b):
    d = (b - a) / np.linalg.norm(b - a)
    up = np.array([0.0, 1.0, 0.0]) - d[1] * d
    up /= np.linalg.norm(up)
    return d, up, np.cross(d, up)


def _cyl_uv(P, faces, origin, d, e1, e2, radius):
    """Cylindrical unwrap of face corners (seam where atan2 wraps, i.e. opposite e1)."""
    C = P[faces] - origin
    v = C @ d
    phi = np.arctan2(C @ e2, C @ e1)
    phic = np.arctan2((C.mean(1) @ e2), (C.mean(1) @ e1))
    dphi = (phi - phic[:, None] + np.pi) % (2 * np.pi) - np.pi
    u = (phic[:, None] + dphi) * radius
    return np.stack([u, v], -1)


# ======================================================================================= upper
def _upper_common(B, kind, h=1.0, signed=False):
    """Tshirt or hoodie; ``h``: surface-nets grid cell (cm), about the edge length of the mesh;
    ``signed``: signed distance field (see LevelSetGarment; the low-poly tshirt)."""
    j = B.joint
    hip = j("upperleg01.L")
    neck = j("neck01")
    armL = np.array([j("upperarm01.L"), j("lowerarm01.L"), j("wrist.L")])
    armR = armL * np.array([-1, 1, 1])
    arm_len = np.linalg.norm(armL[1] - armL[0]) + np.linalg.norm(armL[2] - armL[1])
    up_len = np.linalg.norm(armL[1] - armL[0])
    if kind == "tshirt":
        y_hem = hip[1] + 0.5
        s_end = 0.45 * up_len
        base, hem_add, sl_add = 1.3, 0.6, 0.6
    else:
        y_hem = hip[1] - 7.0
        s_end = arm_len - 4.5
        base, hem_add, sl_add = 3.2, 0.4, 0.6
    head_top = B.V[:, 1].max()

    def ease(P):
        e = np.full(len(P), base)
        e += hem_add * smoothstep(y_hem + 25, y_hem + 5, P[:, 1])
        for A_ in (armL, armR):
            s, r = polyline_coord(P, A_)
            e += sl_add * smoothstep(4, s_end, s) * (r < 16)
        if kind == "hoodie":
            e += 1.6 * smoothstep(neck[1] - 2, neck[1] + 10, P[:, 1])  # roomy hood
        return e

    def g_hem(P, cat):
        return P[:, 1] - y_hem

    def g_neck(P, cat):  # crew neck
        zc = neck[2] + 2.0
        ell = np.sqrt((P[:, 0] / 8.5) ** 2 + ((P[:, 2] - zc) / 7.5) ** 2)
        th = np.arctan2(P[:, 0], P[:, 2] - zc)
        ynl = neck[1] - 1.5 - 5.0 * (0.5 + 0.5 * np.cos(th))
        return np.maximum((ell - 1) * 8, ynl - P[:, 1])

    y_open = neck[1] - 9.0
    chin_y = neck[1] + 6.0

    def g_hood(P, cat):  # oval face opening of the hood, running down to a rounded V at the sternum
        top = head_top - 4.0
        yc, ay, ax = 0.5 * (top + y_open), 0.5 * (top - y_open), 8.5
        ell = np.sqrt((P[:, 0] / ax) ** 2 + ((P[:, 1] - yc) / ay) ** 2)
        return np.maximum((ell - 1.0) * 8.0, (neck[2] + 1.0) - P[:, 2])

    def g_sl(A_):
        def f(P, cat):
            s, r = polyline_coord(P, A_)
            return np.where(np.isin(cat, ARMC), s_end - s, 60.0)
        return f

    clips = [("hem", g_hem), ("sleeve_L", g_sl(armL)), ("sleeve_R", g_sl(armR))]
    if kind == "tshirt":
        clips.append(("neck", g_neck))
        cats = ["torso", "arm", "leg"]
        top = neck[1] + 6
    else:
        clips.append(("hood", g_hood))
        cats = ["torso", "arm", "head", "leg"]
        top = head_top + 12
    xr = (armL[0][0] + s_end * 0.95 + 12) if kind == "tshirt" else armL[2][0] + 12
    zr = 26 if kind == "tshirt" else armL[2][2] + 12
    bb = [[-xr, y_hem - 4, -32], [xr, top, zr]]
    G = LevelSetGarment(B, cats, ease, clips, bb, h=h, signed=signed)
    G.relax()
    G.cloth_smooth(iters=25)
    V, Q = G.V, G.Q
    cat = G.cat
    gv = G.g_all(V, cat)
    names = [n for n, _ in G.clip_fns]
    gface = gv[Q].min(1)  # (F, nclips)
    C = V[Q].mean(1)
    ccat = np.array([np.bincount(c, minlength=len(CATS)).argmax() for c in cat[Q]])
    F = len(Q)
    panel = np.empty(F, dtype=object)
    region = np.empty(F, dtype=object)
    tight = np.full(F, 0.5 if kind == "tshirt" else 0.35)
    corner_uv = np.zeros((F, 4, 2))
    z_seam = j("spine03")[2] + 2.0
    # sleeves: arm category faces beyond the armhole
    for side, A_ in (("L", armL), ("R", armR)):
        s, r = polyline_coord(C, A_)
        onside = C[:, 0] > 0 if side == "L" else C[:, 0] < 0
        sl = onside & (s > 1.5) & ((ccat == ARMC[0]) | (ccat == ARMC[1]) | (s > 6)) & (r < 20)
        panel[sl] = f"sleeve_{side}"
        d, e1, e2 = _arm_frame(A_[0], A_[1])
        corner_uv[sl] = _cyl_uv(V, Q[sl], A_[0], d, e1, e2, 6.0 if kind == "tshirt" else 8.0)
    rest = panel == None  # noqa: E711
    front = rest & (C[:, 2] > z_seam)
    panel[front] = "front"
    panel[rest & ~front] = "back"
    P4 = V[Q]
    corner_uv[front] = np.stack([P4[front][..., 0], P4[front][..., 1]], -1)
    back = rest & ~front
    corner_uv[back] = np.stack([-P4[back][..., 0], P4[back][..., 1]], -1)
    if kind == "hoodie":
        hood = rest & (C[:, 1] > neck[1] + 1.0) & ~((C[:, 2] > neck[2] + 4) & (C[:, 1] < chin_y - 2))
        for side, m in (("L", hood & (C[:, 0] >= 0)), ("R", hood & (C[:, 0] < 0))):
            panel[m] = f"hood_{side}"
            sgn = 1 if side == "L" else -1
            corner_uv[m] = np.stack([sgn * P4[m][..., 2], P4[m][..., 1]], -1)
    region[:] = panel
    ih = names.index("hem")
    band = 3.0 if kind == "tshirt" else 6.0
    hem = gface[:, ih] < band
    region[hem] = "hem"
    tight[hem] = 0.6 if kind == "tshirt" else 1.0
    for side in ("L", "R"):
        isl = names.index(f"sleeve_{side}")
        cuff = (gface[:, isl] < (2.5 if kind == "tshirt" else 6.0)) & (panel == f"sleeve_{side}")
        region[cuff] = f"cuff_{side}"
        tight[cuff] = 0.8 if kind == "tshirt" else 1.0
    if kind == "tshirt":
        col = gface[:, names.index("neck")] < 2.5
        region[col] = "collar"
        tight[col] = 1.0
    else:
        ho = np.char.startswith(panel.astype(str), "hood")
        region[ho] = "hood"
        tight[ho] = 0.3
        rim = gface[:, names.index("hood")] < 3.0
        region[rim & ~hem] = "hood_rim"
        tight[rim & ~hem] = 0.7
    g = Garment(kind, "Tshirt" if kind == "tshirt" else "Hoodie", B.ch.name, V, Q)
    g.panel, g.region, g.corner_uv, g.face_tight = panel, region, corner_uv, tight
    g.layer_group = "upper"
    g.layer_index = 0 if kind == "tshirt" else 1
    g.color = (0.92, 0.92, 0.88) if kind == "tshirt" else (0.75, 0.22, 0.2)
    g.min_clearance = 0.4 if kind == "tshirt" else 1.2
    g.max_stretch = 2.5
    return g


def build_tshirt(B):
    return _upper_common(B, "tshirt")


def build_hoodie(B):
    return _upper_common(B, "hoodie")


# ======================================================================================= low poly
# Coarse variants (game assets, character-creator proxies: a few hundred to a few thousand vertices)
# built exactly like their dense siblings (same ease, clip and region functions, panels, UVs and
# tightness; posed by the same pose_garment) on a coarser grid.
LOWPOLY_UPPER_H = 2.2  # tshirt_lowpoly: surface-nets cell (cm); the tshirt uses 1.0
LOWPOLY_SKIRT_GRID = (50, 2.9)  # skirt_lowpoly: columns around, row spacing (cm); the skirt: 160 x 0.9


def build_tshirt_lowpoly(B, h=LOWPOLY_UPPER_H):
    """The tshirt on an ``h`` cm grid (signed distance: the unsigned field's 2.6 cm thick shell is
    too thin for a 2 cm grid). 2.2 cm: under 4,000 triangles (Roblox's layered-clothing cap)."""
    g = _upper_common(B, "tshirt", h=h, signed=True)
    g.name, g.prim = "tshirt_lowpoly", "Tshirt_lowpoly"
    g.layer_group, g.layer_index = "lowpoly_upper", 0
    return g


def build_skirt_lowpoly(B, grid=LOWPOLY_SKIRT_GRID):
    """The skirt's shape meshed on ``grid`` = (columns, row spacing cm): 50 columns put vertex
    columns on the side seams (theta = +-90 degrees) so front and back get 25 columns each; 2.9 cm
    rows: edges about 0.015 x the body's bounding-box diagonal (the refit's relaxation length).
    Waistband and hem are one face row each (the skirt: 3 rows = 2.7 cm and 4 rows = 3.6 cm); the
    drape keeps the waistband's two vertex rows on the skinned waist (the skirt: three, 1.8 cm)."""
    n_theta, row_step = grid
    g = build_skirt(B, mesh=(n_theta, row_step), wb_rows=1, hem_rows=1, drape_top_rows=2)
    g.name, g.prim = "skirt_lowpoly", "Skirt_lowpoly"
    g.layer_group, g.layer_index = "lowpoly_skirt", 0
    return g


# ======================================================================================= jeans
def build_jeans(B, cuff_height=4.5, fold_radius=0.45):
    j = B.joint
    hip = j("upperleg01.L")
    knee = j("lowerleg01.L")
    ankle = j("foot.L")
    y_w0 = hip[1] + 6.0
    y_b = ankle[1] + 9.0
    ys = [y_b - 5, knee[1] - 10, knee[1] + 10, hip[1] - 8, hip[1], y_w0 + 3]
    es = [2.6, 1.9, 1.5, 1.2, 1.0, 0.75]

    def ease(P):
        return np.interp(P[:, 1], ys, es)

    def g_waist(P, cat):  # mid rise: a little lower at the front
        return (y_w0 - 0.12 * (P[:, 2] - hip[2])) - P[:, 1]

    def g_bottom(P, cat):
        return P[:, 1] - y_b

    bb = [[-40, y_b - 3, -30], [40, y_w0 + 6, 30]]
    G = LevelSetGarment(B, ["torso", "leg"], ease, [("waist", g_waist), ("bottom", g_bottom)], bb, h=1.0)
    G.relax()
    G.cloth_smooth(iters=15)
    V, Q = G.V.copy(), G.Q.copy()
    gv = G.g_all(V, G.cat)
    F0 = len(Q)
    C = V[Q].mean(1)
    gface = gv[Q].min(1)
    # leg axis z at each height (for the side seams)
    axis_y = [ankle[1], knee[1], hip[1]]
    axis_z = [ankle[2], knee[2], hip[2]]
    panel = np.empty(F0, dtype=object)
    side = np.where(C[:, 0] >= 0, "L", "R")
    zc = np.interp(C[:, 1], axis_y, axis_z)
    fb = np.where(C[:, 2] > zc, "front", "back")
    for i in range(F0):
        panel[i] = f"{fb[i]}_{side[i]}"
    P4 = V[Q]
    sgn = np.where(fb == "front", 1.0, -1.0)[:, None]
    corner_uv = np.stack([sgn * P4[..., 0], P4[..., 1]], -1)
    wb = gface[:, 0] < 4.0
    panel[wb] = "waistband"
    corner_uv[wb] = _cyl_uv(V, Q[wb], np.array([0.0, y_w0, hip[2]]), np.array([0.0, 1.0, 0.0]),
                            np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 18.0)[..., ::-1] * [1, -1]
    region = panel.copy()
    region[wb] = "waistband"
    # snug at the seat and hips, easier along the straight lower leg
    tight = np.interp(C[:, 1], [knee[1] - 10, hip[1] - 10, hip[1]], [0.45, 0.7, 0.85])
    tight[wb] = 1.0
    inner_cuff = gface[:, 1] < cuff_height + 0.5
    # ---- rolled cuffs: continue each leg opening down, turn outwards and go back up outside
    loops = [L for L in boundary_loops(Q)]
    loops.sort(key=lambda L: V[L, 1].mean())
    leg_loops = loops[:2]
    newV = [V]
    newQ, newUV, newPanel = [], [], []
    nv = len(V)
    up = np.array([0.0, 1.0, 0.0])
    for L in leg_loops:
        sd = "L" if V[L, 0].mean() > 0 else "R"
        p = V[L]
        cpt, _, _ = G.cp.query(p)
        nrm = p - cpt
        nrm[:, 1] = 0
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        rows = [np.asarray(L)]
        row_pts = []
        kt = 4
        for k in range(1, kt + 1):
            ph = np.pi * k / kt
            row_pts.append(p + nrm * fold_radius * (1 - np.cos(ph)) - up * fold_radius * np.sin(ph) * 1.2)
        nup = int(round(cuff_height))
        for m in range(1, nup + 1):
            q = p + nrm * 2 * fold_radius + up * (cuff_height * m / nup)
            # hold the outer sheet at (inner ease + 2 r) from the body: outside its own leg
            for _ in range(2):
                c2, _, _ = G.cp.query(q)
                dv = q - c2
                dn = np.linalg.norm(dv, axis=1, keepdims=True)
                q = c2 + dv / dn * (ease(q) + 2 * fold_radius + 0.05 * m)[:, None]
            row_pts.append(q)
        for rp in row_pts:
            ids = np.arange(nv, nv + len(L))
            newV.append(rp)
            nv += len(L)
            rows.append(ids)
        n = len(L)
        # arc-length u for UVs
        seg = np.linalg.norm(np.roll(p, -1, 0) - p, axis=1)
        ucum = np.concatenate([[0], np.cumsum(seg)])
        vrow = [0.0]
        for k in range(1, kt + 1):
            vrow.append(vrow[-1] + np.pi * fold_radius / kt)
        for m in range(1, nup + 1):
            vrow.append(vrow[-1] + cuff_height / nup)
        for r in range(len(rows) - 1):
            a, b = rows[r], rows[r + 1]
            for i in range(n):
                i2 = (i + 1) % n
                newQ.append([a[i2], a[i], b[i], b[i2]])
                newUV.append([[ucum[i + 1], vrow[r]], [ucum[i], vrow[r]], [ucum[i], vrow[r + 1]],
                              [ucum[i + 1], vrow[r + 1]]])
                newPanel.append(f"cuff_{sd}")
    V = np.concatenate(newV)
    Q = np.concatenate([Q, np.asarray(newQ)])
    corner_uv = np.concatenate([corner_uv, np.asarray(newUV)])
    panel = np.concatenate([panel, np.asarray(newPanel, dtype=object)])
    region = np.concatenate([region, np.asarray(newPanel, dtype=object)])
    region[:F0][inner_cuff] = np.where(C[inner_cuff, 0] >= 0, "cuff_L", "cuff_R")
    tight = np.concatenate([tight, np.full(len(newQ), 0.6)])
    tight[:F0][inner_cuff] = 0.6
    g = Garment("jeans", "Jeans", B.ch.name, V, Q)
    g.panel, g.region, g.corner_uv, g.face_tight = panel, region, corner_uv, tight
    g.color = (0.25, 0.36, 0.6)
    g.layer_group, g.layer_index = "lower", 0
    g.layer_gap = 0.4  # tops worn over the waistband keep at least this much outside
    g.min_clearance = 0.3
    g.max_stretch = 2.5
    g.n_fold_faces = len(newQ)
    return g


# ======================================================================================= skirt
def _outer_radius(V, T, center_y, center_xz, thetas, R0=90.0):
    """Distance from a vertical axis to the outermost body surface along horizontal rays."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, V[T].astype(np.float32))
    ny, nt = len(center_y), len(thetas)
    d = np.stack([np.sin(thetas), np.zeros(nt), np.cos(thetas)], 1)
    org = np.zeros((ny, nt, 3))
    org[..., 0] = center_xz[0] + R0 * d[None, :, 0]
    org[..., 1] = center_y[:, None]
    org[..., 2] = center_xz[1] + R0 * d[None, :, 2]
    dirs = np.broadcast_to(-d[None], (ny, nt, 3))
    res = scene.run(org.reshape(-1, 3).astype(np.float32), np.ascontiguousarray(dirs.reshape(-1, 3), dtype=np.float32),
                    output=1)
    tfar = np.asarray(res["tfar"]).reshape(ny, nt)
    hit = np.asarray(res["geomID"]).reshape(ny, nt) >= 0
    r = np.where(hit, R0 - tfar, 0.0)
    return r


def _resample_grid(r, ys, th, ys_new, th_new):
    """Values on a (rows at heights ys, decreasing) x (uniform angles th) grid at other heights and
    angles: linear in height, linear and periodic around."""
    r = np.stack([np.interp(th_new, th, row, period=2 * np.pi) for row in r])
    return np.stack([np.interp(-ys_new, -ys, col) for col in r.T], 1)


def _window_max(f, ys, th, ys_new, th_new, dy, dth):
    """Largest value of f (grid ys x th) within +-dy / +-dth (circular) of each new grid node."""
    out = np.empty((len(ys_new), len(th_new)))
    for a, y in enumerate(ys_new):
        rows = f[np.abs(ys - y) <= dy + 1e-9]
        for i, t in enumerate(th_new):
            d = np.abs((th - t + np.pi) % (2 * np.pi) - np.pi)
            out[a, i] = rows[:, d <= dth + 1e-9].max()
    return out


def build_skirt(B, n_theta=160, row_step=0.9, mesh=None, wb_rows=3, hem_rows=4, drape_top_rows=3):
    """A-line skirt draped from the hips. The shape is computed on ``n_theta`` columns x rows
    ``row_step`` cm apart; ``mesh=(columns, row_step)`` meshes that same shape on another grid (the
    low-poly skirt: radii interpolated, never closer to the body than the outermost body radius
    around each vertex). ``wb_rows`` / ``hem_rows``: face rows of the waistband / hem regions;
    ``drape_top_rows``: vertex rows the drape keeps on the skinned waist."""
    j = B.joint
    hip = j("upperleg01.L")
    knee = j("lowerleg01.L")
    y_top = hip[1] + 9.0
    y_hem = knee[1] + 6.0
    ny = int(round((y_top - y_hem) / row_step)) + 1
    ys = np.linspace(y_top, y_hem, ny)
    cxz = np.array([0.0, hip[2] + 1.0])
    th = -np.pi + (np.arange(n_theta) + 0.5) * 2 * np.pi / n_theta  # seam-free: theta=0 is front centre
    sel = np.isin(B.tcat, [CATS.index("torso"), CATS.index("leg")])
    rb = _outer_radius(B.V, B.T[sel], ys, cxz, th)
    # drape: the cloth hangs from the widest point above (hips, buttocks), never hugging inwards
    r = np.maximum.accumulate(rb, axis=0)
    depth = (y_top - ys) / (y_top - y_hem)
    ease = 0.9 + 0.8 * smoothstep(0.0, 0.25, depth)
    flare = 5.0 * depth ** 1.4
    r = r + ease[:, None] + flare[:, None]
    # smooth around (circular) and down
    k = np.array([1, 4, 6, 4, 1], float) / 16
    for _ in range(3):
        r = sum(k[i] * np.roll(r, i - 2, axis=1) for i in range(5))
    r[1:-1] = 0.25 * r[:-2] + 0.5 * r[1:-1] + 0.25 * r[2:]
    r = np.maximum(r, np.maximum.accumulate(rb, axis=0) + 0.9)
    if mesh is not None:
        n_m, step_m = mesh
        ny_m = int(round((y_top - y_hem) / step_m)) + 1
        ys_m = np.linspace(y_top, y_hem, ny_m)
        th_m = -np.pi + (np.arange(n_m) + 0.5) * 2 * np.pi / n_m
        floor = _window_max(np.maximum.accumulate(rb, axis=0) + 0.9, ys, th, ys_m, th_m,
                            0.5 * (ys_m[0] - ys_m[1]), np.pi / n_m)
        r = np.maximum(_resample_grid(r, ys, th, ys_m, th_m), floor)
        ys, th, ny, n_theta = ys_m, th_m, ny_m, n_m
        depth = (y_top - ys) / (y_top - y_hem)
    X = cxz[0] + r * np.sin(th)[None]
    Z = cxz[1] + r * np.cos(th)[None]
    Y = np.broadcast_to(ys[:, None], r.shape)
    # a gentle hem wave (godet-like folds) so it reads as cloth
    wave = 0.9 * depth[:, None] ** 2 * np.cos(8 * th)[None]
    X = X + wave * np.sin(th)[None]
    Z = Z + wave * np.cos(th)[None]
    V = np.stack([X, Y, Z], -1).reshape(-1, 3)
    idx = np.arange(ny * n_theta).reshape(ny, n_theta)
    Q = []
    for a in range(ny - 1):
        for i in range(n_theta):
            i2 = (i + 1) % n_theta
            Q.append([idx[a, i], idx[a + 1, i], idx[a + 1, i2], idx[a, i2]])
    Q = np.asarray(Q)
    F = len(Q)
    row = np.repeat(np.arange(ny - 1), n_theta)
    col = np.tile(np.arange(n_theta), ny - 1)
    thc = th[col] + np.pi / n_theta
    panel = np.where(np.abs(thc) < np.pi / 2, "front", "back").astype(object)
    panel[row < wb_rows] = "waistband"
    region = panel.copy()
    hem = row >= ny - 1 - hem_rows
    region[hem] = "hem"
    # UVs: arc length along each row (A-line panels come out as trapezoids)
    corner_uv = np.zeros((F, 4, 2))
    for c_, (da, di) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        ra = row + da
        ci = col + di  # unwrapped column (no modulo: the seam gets its own UV copy)
        # u measured from the panel centre line (front: theta=0, back: theta=pi)
        thu = th[0] + ci * 2 * np.pi / n_theta
        ref = np.where(panel == "back", np.where(thc > 0, np.pi, -np.pi), 0.0)
        ref = np.where(panel == "waistband", -np.pi, ref)
        rr = r[ra, ci % n_theta]
        corner_uv[:, c_, 0] = (thu - ref) * rr
        corner_uv[:, c_, 1] = ys[ra]
    tight = np.full(F, 0.5)
    tight[row < wb_rows] = 1.0
    tight[row >= wb_rows] = 0.5 - 0.3 * (row[row >= wb_rows] - wb_rows) / (ny - 1 - wb_rows)
    g = Garment("skirt", "Skirt", B.ch.name, V, Q)
    g.panel, g.region, g.corner_uv, g.face_tight = panel, region, corner_uv, tight
    g.color = (0.45, 0.3, 0.55)
    g.min_clearance = 0.4
    g.layer_group, g.layer_index = "skirt", 0
    g.skin_smooth = 6
    depth_v = (y_top - V[:, 1]) / (y_top - y_hem)

    def rig_weights(Bi, Wd, depth_v=depth_v, X=V[:, 0] - cxz[0], Zr=V[:, 2] - cxz[1]):
        """Classic skirt rig: the waist follows the body, the lower skirt is carried by the thighs,
        split left/right smoothly so the front and back centre lines never tear between the legs."""
        names = Bi.ch.skel.index
        fr = smoothstep(-4.0, 4.0, Zr)  # the front lies on the lap, the back hangs from the seat
        a = (fr * smoothstep(0.0, 0.22, depth_v) + (1 - fr) * smoothstep(0.2, 0.9, depth_v))[:, None]
        sL = smoothstep(-7.0, 7.0, X)
        W = np.zeros_like(Wd)
        b = 0.6 * smoothstep(0.75, 1.0, depth_v)  # the hem drapes over the knees
        W[:, names["upperleg01.L"]] = sL * (1 - b)
        W[:, names["upperleg01.R"]] = (1 - sL) * (1 - b)
        W[:, names["lowerleg01.L"]] = sL * b
        W[:, names["lowerleg01.R"]] = (1 - sL) * b
        return (1 - a) * Wd + a * W

    g.rig_weights = rig_weights
    g.grid_shape = (ny, n_theta)
    g.drape_top_rows = drape_top_rows
    g.post_pose = skirt_variants
    return g


def drape_skirt(g, P, body_pts, body_tris, top_rows=3, clearance=1.2, iters=8, stretch=1.03, release=None):
    """Drape the skirt on the posed body, row by row (a tiny position-based cloth solve).

    The waistband rows follow the skinned body. Each lower row starts one rest segment below the
    row above along its rest (hanging) direction, then alternates: keep the distance to the row
    above, keep the row's edges from stretching beyond ``stretch`` times their rest length (cloth
    spans the gap between the thighs instead of falling into it) and project out of the body by
    ``clearance``. ``release`` (ny, nt) bool: only these vertices are solved, the others keep their
    skinned positions (e.g. release below the knees only, so a seated skirt keeps lying on the
    thighs and falls from the knees)."""
    from geom import Inside

    ny, nt = g.grid_shape
    cp = ClosestPoint(body_pts, body_tris)
    inside = Inside(body_pts, body_tris)
    G = P.reshape(ny, nt, 3)
    R = g.V.reshape(ny, nt, 3)
    Q = G.copy()
    if release is None:
        release = np.ones((ny, nt), bool)
        release[:top_rows] = False
    for i in range(1, ny):
        free = release[i]
        if not free.any():
            continue
        fixed_q = G[i]
        dr = R[i] - R[i - 1]
        L = np.linalg.norm(dr, axis=1, keepdims=True)
        rest_e = np.linalg.norm(np.roll(R[i], -1, 0) - R[i], axis=1) * stretch
        q = np.where(free[:, None], Q[i - 1] + dr, fixed_q)
        for it in range(iters):
            # row edges: stretch limit (both ends move)
            for _ in range(4):
                e = np.roll(q, -1, 0) - q
                el = np.linalg.norm(e, axis=1)
                over = np.maximum(el - rest_e, 0.0) / np.maximum(el, 1e-9)
                corr = 0.5 * over[:, None] * e
                q = q + corr - np.roll(corr, 1, 0)
            # hang from the row above
            seg = q - Q[i - 1]
            q = Q[i - 1] + seg / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9) * L
            # stay outside the body
            c, _, _ = cp.query(q)
            v = q - c
            dist = np.linalg.norm(v, axis=1)
            ins = inside(q)
            n = v / np.maximum(dist, 1e-9)[:, None]
            n[ins] *= -1
            bad = ins | (dist < clearance)
            q[bad] = c[bad] + n[bad] * clearance
            q[~free] = fixed_q[~free]
        Q[i] = q
    k = np.array([1, 4, 6, 4, 1], float) / 16
    S = 0.5 * Q + 0.5 * sum(k[j] * np.roll(Q, j - 2, axis=1) for j in range(5))
    Q = np.where(release[..., None], S, Q)
    return Q.reshape(-1, 3)


def skirt_variants(g, P, body_pts, body_tris, pd, skel):
    """Candidate poses of the skirt: fully draped, and draped only past the knees."""
    ny, nt = g.grid_shape
    top = getattr(g, "drape_top_rows", 3)
    out = [drape_skirt(g, P, body_pts, body_tris, top_rows=top)]
    G = P.reshape(ny, nt, 3)
    rel = np.zeros((ny, nt), bool)
    for side, sgn in (("L", 1), ("R", -1)):
        hip = pd["t"][skel.index[f"upperleg01.{side}"]]
        knee = pd["t"][skel.index[f"lowerleg01.{side}"]]
        d = (knee - hip) / np.linalg.norm(knee - hip)
        past = ((G - knee) @ d) > -12.0
        mine = (G[..., 0] * sgn) >= 0
        rel |= past & mine
    # once released, the rest of the column is released too
    rel = np.maximum.accumulate(rel, axis=0)
    out.append(drape_skirt(g, P, body_pts, body_tris, release=rel))
    return out
