"""Edits that turn a clean sample body into one as studios ship them (tests of issue #17).

Each edit takes the source and target bodies (same connectivity) and returns both edited
the same way, so they still share connectivity. No USD here: meshes in, meshes out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from refit_pipeline import GarmentRefitter, Mesh, RefitOptions

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"


def tshirt_on_child(options: RefitOptions, uv: bool = True):
    """The sample t-shirt (frame 1) on adult_male and child, and its clean refit.

    Returns (source body, target body, garment, tightness, clean RefitResult); ``uv=False``
    drops the garment's UV panels.
    """
    from refit_pipeline.usd.mesh import load_mesh

    src = load_mesh(ASSETS / "characters" / "adult_male_baked.usdc", "/Character/Body", 1)[0]
    tgt = load_mesh(ASSETS / "characters" / "child_baked.usdc", "/Character/Body", 1)[0]
    g, w = load_mesh(ASSETS / "garments" / "tshirt.usdc", "/Garment/Tshirt", 1)
    if not uv:
        g = Mesh(g.points, g.face_vertex_counts, g.face_vertex_indices, name="tshirt")
    return src, tgt, g, w, GarmentRefitter(g, src, options, tightness=w).refit(tgt)


def _faces(m: Mesh) -> list[np.ndarray]:
    t = m.topology
    return np.split(t.face_vertex_indices, t.face_offsets[1:])


def _mesh(points, faces, name) -> Mesh:
    return Mesh(np.asarray(points, dtype=float), [len(f) for f in faces], np.concatenate(faces), name=name)


def head_faces(body: Mesh, up: int = 1, cut: float = 0.87) -> np.ndarray:
    """(f,) bool: faces whose lowest corner is above ``cut`` of the body's height (the head)."""
    h = body.points[:, up]
    lo, hi = h.min(), h.max()
    fmin = np.minimum.reduceat(h[body.face_vertex_indices], body.topology.face_offsets)
    return fmin >= lo + cut * (hi - lo)


def open_neck(src: Mesh, tgt: Mesh, mask: np.ndarray | None = None):
    """Remove the head's faces; their points stay in the points array, unused."""
    mask = head_faces(src) if mask is None else mask
    out = []
    for m in (src, tgt):
        faces = [f for f, drop in zip(_faces(m), mask) if not drop]
        out.append(_mesh(m.points, faces, m.name + "+open_neck"))
    return tuple(out)


def stray_points(src: Mesh, tgt: Mesh, count: int = 40, far: float = 0.0):
    """Append ``count`` points no face uses: at the body's centre, or ``far`` diagonals away."""
    out = []
    for m in (src, tgt):
        c = 0.5 * (m.points.min(0) + m.points.max(0)) + far * m.bbox_diagonal()
        extra = c + np.linspace(0, 1e-3, count)[:, None]
        out.append(Mesh(np.vstack([m.points, extra]), m.face_vertex_counts, m.face_vertex_indices,
                        name=m.name + "+stray"))
    return tuple(out)


def _cut(m: Mesh, mask: np.ndarray):
    """Faces where ``mask`` get their own copies of the points they share with the rest.

    Returns (new face list, the shared points' indices; copy k of them is point n + k).
    """
    faces = _faces(m)
    inside = np.unique(np.concatenate([f for f, c in zip(faces, mask) if c]))
    rest = np.unique(np.concatenate([f for f, c in zip(faces, mask) if not c]))
    shared = np.intersect1d(inside, rest)
    remap = np.arange(m.n_vertices)
    remap[shared] = m.n_vertices + np.arange(shared.size)
    return [remap[f] if c else f for f, c in zip(faces, mask)], shared


def split_head(src: Mesh, tgt: Mesh):
    """Two pieces: the head's faces get their own copies of the neck points (a seam, no gap)."""
    new_faces, shared = _cut(src, head_faces(src))
    return tuple(_mesh(np.vstack([m.points, m.points[shared]]), new_faces, m.name + "+pieces")
                 for m in (src, tgt))


def eyeballs(src: Mesh, tgt: Mesh, radius: float = 0.007):
    """Add two closed octahedra inside the head (``radius`` × the bbox diagonal): extra pieces."""
    oct_p = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    oct_f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    mask = head_faces(src)
    head_v = np.unique(np.concatenate([f for f, h in zip(_faces(src), mask) if h]))
    out = []
    for m in (src, tgt):
        centre, size = m.points[head_v].mean(0), m.bbox_diagonal()
        pts, faces = [m.points], list(_faces(m))
        base = m.n_vertices
        for dx in (-0.017, 0.017):
            pts.append(centre + np.array([dx * size, 0.0, 0.0]) + radius * size * oct_p)
            faces += [np.array(f) + base for f in oct_f]
            base += 6
        out.append(_mesh(np.vstack(pts), faces, m.name + "+eyeballs"))
    return tuple(out)


