"""Tiny hand-built meshes for the geometry core's unit tests (no USD, no files)."""

from __future__ import annotations

import numpy as np

from refit_pipeline import Mesh


def body_sphere(n_lon: int = 24, n_lat: int = 12, radii=(1.0, 1.0, 1.0), center=(0, 0, 0)) -> Mesh:
    """Closed lat-long quad sphere (triangle fans at the poles), scaled to an ellipsoid.

    Returns a watertight genus-0 mesh of quads and triangles, outward-facing.
    """
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    th, ph = np.meshgrid(lat, lon, indexing="ij")
    ring = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1).reshape(-1, 3)
    pts = np.concatenate([[[0, 1, 0]], ring, [[0, -1, 0]]]) * np.asarray(radii) + np.asarray(center)
    top, bottom = 0, len(pts) - 1
    idx = 1 + np.arange(len(lat) * n_lon).reshape(len(lat), n_lon)
    faces, counts = [], []
    for j in range(n_lon):
        faces += [top, idx[0, (j + 1) % n_lon], idx[0, j]]
        counts.append(3)
    for i in range(len(lat) - 1):
        for j in range(n_lon):
            faces += [idx[i, j], idx[i, (j + 1) % n_lon], idx[i + 1, (j + 1) % n_lon], idx[i + 1, j]]
            counts.append(4)
    for j in range(n_lon):
        faces += [bottom, idx[-1, j], idx[-1, (j + 1) % n_lon]]
        counts.append(3)
    m = Mesh(pts, counts, faces, name="body")
    # make sure faces point outward
    if np.einsum("fa,fa->f", m.face_vector_areas(), _face_centers(m)).sum() < 0:
        m = Mesh(pts, counts, _flip(counts, faces), name="body")
    return m


def _face_centers(m: Mesh) -> np.ndarray:
    t = m.topology
    return np.add.reduceat(m.points[t.face_vertex_indices], t.face_offsets, axis=0) / t.face_vertex_counts[:, None]


def _flip(counts, faces):
    out, k = [], 0
    for c in counts:
        out += list(reversed(faces[k:k + c]))
        k += c
    return out


def band_garment(body_radius: float = 1.0, gap: float = 0.05, n_around: int = 40, n_down: int = 10,
                 y_range=(-0.45, 0.45), panels: int = 2, twist: float = 0.0, name: str = "band") -> Mesh:
    """A tube around a sphere's equator at ``gap`` above the surface, with its own tessellation.

    The tube is cut into ``panels`` UV panels around its circumference (seams duplicate the
    uv values, not the vertices), like a garment sewn from a front and a back.
    """
    ys = np.linspace(y_range[0], y_range[1], n_down)
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False) + 0.013  # avoid aligning with the body
    pts = []
    for y in ys:
        r_body = np.sqrt(max(body_radius ** 2 - y ** 2, 1e-6))
        s = (r_body + gap) / body_radius
        yy = y * s
        for a in ang + twist * y:
            pts.append([np.cos(a) * (r_body + gap), yy, np.sin(a) * (r_body + gap)])
    pts = np.asarray(pts)
    idx = np.arange(n_down * n_around).reshape(n_down, n_around)
    faces, uv, uvi = [], [], []
    per = n_around // panels
    for i in range(n_down - 1):
        for j in range(n_around):
            jn = (j + 1) % n_around
            faces += [idx[i, j], idx[i + 1, j], idx[i + 1, jn], idx[i, jn]]
            panel = min(j // per, panels - 1)
            for (ii, jj) in [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]:
                uv.append([panel * 2.0 + (jj - panel * per) / per, ii / (n_down - 1)])
                uvi.append(len(uv) - 1)
    return Mesh(pts, np.full(len(faces) // 4, 4), faces, uv=np.asarray(uv), uv_indices=np.asarray(uvi), name=name)


def fold_over_garment(body_radius: float = 1.0, gap: float = 0.04, fold_gap: float = 0.04, n_around: int = 36,
                      n_down: int = 8, n_fold: int = 4) -> Mesh:
    """A band whose bottom edge folds back up outside itself (a rolled cuff)."""
    ys = np.linspace(0.3, -0.3, n_down)
    back = np.linspace(-0.3, -0.3 + 0.25, n_fold + 1)[1:]
    rows = [(y, gap) for y in ys] + [(y, gap + fold_gap) for y in back]
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False) + 0.021
    pts = []
    for y, g in rows:
        r_body = np.sqrt(max(body_radius ** 2 - y ** 2, 1e-6))
        for a in ang:
            pts.append([np.cos(a) * (r_body + g), y * (r_body + g) / r_body, np.sin(a) * (r_body + g)])
    idx = np.arange(len(rows) * n_around).reshape(len(rows), n_around)
    faces = []
    for i in range(len(rows) - 1):
        for j in range(n_around):
            jn = (j + 1) % n_around
            faces += [idx[i, j], idx[i + 1, j], idx[i + 1, jn], idx[i, jn]]
    return Mesh(np.asarray(pts), np.full(len(faces) // 4, 4), faces, name="cuff")


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def flat_patch(xs, zs, y: float = 0.0, name: str = "patch") -> Mesh:
    """An open quad grid in the plane at height ``y`` over ``xs`` x ``zs``, normals +y."""
    xs, zs = np.asarray(xs, dtype=float), np.asarray(zs, dtype=float)
    pts = np.array([[x, y, z] for x in xs for z in zs])
    idx = np.arange(len(xs) * len(zs)).reshape(len(xs), len(zs))
    faces = []
    for i in range(len(xs) - 1):
        for j in range(len(zs) - 1):
            faces += [idx[i, j], idx[i, j + 1], idx[i + 1, j + 1], idx[i + 1, j]]
    m = Mesh(pts, [4] * (len(faces) // 4), faces, name=name)
    return m if m.vertex_normals()[:, 1].mean() > 0 else Mesh(pts, [4] * (len(faces) // 4), _flip(
        [4] * (len(faces) // 4), faces), name=name)
