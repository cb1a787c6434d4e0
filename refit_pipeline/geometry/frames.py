"""Body rotations, frame fields and parallel transport of displacements.

- :func:`vertex_rotations` gives, per body vertex, the rotation taking the source body's
  local surface (one-ring edges AND normal) to the target's: normal alignment plus the
  in-plane twist. The initial warp blends these per-vertex rotations with the binding's
  barycentric weights, so the rotation varies smoothly and does not jump between faces.
- :func:`direction_field` is a smooth unit tangent field (Knöppel et al. 2013 through
  adobe-lagrange's ``polyddg``, the polygon-mesh operators of de Goes, Butts and Desbrun
  2020). Together with vertex normals it gives a frame at every surface point.
- :func:`transport` moves a displacement from one surface point to another by the change
  of frame. A genus-0 body always has singular points of such a field, where the frame
  spins; wherever the frame change disagrees with the smallest rotation between the two
  normals by more than ``max_twist``, the smallest rotation is used instead.
"""

from __future__ import annotations

import logging

import numpy as np

from .binding import SurfacePoints
from .concurrency import lazy_import
from .mesh import Mesh
from .pose_cache import FIELDS_SIZE, PoseCache, pose_key
from .util import row_dots, row_lengths, unitize

__all__ = [
    "vertex_rotations",
    "blend_rotations",
    "apply_rotations",
    "rotations_to_quaternions",
    "quaternions_to_rotations",
    "direction_field",
    "frames_at",
    "interpolate_normals",
    "rotate_between",
    "rotation_between",
    "smooth_normals",
    "transport",
]

log = logging.getLogger(__name__)
_WARNED: set[str] = set()  # bodies whose field failed, logged once each


# rounds of neighbour sums of each body vertex's rotation fit (:func:`vertex_rotations`)
ROTATION_RINGS = 1
# _polar_rotation: fits whose determinant (at unit Frobenius norm; a rotation's is 3^(-3/2))
# is below POLAR_MIN_DET, or whose Newton step is still above POLAR_STEP, take the SVD
POLAR_MIN_DET = 1e-6
POLAR_STEP = 1e-12
POLAR_MAX_ITERATIONS = 30


def _svd_rotation(h: np.ndarray) -> np.ndarray:
    """(g,3,3) rotations R maximising tr(R H) by SVD (Kabsch), proper (det +1)."""
    u, _, vt = np.linalg.svd(h)
    v_ut = np.matmul(np.swapaxes(vt, 1, 2), np.swapaxes(u, 1, 2))  # V Uᵀ
    d = np.sign(np.linalg.det(v_ut))
    d[d == 0] = 1.0
    vt = vt.copy()
    vt[:, 2, :] *= d[:, None]
    return np.matmul(np.swapaxes(vt, 1, 2), np.swapaxes(u, 1, 2))