def fins(src: Mesh, tgt: Mesh, count: int = 60, depth: float = 0.01, seed: int = 0):
    """Non-manifold edges: ``count`` torso edges get a third face, a fin pointing into the body
    (``depth`` × the bbox diagonal deep)."""
    rng = np.random.default_rng(seed)
    e = src.topology.edges
    h = src.points[:, 1]
    mid = src.points[e].mean(1)[:, 1]
    lo, hi = h.min(), h.max()
    torso = np.flatnonzero((mid > lo + 0.55 * (hi - lo)) & (mid < lo + 0.75 * (hi - lo)))
    pick = e[rng.choice(torso, count, replace=False)]
    out = []
    for m in (src, tgt):
        n = m.vertex_normals()
        tip = m.points[pick].mean(1) - depth * m.bbox_diagonal() * n[pick].mean(1)
        faces = list(_faces(m)) + [np.array([a, b, m.n_vertices + k]) for k, (a, b) in enumerate(pick)]
        out.append(_mesh(np.vstack([m.points, tip]), faces, m.name + "+fins"))
    return tuple(out)


def mixed_polygons(src: Mesh, tgt: Mesh, seed: int = 0):
    """Triangles, quads and hexagons mixed: a third of the quads split, disjoint pairs merged."""
    rng = np.random.default_rng(seed)
    faces = [f.copy() for f in _faces(src)]
    where: dict[tuple[int, int], int] = {}
    for k, f in enumerate(faces):
        for a, b in zip(f, np.roll(f, -1)):
            where[(int(a), int(b))] = k
    used = np.zeros(len(faces), dtype=bool)
    out_faces = []
    for k in rng.permutation(len(faces)):
        if used[k]:
            continue
        f = faces[k]
        r = rng.random()
        if r < 0.33 and len(f) == 4:
            used[k] = True
            out_faces += [f[[0, 1, 2]], f[[0, 2, 3]]]
            continue
        if r < 0.66 and len(f) == 4:
            for i in range(4):  # merge with the quad across edge (f[i], f[i+1])
                a, b = int(f[i]), int(f[(i + 1) % 4])
                j = where.get((b, a))
                if j is None or used[j] or len(faces[j]) != 4:
                    continue
                g = faces[j]
                q1 = np.roll(f, -(i - 1))  # q1 = [x, a, b, y]
                gi = int(np.flatnonzero(g == b)[0])
                q2 = np.roll(g, -gi)  # q2 = [b, a, u, v]
                if q2[1] != a:
                    continue
                used[k] = used[j] = True
                out_faces.append(np.array([q1[0], q1[1], q2[2], q2[3], q1[2], q1[3]]))
                break
            if used[k]:
                continue
        used[k] = True
        out_faces.append(f)
    return tuple(_mesh(m.points, out_faces, m.name + "+mixed") for m in (src, tgt))


def slivers(src: Mesh, tgt: Mesh, count: int = 200, fraction: float = 0.999, seed: int = 0):
    """Sliver faces: ``count`` vertices moved ``fraction`` of the way onto a neighbour (1 = onto it)."""
    rng = np.random.default_rng(seed)
    e = src.topology.edges[rng.choice(len(src.topology.edges), count * 4, replace=False)]
    taken: set[int] = set()
    moves = []
    for a, b in e:
        if a in taken or b in taken:
            continue
        taken |= {int(a), int(b)}
        moves.append((a, b))
        if len(moves) == count:
            break
    a, b = np.array(moves).T
    out = []
    for m in (src, tgt):
        p = m.points.copy()
        p[a] = p[a] + fraction * (p[b] - p[a])
        out.append(Mesh(p, m.face_vertex_counts, m.face_vertex_indices, name=m.name + "+slivers"))
    return tuple(out)


EDITS = {
    "open_neck": open_neck,
    "stray_points": stray_points,
    "stray_points_far": lambda s, t: stray_points(s, t, far=5.0),
    "split_head": split_head,
    "eyeballs": eyeballs,
    "fins": fins,
    "mixed_polygons": mixed_polygons,
    "slivers": slivers,
    "collapsed_edges": lambda s, t: slivers(s, t, fraction=1.0),
}


