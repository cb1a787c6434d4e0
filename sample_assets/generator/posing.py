"""Pose garments on their source body: weight transfer, LBS, penetration and layer resolution, checks."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from garments import dense_body_weights, smoothstep, weights_from_body
from geom import ClosestPoint, Inside, adjacency, quads_to_tris, vertex_normals


def garment_tris(g):
    return quads_to_tris(g.faces)


def _body_frame(ch, pd):
    V = pd["points"]
    T = quads_to_tris(ch.faces)
    return V, T, ClosestPoint(V, T), Inside(V, T), vertex_normals(V, ch.faces)


def limit_stretch(P, rest, faces, max_ratio=2.0, iters=20):
    """Jacobi position-based pass: edges longer than ``max_ratio`` x their rest length are pulled
    back towards it (both ends move), spreading LBS over-stretch (armpit webs) over the cloth."""
    k = faces.shape[1]
    e = np.unique(np.sort(np.concatenate([faces[:, [i, (i + 1) % k]] for i in range(k)]), 1), axis=0)
    L0 = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1) * max_ratio
    P = P.copy()
    for _ in range(iters):
        d = P[e[:, 1]] - P[e[:, 0]]
        L = np.linalg.norm(d, axis=1)
        over = L > L0
        if not over.any():
            break
        corr = np.zeros_like(P)
        cnt = np.zeros(len(P))
        c = (0.5 * (L[over] - L0[over]) / L[over])[:, None] * d[over]
        np.add.at(corr, e[over, 0], c)
        np.add.at(corr, e[over, 1], -c)
        np.add.at(cnt, e[over, 0], 1)
        np.add.at(cnt, e[over, 1], 1)
        m = cnt > 0
        P[m] += corr[m] / cnt[m, None]
    return P


def push_out_of_body(P, body, clearance, A, iters=10):
    """Move garment points that are inside the body, or closer than ``clearance``, out along the
    body normal; smooth the correction into the neighbourhood so no spikes appear."""
    Vb, Tb, cp, inside, Nb = body
    deg = np.asarray(A.sum(1)).ravel()
    M = sp.diags(1.0 / np.maximum(deg, 1)) @ A
    P = P.copy()
    for it in range(iters + 1):
        c, f, b = cp.query(P)
        n = np.einsum("nk,nkd->nd", b, Nb[Tb[f]])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        ins = inside(P)
        s = ((P - c) * n).sum(1)
        s = np.where(ins, -np.abs(np.linalg.norm(P - c, axis=1)), s)
        bad = s < clearance
        if not bad.any():
            break
        target = c + n * clearance
        D = np.zeros_like(P)
        D[bad] = target[bad] - P[bad]
        if it < iters:
            # spread the correction (keeps cloth smooth), then apply
            for _ in range(3):
                D2 = M @ D
                keep = np.linalg.norm(D2, axis=1) > np.linalg.norm(D, axis=1)
                D[keep] = D2[keep]
        P = P + D
    return P


def push_outside_layer(P, inner_pts, inner_faces, gap, A, iters=8, reach=5.0, mask=None):
    """Keep an outer layer at least ``gap`` outside an inner layer (along the inner layer's normals).
    Only where the outer layer lies over the inner layer's interior (not beyond its hems)."""
    T = quads_to_tris(inner_faces)
    from geom import boundary_edges
    onb = np.zeros(len(inner_pts), bool)
    onb[boundary_edges(inner_faces).reshape(-1)] = True
    tri_b = onb[T].any(1)
    cp = ClosestPoint(inner_pts, T)
    Ni = vertex_normals(inner_pts, inner_faces)
    deg = np.asarray(A.sum(1)).ravel()
    M = sp.diags(1.0 / np.maximum(deg, 1)) @ A
    P = P.copy()
    for it in range(iters + 1):
        c, f, b = cp.query(P)
        n = np.einsum("nk,nkd->nd", b, Ni[T[f]])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        s = ((P - c) * n).sum(1)
        dist = np.linalg.norm(P - c, axis=1)
        # over the inner layer's interior: signed offset along its normal; at its hems (boundary
        # triangles) only points that are really close, or under it, count
        tb = tri_b[f]
        bad = np.where(tb, (dist < gap) | ((s < 0) & (dist < 1.6)), (s < gap) & (dist < reach))
        if mask is not None:
            bad &= mask
        if not bad.any():
            break
        D = np.zeros_like(P)
        D[bad] = ((gap - s[bad]) + 0.05)[:, None] * n[bad]
        if it < iters:
            for _ in range(3):
                D2 = M @ D
                keep = np.linalg.norm(D2, axis=1) > np.linalg.norm(D, axis=1)
                D[keep] = D2[keep]
        P = P + D
    return P


def separate_inner_layer(P_inner, P_outer, outer_faces, gap, body=None, clearance=0.2):
    """Last touch for layers: inner-layer vertices closer than ``gap`` to the outer layer move
    directly away from it (they lie under it: the layers do not cross), by the missing distance,
    as long as they stay ``clearance`` outside the body."""
    cp = ClosestPoint(P_outer, quads_to_tris(outer_faces))
    c, _, _ = cp.query(P_inner)
    v = P_inner - c
    d = np.linalg.norm(v, axis=1)
    bad = d < gap
    P = P_inner.copy()
    if not bad.any():
        return P
    P[bad] += v[bad] / np.maximum(d[bad], 1e-9)[:, None] * (gap - d[bad])[:, None]
    if body is not None:
        Vb, Tb, bcp, inside, Nb = body
        cb, _, _ = bcp.query(P[bad])
        ok = ~inside(P[bad]) & (np.linalg.norm(P[bad] - cb, axis=1) >= clearance)
        idx = np.nonzero(bad)[0]
        P[idx[~ok]] = P_inner[idx[~ok]]
    return P


def pose_garment(g, ch, B, smooth_iters=12, inner=None, weights_from=None):
    """List of posed points (one per character pose) for a garment authored on ``ch``.

    ``inner``: already posed garments (a list, innermost first) this one is worn over; after
    posing it is pushed to stay outside each of them. ``weights_from``: garments from which this
    one takes its skin weights where it is close to them, so both layers deform alike."""
    inner = [] if inner is None else (inner if isinstance(inner, (list, tuple)) else [inner])
    A = adjacency(g.faces, len(g.V))
    Wd, _ = dense_body_weights(B, g.V)
    if getattr(g, "rig_weights", None) is not None:
        Wd = g.rig_weights(B, Wd)
    if weights_from:
        best = np.full(len(g.V), np.inf)
        Wi_best = np.zeros_like(Wd)
        for lay in weights_from:
            T = quads_to_tris(lay.faces)
            cp = ClosestPoint(lay.V, T)
            c, f, b = cp.query(g.V)
            dist = np.linalg.norm(g.V - c, axis=1)
            Wi = np.einsum("nk,nkj->nj", b, lay.dense_w[T[f]])
            closer = dist < best
            Wi_best[closer] = Wi[closer]
            best[closer] = dist[closer]
        alpha = smoothstep(5.0, 3.0, best)[:, None]
        Wd = alpha * Wi_best + (1 - alpha) * Wd
    jidx, jw, dense = weights_from_body(B, g.V, smooth_adj=A, smooth_iters=getattr(g, "skin_smooth", smooth_iters),
                                        dense=Wd)
    g.jidx, g.jw, g.dense_w = jidx, jw, dense
    # a layer only answers for the part of this garment that is not over a later (outer) inner layer
    masks = []
    for i, lay in enumerate(inner):
        m = np.ones(len(g.V), bool)
        for later in inner[i + 1:]:
            c, _, _ = ClosestPoint(later.V, quads_to_tris(later.faces)).query(g.V)
            m &= np.linalg.norm(g.V - c, axis=1) > 3.0
        masks.append(m)
    out = []
    for k, pd in enumerate(ch.pose_data()):
        P = ch.skel.skin(g.V, jidx, jw, pd["A"], pd["t"])
        body = _body_frame(ch, pd)
        if k > 0 and getattr(g, "max_stretch", None):
            P = limit_stretch(P, g.V, g.faces, g.max_stretch)
        if getattr(g, "post_pose", None) is not None and k > 0:
            # draped variants (first preferred) vs the plain skinned shape: keep the first one the
            # body pierces least
            cands = list(g.post_pose(g, P, body[0], body[1], pd, ch.skel)) + [P]
            cnt = [count_crossings(push_out_of_body(c, body, g.min_clearance, A), g.faces, body[0], ch.faces)
                   for c in cands]
            best = int(np.argmin(cnt))
            g.drape_log = getattr(g, "drape_log", []) + [(k + 1, cnt, best)]
            P = cands[best]
        P = push_out_of_body(P, body, g.min_clearance, A)
        for lay, m in zip(inner, masks):
            P = push_outside_layer(P, lay.posed[k], lay.faces, getattr(lay, "layer_gap", 0.8), A, mask=m)
        out.append(P)
    g.posed = out
    return out


# ------------------------------------------------------------------------------------- checks
def percent_inside(P, ch_points, body_faces):
    T = quads_to_tris(body_faces)
    return 100.0 * Inside(ch_points, T)(P).mean()


def layer_gap(inner_P, outer_P, outer_faces):
    """Smallest distance from the inner layer's vertices to the outer layer's surface."""
    cp = ClosestPoint(outer_P, quads_to_tris(outer_faces))
    c, _, _ = cp.query(inner_P)
    return float(np.linalg.norm(inner_P - c, axis=1).min())


def count_crossings(P1, F1, P2, F2):
    """Number of edges of mesh 1 that pierce a triangle of mesh 2 (and vice versa)."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    total = 0
    for Pa, Fa, Pb, Fb in ((P1, F1, P2, F2), (P2, F2, P1, F1)):
        scene = rtcs.EmbreeScene()
        TriangleMesh(scene, Pb[quads_to_tris(Fb)].astype(np.float32))
        k = Fa.shape[1]
        e = np.concatenate([Fa[:, [i, (i + 1) % k]] for i in range(k)])
        e = np.unique(np.sort(e, 1), axis=0)
        o = Pa[e[:, 0]]
        d = Pa[e[:, 1]] - o
        L = np.linalg.norm(d, axis=1)
        ok = L > 1e-6
        o, d, L = o[ok], d[ok], L[ok]
        res = scene.run(o.astype(np.float32), (d / L[:, None]).astype(np.float32), output=1)
        tfar = np.asarray(res["tfar"])
        hit = (np.asarray(res["geomID"]) >= 0) & (tfar < L)
        total += int(hit.sum())
    return total


def resolve_outfit(lower, tops, ch, gap=0.5, log=None):
    """Keep tops (innermost first, e.g. [tshirt, hoodie]) outside a lower garment (jeans) where they
    overlap at the waist, pose by pose; a pose is changed only if the result has fewer tops/lower
    edge crossings, no new crossing between the tops and stays within 0.5 % inside the body."""
    from geom import adjacency as _adj

    A = {id(g): _adj(g.faces, len(g.V)) for g in tops}
    # rest-space masks: the part of each top near the lower garment and not over an inner top
    cpl = ClosestPoint(lower.V, quads_to_tris(lower.faces))
    masks = []
    for i, g in enumerate(tops):
        c, _, _ = cpl.query(g.V)
        m = np.linalg.norm(g.V - c, axis=1) < 6.0
        for inner in tops[:i]:
            ci, _, _ = ClosestPoint(inner.V, quads_to_tris(inner.faces)).query(g.V)
            m &= np.linalg.norm(g.V - ci, axis=1) > 3.0
        masks.append(m)
    for k, pd in enumerate(ch.pose_data()):
        before = [count_crossings(lower.posed[k], lower.faces, g.posed[k], g.faces) for g in tops]
        if sum(before) == 0:
            continue
        body = _body_frame(ch, pd)
        new = []
        for i, g in enumerate(tops):
            P = push_outside_layer(g.posed[k], lower.posed[k], lower.faces, gap, A[id(g)], mask=masks[i])
            P = push_out_of_body(P, body, g.min_clearance, A[id(g)])
            for inner, Pin in zip(tops[:i], new):
                P = push_outside_layer(P, Pin, inner.faces, getattr(inner, "layer_gap", 1.0), A[id(g)])
            new.append(P)
        for i in range(len(tops) - 1):
            new[i] = separate_inner_layer(new[i], new[i + 1], tops[i + 1].faces, 0.6, body=body)
        after = [count_crossings(lower.posed[k], lower.faces, P, g.faces) for g, P in zip(tops, new)]
        tops_cross = sum(count_crossings(new[i], tops[i].faces, new[i + 1], tops[i + 1].faces)
                         for i in range(len(tops) - 1))
        ins = [percent_inside(P, pd["points"], ch.faces) for P in new]
        ok = sum(after) < sum(before) and tops_cross == 0 and max(ins) <= 0.4
        if log:
            log(f"  outfit t={k + 1}: crossings {before} -> {after}, tops crossing {tops_cross}, "
                f"inside {[round(float(x), 3) for x in ins]} -> {'kept' if ok else 'rejected'}")
        if ok:
            for g, P in zip(tops, new):
                g.posed[k] = P
