"""Garments with their own topology, built on the source body.

Method (ours): a garment is a level set ``dist(x, body part) = ease(x)`` of the distance to a subset
of the rest body, meshed as quads by surface nets on a 1 cm grid, clipped by smooth region
functions (hem, neckline, sleeve ends, waist, ankles), boundary-snapped to those functions and
relaxed on the level set. Jeans get a real rolled cuff (a band that turns at the hem and goes back
up outside the leg); the skirt is a parametric A-line tube draped from the hips. UV islands are
sewing panels; GeomSubsets mark regions. Posing skins the garment with weights transferred from
the body, then resolves body penetration and layer order.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from geom import (ClosestPoint, Inside, adjacency, boundary_edges, boundary_loops, compact,
                  face_components, nonmanifold_vertices, quads_to_tris, surface_nets)

HAND = ("wrist", "finger", "metacarpal")
ARM = ("shoulder01", "upperarm", "lowerarm")
LEG = ("upperleg", "lowerleg", "foot", "toe")
HEAD = ("head", "jaw", "eye", "tongue", "oris", "levator", "special", "orbicularis", "temporalis",
        "oculi", "risorius")
CATS = ["torso", "arm", "hand", "leg", "head"]


def bone_category(name):
    for pre, cat in ((HAND, "hand"), (ARM, "arm"), (LEG, "leg"), (HEAD, "head")):
        if name.startswith(pre):
            return cat
    return "torso"


def smoothstep(a, b, x):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


class BodyInfo:
    """Rest body of a character with part categories, normals and query structures."""

    def __init__(self, ch):
        self.ch = ch
        self.V = ch.rest
        self.Q = ch.faces
        self.T = quads_to_tris(self.Q)
        J = len(ch.skel.names)
        cat_of_joint = np.array([CATS.index(bone_category(n)) for n in ch.skel.names])
        acc = np.zeros((len(self.V), len(CATS)))
        for k in range(ch.jidx.shape[1]):
            np.add.at(acc, (np.arange(len(self.V)), cat_of_joint[ch.jidx[:, k]]), ch.jw[:, k])
        self.vcat = acc.argmax(1)
        # per-triangle category = category of its first quad vertex majority
        self.tcat = np.array([np.bincount(self.vcat[t], minlength=len(CATS)).argmax() for t in self.T])
        self.cp_all = ClosestPoint(self.V, self.T)
        self.inside = Inside(self.V, self.T)
        self.J = J

    def joint(self, name):
        return self.ch.skel.heads[self.ch.skel.index[name]]

    def submesh_cp(self, cats):
        sel = np.isin(self.tcat, [CATS.index(c) for c in cats])
        return ClosestPoint(self.V, self.T[sel]), np.nonzero(sel)[0]


def seg_coord(P, a, b):
    """Arc-length coordinate of P projected on segment a->b (unclamped) and distance to the line."""
    d = b - a
    L = np.linalg.norm(d)
    d = d / L
    s = (P - a) @ d
    r = np.linalg.norm((P - a) - s[:, None] * d, axis=1)
    return s, r, L


def polyline_coord(P, pts):
    """Arc length along a polyline (clamped projection on its closest segment)."""
    best_s = np.zeros(len(P))
    best_r = np.full(len(P), np.inf)
    acc = 0.0
    for i in range(len(pts) - 1):
        s, r, L = seg_coord(P, pts[i], pts[i + 1])
        sc = np.clip(s, 0, L) if i < len(pts) - 2 else np.maximum(s, 0)
        if i == 0:
            sc = np.minimum(s, L)
        d = np.linalg.norm(P - (pts[i] + np.outer(sc, (pts[i + 1] - pts[i]) / L)), axis=1)
        better = d < best_r
        best_r[better] = d[better]
        best_s[better] = acc + sc[better]
        acc += L
    return best_s, best_r


class LevelSetGarment:
    """Quad garment from a clipped offset surface of (part of) the body."""

    def __init__(self, body: BodyInfo, cats, ease_fn, clip_fns, bbox, h=1.0, signed=False):
        """``h``: grid cell (cm). ``signed``: negative distance inside the body, so the zero set is the
        outer offset only; needed once ``h`` nears the 2 x ease thickness of the unsigned field's
        shell (a coarse grid misses the shell and the cloth gets holes)."""
        self.body = body
        self.cp, self.tri_ids = body.submesh_cp(cats)
        self.ease_fn = ease_fn
        self.clip_fns = clip_fns  # list of (name, fn(P, cat) -> g), keep g > 0
        lo, hi = np.asarray(bbox[0], float), np.asarray(bbox[1], float)
        n = np.ceil((hi - lo) / h).astype(int) + 1
        axes = [lo[i] + h * np.arange(n[i]) for i in range(3)]
        G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        c, _, _ = self.cp.query(G)
        d = np.linalg.norm(G - c, axis=1)
        if signed:
            d = np.where(body.inside(G), -d, d)
        f = (d - ease_fn(G)).reshape(n)
        V, Q = surface_nets(f, lo, h)
        V = self.project(V)
        self.V, self.Q = V, Q
        self._clip()

    # ---------------------------------------------------------------- level set projection
    def project(self, V, iters=2):
        for _ in range(iters):
            c, _, _ = self.cp.query(V)
            dvec = V - c
            dn = np.linalg.norm(dvec, axis=1, keepdims=True)
            V = c + dvec / np.maximum(dn, 1e-9) * self.ease_fn(V)[:, None]
        return V

    def categories(self, V):
        _, f, _ = self.body.cp_all.query(V)
        return self.body.tcat[f]

    def g_all(self, V, cat=None):
        if cat is None:
            cat = self.categories(V)
        return np.stack([fn(V, cat) for _, fn in self.clip_fns], 1)

    # ---------------------------------------------------------------- clipping
    def _clip(self):
        V, Q = self.V, self.Q
        g = self.g_all(V).min(1)
        ins = self.body.inside(V)  # inner offset shells connect to the outer one at cut edges
        keep = (g[Q] > 0).all(1) & ~ins[Q].any(1)
        V, Q, _ = compact(V, Q, keep)
        for _ in range(6):
            lab = face_components(Q, len(V))
            big = np.bincount(lab).argmax()
            keep = lab == big
            nm = nonmanifold_vertices(Q[keep], len(V))
            if len(nm):
                keep &= ~np.isin(Q, nm).any(1)
            # drop faces with 3 boundary edges-ish (dangling) : faces whose all vertices are boundary
            V, Q, _ = compact(V, Q, keep)
            be = boundary_edges(Q)
            bv = np.zeros(len(V), bool)
            bv[be.reshape(-1)] = True
            dangling = bv[Q].all(1)
            if not dangling.any() and not len(nonmanifold_vertices(Q, len(V))):
                lab = face_components(Q, len(V))
                if lab.max() == 0:
                    break
                continue
            V, Q, _ = compact(V, Q, ~dangling)
        self.V, self.Q = V, Q

    # ---------------------------------------------------------------- relaxation
    def relax(self, iters=16, boundary_iters=6):
        V, Q = self.V.copy(), self.Q
        n = len(V)
        A = adjacency(Q, n)
        deg = np.asarray(A.sum(1)).ravel()
        loops = boundary_loops(Q)
        bmask = np.zeros(n, bool)
        for L in loops:
            bmask[L] = True
        self.cat = self.categories(V)
        cat = self.cat
        for it in range(iters):
            # interior: tangential-ish Laplacian then projection
            lap = (A @ V) / deg[:, None] - V
            V[~bmask] += 0.6 * lap[~bmask]
            if it < boundary_iters * 2:
                V = self._snap_boundary(V, loops, cat)
            V = self.project(V, iters=1)
        self.V = V
        self.loops = loops
        self.bmask = bmask
        return self

    def cloth_smooth(self, iters=25, min_frac=0.6, lam=0.5):
        """Let the cloth bridge the body's small concavities (spine groove, abs, collarbones): plain
        Laplacian smoothing of the interior, never closer to the body than ``min_frac`` of the ease
        and never inside it. Boundaries stay where they were snapped."""
        V = self.V.copy()
        n = len(V)
        A = adjacency(self.Q, n)
        deg = np.asarray(A.sum(1)).ravel()
        inner = ~self.bmask
        for _ in range(iters):
            lap = (A @ V) / deg[:, None] - V
            V[inner] += lam * lap[inner]
            c, _, _ = self.cp.query(V)
            dvec = V - c
            d = np.linalg.norm(dvec, axis=1)
            dmin = min_frac * self.ease_fn(V)
            ins = self.body.inside(V)
            nrm = dvec / np.maximum(d, 1e-9)[:, None]
            nrm[ins] *= -1
            bad = (d < dmin) | ins
            V[bad] = c[bad] + nrm[bad] * dmin[bad, None]
        self.V = V
        return self

    def _snap_boundary(self, V, loops, cat):
        eps = 0.05
        for L in loops:
            P = V[L]
            c = cat[L]
            for _ in range(3):
                G = self.g_all(P, c)
                k = G.argmin(1)
                g = G[np.arange(len(P)), k]
                grad = np.zeros_like(P)
                for ax in range(3):
                    d = np.zeros(3)
                    d[ax] = eps
                    gp = self.g_all(P + d, c)[np.arange(len(P)), k]
                    gm = self.g_all(P - d, c)[np.arange(len(P)), k]
                    grad[:, ax] = (gp - gm) / (2 * eps)
                # tangent plane of the level set: normal from the closest body point
                cpt, _, _ = self.cp.query(P)
                nrm = P - cpt
                nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
                gt = grad - (grad * nrm).sum(1, keepdims=True) * nrm
                step = -g[:, None] * gt / np.maximum((gt * gt).sum(1, keepdims=True), 1e-6)
                stepn = np.linalg.norm(step, axis=1, keepdims=True)
                step = step * np.minimum(1.0, 1.5 / np.maximum(stepn, 1e-9))
                P = P + step
                # 1D smoothing along the loop
                P = 0.5 * P + 0.25 * (np.roll(P, 1, 0) + np.roll(P, -1, 0))
            V[L] = P
        return V


def dense_body_weights(body: BodyInfo, P):
    """(N, J) joint weights at garment points: barycentric blend at the closest rest-body point."""
    ch = body.ch
    c, f, b = body.cp_all.query(P)
    tri = body.T[f]
    Wd = np.zeros((len(P), body.J))
    for k in range(3):
        vid = tri[:, k]
        for m in range(ch.jidx.shape[1]):
            np.add.at(Wd, (np.arange(len(P)), ch.jidx[vid, m]), b[:, k] * ch.jw[vid, m])
    return Wd, f


def weights_from_body(body: BodyInfo, P, smooth_adj=None, smooth_iters=0, K=8, dense=None):
    """Joint indices/weights for garment points from the closest rest-body point (barycentric blend),
    optionally smoothed over the garment; ``dense`` overrides the (N, J) starting weights."""
    if dense is None:
        Wd, _ = dense_body_weights(body, P)
    else:
        Wd = dense
    if smooth_adj is not None and smooth_iters:
        A = smooth_adj
        deg = np.asarray(A.sum(1)).ravel()
        Dinv = sp.diags(1.0 / np.maximum(deg, 1))
        M = Dinv @ A
        for _ in range(smooth_iters):
            Wd = 0.5 * Wd + 0.5 * (M @ Wd)
    order = np.argsort(-Wd, axis=1, kind="stable")[:, :K]
    w = np.take_along_axis(Wd, order, 1)
    w /= w.sum(1, keepdims=True)
    body_dense = Wd
    return order.astype(np.int32), w, body_dense