def flipped_faces(src: Mesh, tgt: Mesh, fraction: float = 0.5, seed: int = 0):
    """Faces of inconsistent orientation: a random ``fraction`` of them wound backwards."""
    rng = np.random.default_rng(seed)
    flip = rng.random(src.n_faces) < fraction
    faces = [f[::-1].copy() if fl else f for f, fl in zip(_faces(src), flip)]
    return tuple(_mesh(m.points, faces, m.name + "+flipped") for m in (src, tgt))


EDITS["flipped_faces"] = flipped_faces


def garment_pieces(m: Mesh):
    """The garment cut in two along a line of edges: the faces right of the median x get their
    own copies of the points they share with the rest (two pieces, coincident seam points)."""
    cx = np.array([m.points[f, 0].mean() for f in _faces(m)])
    new, shared = _cut(m, cx > np.median(cx))
    return _mesh(np.vstack([m.points, m.points[shared]]), new, m.name + "+pieces"), shared


def garment_fins(m: Mesh, count: int = 40, seed: int = 0):
    """Non-manifold garment edges: ``count`` edges get a third, small face (a stray flap)."""
    rng = np.random.default_rng(seed)
    e = m.topology.edges[rng.choice(len(m.topology.edges), count, replace=False)]
    n = m.vertex_normals()
    length = np.linalg.norm(m.points[e[:, 0]] - m.points[e[:, 1]], axis=1)[:, None]
    tip = m.points[e].mean(1) + 0.2 * length * n[e].mean(1)
    faces = list(_faces(m)) + [np.array([a, b, m.n_vertices + k]) for k, (a, b) in enumerate(e)]
    return _mesh(np.vstack([m.points, tip]), faces, m.name + "+fins")


def garment_slivers(m: Mesh, count: int = 100, fraction: float = 0.999, seed: int = 0):
    """Sliver faces on a garment: ``count`` vertices moved ``fraction`` of the way onto a
    neighbour, UVs kept. Returns (mesh, the moved vertices)."""
    rng = np.random.default_rng(seed)
    e = m.topology.edges[rng.choice(len(m.topology.edges), count * 4, replace=False)]
    taken: set[int] = set()
    moves = []
    for a, b in e:
        if a not in taken and b not in taken:
            taken |= {int(a), int(b)}
            moves.append((a, b))
        if len(moves) == count:
            break
    a, b = np.array(moves).T
    p = m.points.copy()
    p[a] += fraction * (p[b] - p[a])
    return Mesh(p, m.face_vertex_counts, m.face_vertex_indices, m.uv, m.uv_indices, m.name + "+slivers"), a


def uv_defect(m: Mesh, kind: str, count: int = 100, seed: int = 0) -> Mesh:
    """A garment with UV defects of ``kind``, geometry untouched:

    - ``"flipped"``: one UV island mirrored (its faces wind backwards in UV space);
    - ``"overlapping"``: the second-largest island moved onto the largest;
    - ``"collapsed"``: ``count`` faces whose corners all sit on one UV point (zero UV area).
    """
    islands = m.uv_islands()
    corner_island = islands[m.topology.corner_face]
    sizes = np.bincount(islands)
    uv, uvi = m.uv.copy(), m.uv_indices.copy()
    if kind in ("flipped", "overlapping"):
        big, second = np.argsort(sizes)[::-1][:2]
        idx = np.unique(uvi[corner_island == second])
        if kind == "flipped":
            uv[idx, 0] = 2 * uv[idx, 0].mean() - uv[idx, 0]
        else:
            target = np.unique(uvi[corner_island == big])
            uv[idx] += uv[target].mean(0) - uv[idx].mean(0)
    elif kind == "collapsed":
        faces = np.sort(np.random.default_rng(seed).choice(m.n_faces, count, replace=False))
        corners = np.flatnonzero(np.isin(m.topology.corner_face, faces))
        # new uv entries so neighbouring faces keep theirs
        uvi[corners] = uv.shape[0] + np.searchsorted(faces, m.topology.corner_face[corners])
        uv = np.vstack([uv, uv[m.uv_indices[m.topology.face_offsets[faces]]]])
    else:
        raise ValueError(kind)
    return Mesh(m.points, m.face_vertex_counts, m.face_vertex_indices, uv, uvi, m.name + f"+uv_{kind}")