def _cofactors(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cofactor matrices and determinants of 3x3 matrices stored as (9,g) rows (row-major)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    c = np.stack([a4 * a8 - a5 * a7, a5 * a6 - a3 * a8, a3 * a7 - a4 * a6,
                  a7 * a2 - a8 * a1, a8 * a0 - a6 * a2, a6 * a1 - a7 * a0,
                  a1 * a5 - a2 * a4, a2 * a3 - a0 * a5, a0 * a4 - a1 * a3])
    return c, a0 * c[0] + a1 * c[1] + a2 * c[2]


def _polar_rotation(h: np.ndarray) -> np.ndarray:
    """(g,3,3) rotations R maximising tr(R H) (Kabsch), proper (det +1).

    R is the orthogonal factor of Hᵀ = R P. Where det H > 0 (every well-posed vertex fit)
    it is found by Newton's iteration X <- (ζX + (ζX)⁻ᵀ) / 2 with determinant scaling
    ζ = |det X|^(-1/3) (Higham 1986): a few elementwise passes instead of a batched SVD.
    Near-singular or reflected fits, and any not converged, take the SVD.
    """
    g = len(h)
    x = np.ascontiguousarray(np.swapaxes(h, 1, 2)).reshape(g, 9).T.copy()  # Hᵀ as (9,g) rows
    norm = np.sqrt(np.einsum("ij,ij->j", x, x))
    x /= np.where(norm > 0, norm, 1.0)
    _, det = _cofactors(x)
    newton = np.flatnonzero(det > POLAR_MIN_DET)
    xn, moved = x[:, newton], np.zeros(newton.size)
    for _ in range(POLAR_MAX_ITERATIONS):
        c, det = _cofactors(xn)
        z = np.cbrt(det)
        step = 0.5 * (xn / z + c * (z / det))
        moved = np.abs(step - xn).max(axis=0)
        xn = step
        if moved.max(initial=0.0) < POLAR_STEP:
            break
    out = np.empty((9, g))
    out[:, newton] = xn
    svd = np.ones(g, dtype=bool)
    svd[newton[moved < POLAR_STEP]] = False
    if svd.any():
        out[:, svd] = _svd_rotation(h[svd]).reshape(-1, 9).T
    return np.ascontiguousarray(out.T).reshape(g, 3, 3)


def vertex_rotations(source: Mesh, target: Mesh, rings: int = ROTATION_RINGS,
                     normals: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Per-vertex best rotation from the source body's one-ring to the target's.

    Each vertex's fit is summed with its neighbours' ``rings`` times, so a one-ring that
    folds over (body parts pressed into each other, a seated heavy body's thigh and belly)
    does not decide its rotation alone: fitted on its own it can turn by more than 90°
    where its neighbours turn by a few, and a garment bound there swings with it.

    Parameters
    ----------
    source, target : Mesh
        Bodies with the same connectivity.
    rings : int
        0: each vertex's own one-ring only.
    normals : ((n,3), (n,3)) float, optional
        The source's and the target's vertex normals, when already known.

    Returns
    -------
    (n,3,3) float
        Rotations R_v with R_v (x_j - x_v)_source ≈ (x_j - x_v)_target up to scale, and
        R_v n_source ≈ n_target.
    """
    i, j, sum_into_i = source.topology.adjacency_pairs
    es = source.points[j] - source.points[i]
    et = target.points[j] - target.points[i]
    # normalise edge lengths so a uniform scale change is no rotation and every edge counts alike
    unitize(es, 1e-300, out=es)
    unitize(et, 1e-300, out=et)
    n = source.n_vertices
    outer = (et[:, :, None] * es[:, None, :]).reshape(-1, 9)
    h = sum_into_i @ outer
    ns, nt = normals if normals is not None else (source.vertex_normals(), target.vertex_normals())
    valence = np.bincount(i, minlength=n).astype(float)
    # the normal weighs as much as all ring edges together: align normals first
    h += (nt[:, :, None] * ns[:, None, :] * valence[:, None, None]).reshape(-1, 9)
    adjacency = source.topology.vertex_adjacency
    for _ in range(rings):
        h = h + adjacency @ h
    return _polar_rotation(h.reshape(n, 3, 3).transpose(0, 2, 1))


def rotations_to_quaternions(r: np.ndarray) -> np.ndarray:
    """(g,3,3) rotations -> (g,4) unit quaternions (w, x, y, z), w >= 0 (Shepperd's method)."""
    g = r.shape[0]
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    diag = np.stack([tr, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1)
    k = np.argmax(diag, axis=1)
    q = np.empty((g, 4))
    for case in range(4):
        m = k == case
        if not m.any():
            continue
        rm = r[m]
        if case == 0:
            s = np.sqrt(1.0 + diag[m, 0]) * 2
            q[m] = np.stack([0.25 * s, (rm[:, 2, 1] - rm[:, 1, 2]) / s, (rm[:, 0, 2] - rm[:, 2, 0]) / s,
                             (rm[:, 1, 0] - rm[:, 0, 1]) / s], 1)
        elif case == 1:
            s = np.sqrt(1.0 + rm[:, 0, 0] - rm[:, 1, 1] - rm[:, 2, 2]) * 2
            q[m] = np.stack([(rm[:, 2, 1] - rm[:, 1, 2]) / s, 0.25 * s, (rm[:, 0, 1] + rm[:, 1, 0]) / s,
                             (rm[:, 0, 2] + rm[:, 2, 0]) / s], 1)
        elif case == 2:
            s = np.sqrt(1.0 + rm[:, 1, 1] - rm[:, 0, 0] - rm[:, 2, 2]) * 2
            q[m] = np.stack([(rm[:, 0, 2] - rm[:, 2, 0]) / s, (rm[:, 0, 1] + rm[:, 1, 0]) / s, 0.25 * s,
                             (rm[:, 1, 2] + rm[:, 2, 1]) / s], 1)
        else:
            s = np.sqrt(1.0 + rm[:, 2, 2] - rm[:, 0, 0] - rm[:, 1, 1]) * 2
            q[m] = np.stack([(rm[:, 1, 0] - rm[:, 0, 1]) / s, (rm[:, 0, 2] + rm[:, 2, 0]) / s,
                             (rm[:, 1, 2] + rm[:, 2, 1]) / s, 0.25 * s], 1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quaternions_to_rotations(q: np.ndarray) -> np.ndarray:
    """(g,4) quaternions (w, x, y, z), normalised here -> (g,3,3) rotations."""
    q = unitize(q, 1e-300)
    w, x, y, z = q.T
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def blend_rotations(rotations: np.ndarray, surface: SurfacePoints, mesh: Mesh,
                    quaternions: np.ndarray | None = None) -> np.ndarray:
    """Rotation at surface points: barycentric blend of the corners' vertex rotations.

    The blend is a normalised weighted sum of the corners' quaternions (signs aligned to
    the first corner), a smooth rotation that equals the vertex rotation at a vertex.

    Parameters
    ----------
    rotations : (n_body,3,3) float
    surface : SurfacePoints
    mesh : Mesh
        Body whose triangulation the surface points refer to.
    quaternions : (n_body,4) float, optional
        ``rotations`` as quaternions, if already computed.

    Returns
    -------
    (m,3,3) float
    """
    quat = rotations_to_quaternions(rotations) if quaternions is None else quaternions
    tri = mesh.triangles[surface.triangle]
    qc = quat[tri]  # (m,3,4)
    sign = np.where(np.sum(qc * qc[:, :1], axis=2) < 0, -1.0, 1.0)
    blend = np.sum(qc * (sign * surface.bary)[:, :, None], axis=1)
    return quaternions_to_rotations(blend)


def apply_rotations(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(m,3): rot[i] @ v[i] for (m,3,3) rotations and (m,3) vectors."""
    return np.matmul(rot, v[:, :, None])[:, :, 0]


_FIELDS = PoseCache(size=FIELDS_SIZE)  # one field per body pose (size: see .pose_cache)


def direction_field(body: Mesh) -> np.ndarray | None:
    """Globally smoothest unit tangent vector field on the body (one vector per vertex).

    Computed with adobe-lagrange (``polyddg.compute_smooth_direction_field``, nrosy=1) on
    the polygon mesh of the points that faces use (points no face uses, such as a removed
    head's, leave the operator singular and get a zero vector), and cached by the body's
    points and connectivity, so refitting many garments to the same body pose computes it
    once.

    Returns
    -------
    (n,3) float unit vectors tangent to the body, or None where the field cannot be
    computed on this body (its eigen solve fails, or gives non-finite vectors: degenerate
    or odd meshes); callers then transport by normals alone. Logged once per body.
    """
    key = pose_key(body)
    return _FIELDS.get((key,), lambda: _direction_field(body, key))


def _direction_field(body: Mesh, key: str) -> np.ndarray | None:
    try:
        lagrange = lazy_import("lagrange")  # imported on use
    except ImportError as exc:  # pragma: no cover - declared dependency
        raise ImportError("frame fields need adobe-lagrange (pip install adobe-lagrange)") from exc
    idx = body.face_vertex_indices
    used = np.unique(idx)
    compact = np.full(body.n_vertices, -1, dtype=np.int64)
    compact[used] = np.arange(used.size)
    field = np.zeros((body.n_vertices, 3))
    try:
        m = lagrange.SurfaceMesh()
        m.add_vertices(np.ascontiguousarray(body.points[used]))
        m.add_hybrid(body.face_vertex_counts.astype(np.uint32), compact[idx].astype(np.uint32))
        aid = lagrange.polyddg.compute_smooth_direction_field(m, nrosy=1)
        field[used] = np.array(m.attribute(m.get_attribute_name(aid)).data, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(field)):
            raise ValueError("non-finite field vectors")
    except (ValueError, RuntimeError) as exc:  # lagrange reports a failed solve as either
        if key not in _WARNED:
            _WARNED.add(key)
            log.warning("%s: no smooth direction field on this body (%s); displacements are transported "
                        "by normals alone", body.name or "body", str(exc).splitlines()[0] if str(exc) else
                        type(exc).__name__)
        return None
    n = body.vertex_normals()
    field -= row_dots(field, n)[:, None] * n
    nrm = np.linalg.norm(field, axis=1, keepdims=True)
    field = np.where(nrm > 1e-12, field / np.where(nrm > 0, nrm, 1), 0.0)
    return field



def interpolate_normals(surface: SurfacePoints, mesh: Mesh, normals: np.ndarray) -> np.ndarray:
    """(m,3) float unit normals at surface points: barycentric blend of vertex normals.

    Parameters
    ----------
    surface : SurfacePoints
    mesh : Mesh
    normals : (n_body,3) float
        Vertex normals of ``mesh``.
    """
    tri = mesh.triangles[surface.triangle]
    nrm = np.einsum("mkc,mk->mc", normals[tri], surface.bary)
    return nrm / np.maximum(row_lengths(nrm), 1e-300)[:, None]


def frames_at(surface: SurfacePoints, mesh: Mesh, normals: np.ndarray, field: np.ndarray):
    """Orthonormal frames [t, b, n] at surface points.

    Parameters
    ----------
    surface : SurfacePoints
    mesh : Mesh
    normals : (n_body,3) float
        Vertex normals of ``mesh``.
    field : (n_body,3) float
        Tangent direction field of ``mesh``.

    Returns
    -------
    frames : (m,3,3) float
        Columns are tangent, bitangent, normal.
    ok : (m,) bool
        False where the interpolated field vanishes (at or next to a singularity).
    """
    tri = mesh.triangles[surface.triangle]
    b = surface.bary
    nrm = interpolate_normals(surface, mesh, normals)
    tan = np.sum(field[tri] * b[:, :, None], axis=1)
    tan -= np.sum(tan * nrm, axis=1)[:, None] * nrm
    length = np.linalg.norm(tan, axis=1)
    # vertex vectors that cancel (|mean| < 0.5) mean the field turns fast here
    ok = length > 0.5
    tan = tan / np.maximum(length, 1e-300)[:, None]
    bit = np.cross(nrm, tan)
    return np.stack([tan, bit, nrm], axis=2), ok


def smooth_normals(body: Mesh, rounds: int = 4, normals: np.ndarray | None = None,
                   areas: np.ndarray | None = None) -> np.ndarray:
    """(n,3) unit vertex normals averaged over ``rounds`` one-ring neighbourhoods.

    Displacements follow these normals during rebinding. A body crease (under a breast,
    at an armpit) turns the raw normal by tens of degrees within a centimetre, and a
    garment vertex above it would swing from side to side between rounds; normals smoothed
    over a few rings turn gently and the loop settles. ``normals`` and ``areas`` (the
    body's vertex normals and areas) are used when already known.
    """
    n = body.vertex_normals() if normals is None else normals
    if rounds <= 0:
        return n
    adj = body.topology.vertex_adjacency
    w = body.vertex_areas() if areas is None else areas
    for _ in range(rounds):
        n = n * w[:, None] + adj @ (n * w[:, None])
        unitize(n, 1e-300, out=n)
    return n


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations taking unit vectors a to unit vectors b.

    Parameters
    ----------
    a, b : (m,3) float unit vectors

    Returns
    -------
    (m,3,3) float
    """
    v = np.cross(a, b)
    c = np.sum(a * b, axis=1)
    k = np.zeros((a.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(c > -1 + 1e-12, 1.0 / (1.0 + c), 0.0)
    r = np.eye(3)[None] + k + np.matmul(k, k) * f[:, None, None]
    # antiparallel normals: rotate by pi about any axis orthogonal to a
    anti = c <= -1 + 1e-12
    if anti.any():
        ax = np.cross(a[anti], np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(ax, axis=1) < 1e-6
        ax[small] = np.cross(a[anti][small], np.array([0.0, 1.0, 0.0]))
        ax /= np.linalg.norm(ax, axis=1, keepdims=True)
        r[anti] = 2 * np.einsum("ma,mb->mab", ax, ax) - np.eye(3)[None]
    return r


def rotate_between(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` turned by the smallest rotations taking unit vectors ``a`` to ``b``.

    The same as ``apply_rotations(rotation_between(a, b), v)`` without forming the
    matrices (Rodrigues on the vectors: v + w × v + w × (w × v) / (1 + a·b), w = a × b).

    Parameters
    ----------
    a, b : (m,3) float unit vectors
    v : (m,3) float

    Returns
    -------
    (m,3) float
    """
    w = np.cross(a, b)
    c = row_dots(a, b)
    anti = c <= -1 + 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(anti, 0.0, 1.0 / (1.0 + c))
    wv = np.cross(w, v)
    out = v + wv + np.cross(w, wv) * f[:, None]
    if anti.any():  # antiparallel: rotation_between's half turn
        out[anti] = apply_rotations(rotation_between(a[anti], b[anti]), v[anti])
    return out


def transport(d: np.ndarray, frames_from: np.ndarray, ok_from: np.ndarray, frames_to: np.ndarray,
              ok_to: np.ndarray, max_twist_deg: float = 30.0):
    """Parallel-transport displacement vectors between surface frames.

    Parameters
    ----------
    d : (m,3) float
        Displacements expressed in world space at the old points.
    frames_from, frames_to : (m,3,3) float
        Frames (columns t, b, n) at the old and new points.
    ok_from, ok_to : (m,) bool
        Frame reliability (see :func:`frames_at`).
    max_twist_deg : float
        Largest twist (beyond normal alignment) accepted from the frame field.

    Returns
    -------
    d_new : (m,3) float
    fallback : (m,) bool
        Where the smallest rotation between normals was used.
    """
    q = np.matmul(frames_to, np.swapaxes(frames_from, 1, 2))  # F_to F_fromᵀ
    r_min = rotation_between(frames_from[:, :, 2], frames_to[:, :, 2])
    # twist = the part of the frame change that normal alignment does not explain:
    # R_minᵀ Q is a rotation about n_from; its trace gives the angle
    tr = np.sum(r_min * q, axis=(1, 2))
    cos_t = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    fallback = (~ok_from) | (~ok_to) | (cos_t < np.cos(np.radians(max_twist_deg)))
    rot = np.where(fallback[:, None, None], r_min, q)
    return apply_rotations(rot, d), fallback
