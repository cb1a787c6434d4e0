"""Skin weights for refit garments: transfer from the body, inpainting, LBS (no pxr).

Weight transfer follows Abdrashitov et al., "Robust Skin Weights Transfer via Weight
Inpainting" (SIGGRAPH Asia 2023 Technical Communications):

1. *Match.* Every garment vertex takes the closest point on the body (the refit's own
   binding, :class:`~.binding.BodyProximity`) and the body's per-vertex weights blended
   with that point's barycentric coordinates. It counts as matched when the point is
   within ``max_distance`` (default 5 % of the body's bounding-box diagonal) and the
   garment normal is within ``max_angle_deg`` (30) of the body normal there. A flipped
   garment normal (the inside of a tube modelled the other way round) is accepted:
   only the line of the normal is compared.
2. *Inpaint.* Unmatched vertices get the harmonic fill of the matched ones: the cotan
   Laplacian K of the garment (fan triangles) with matched rows fixed, K_uu W_u = -K_um W_m,
   one sparse Cholesky factor for all joint columns. Garments of a layer group are
   solved as one mesh with ties from each vertex to its closest point on the other
   layers (a penalty on the weight difference, :data:`LAYER_TIE_WEIGHT`), so a shirt and the jacket over it get the same weights where they
   touch and do not shear apart.
3. *Pieces without a match.* A connected piece with no matched vertex at all (a hood far
   from the head) takes, as a constant, the weights of the nearest matched vertex of
   another piece; it is reported in :attr:`WeightTransfer.filled_pieces`. A garment with
   no matched vertex at all is an :class:`~refit_pipeline.errors.InputError`.
4. *Smooth by distance.* Cloth hanging away from the body is carried by every body part
   near it, not by the closest one alone: a skirt between the legs blends both. The weights
   W̃ of steps 1-3 are smoothed along the garment over a length that grows with each
   vertex's distance d to the body, ℓ = ``smoothing_ratio`` × (d − o), o the offset
   ``smoothing_offset_ratio`` × the body's bounding-box diagonal (2 cm on an adult), below
   which cloth keeps its weights. It is a screened Poisson problem, (K + M/ℓ²) W = (M/ℓ²) W̃
   with M the vertex areas (:func:`screened_smoothing`), so the length does not depend on
   mesh density. An outer layer of a group is smoothed no more than the layer it is tied to.
5. *Clean.* Clamp to >= 0, keep the ``max_influences`` largest (default: the body's own
   number of influences per vertex, so the garment bends with the same freedom as the
   skin under it and needs no more storage), normalise to sum 1.

Skinning uses USD's row-vector convention: a skinning transform S_j (4x4) maps a point
p (row vector, homogeneous) to p·S_j; UsdSkel's ``ComputeSkinningTransforms`` gives
exactly these (inverse bind transform times the joint's skeleton-space transform).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from refit_pipeline.errors import InputError

from .binding import BodyProximity, body_proximity
from .mesh import Mesh, connected_components
from .solver import SPDSolver
from .util import row_dots, unitize

__all__ = [
    "BodySkin",
    "SkinWeights",
    "TransferOptions",
    "WeightTransfer",
    "cotan_laplacian",
    "harmonic_fill",
    "limit_influences",
    "linear_blend_skinning",
    "unpose",
    "posed_agreement",
    "screened_smoothing",
    "opposite_side_weight",
    "transfer_weights",
]


@dataclass
class SkinWeights:
    """Fixed-width joint influences per vertex (UsdSkel ``vertex`` interpolation layout).

    Attributes
    ----------
    indices : (n, k) int
        Joint index of each influence (unused slots: index 0 with weight 0).
    weights : (n, k) float
        Influence weights, >= 0, summing to 1 per vertex.
    """

    indices: np.ndarray
    weights: np.ndarray

    @property
    def element_size(self) -> int:
        return int(self.indices.shape[1])

    def matrix(self, n_joints: int) -> sp.csr_matrix:
        """(n, n_joints) sparse weight matrix (repeated joints summed)."""
        n, k = self.indices.shape
        rows = np.repeat(np.arange(n), k)
        m = sp.csr_matrix((self.weights.reshape(-1), (rows, self.indices.reshape(-1))), shape=(n, n_joints))
        m.sum_duplicates()
        return m

    def take(self, rows: np.ndarray | slice) -> "SkinWeights":
        return SkinWeights(self.indices[rows], self.weights[rows])


@dataclass
class BodySkin:
    """A body's skinning: per body vertex joint indices and weights, and the joint count.

    Parameters
    ----------
    indices, weights : (b, k) array
        As UsdSkel's ``primvars:skel:jointIndices`` / ``jointWeights`` reshaped by elementSize.
    n_joints : int
        Number of joints the indices refer to.
    name : str
        Used in error messages (file and prim).

    Raises
    ------
    InputError
        Shapes disagree, an index is outside 0..n_joints-1, a weight is NaN, infinite or
        negative, or a vertex's weights sum to zero.
    """

    indices: np.ndarray
    weights: np.ndarray
    n_joints: int
    name: str = "body"

    def __post_init__(self):
        idx = np.asarray(self.indices)
        w = np.asarray(self.weights, dtype=np.float64)
        if idx.ndim != 2 or idx.shape != w.shape:
            raise InputError(f"{self.name}: joint indices {idx.shape} and weights {w.shape} do not match")
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_joints):
            bad = int(idx.max() if idx.max() >= self.n_joints else idx.min())
            raise InputError(f"{self.name}: joint index {bad} is out of range 0..{self.n_joints - 1}")
        if not np.isfinite(w).all():
            raise InputError(f"{self.name}: joint weight of vertex {int(np.flatnonzero(~np.isfinite(w).all(1))[0])} "
                             "is not finite")
        if (w < 0).any():
            raise InputError(f"{self.name}: joint weight of vertex {int(np.flatnonzero((w < 0).any(1))[0])} "
                             "is negative")
        total = w.sum(axis=1)
        if (total <= 0).any():
            raise InputError(f"{self.name}: vertex {int(np.flatnonzero(total <= 0)[0])} has no joint weight")
        self.indices = idx.astype(np.int64)
        self.weights = w / total[:, None]  # UsdSkel normalises too

    @property
    def element_size(self) -> int:
        return int(self.indices.shape[1])

    def matrix(self) -> sp.csr_matrix:
        """(b, n_joints) sparse weight matrix."""
        return SkinWeights(self.indices, self.weights).matrix(self.n_joints)


@dataclass
class TransferOptions:
    """Options of :func:`transfer_weights`.

    Attributes
    ----------
    max_distance : float, optional
        Match radius in scene units; None = ``distance_ratio`` × the body's bounding-box diagonal.
    distance_ratio : float
        Default radius relative to the body size (0.05, Abdrashitov et al.'s default).
    max_angle_deg : float
        Largest angle between the garment normal's line and the body normal (30°).
    smoothing_ratio : float
        Weights are smoothed along the garment over this × each vertex's distance to the
        body beyond ``smoothing_offset_ratio`` (1); 0 turns the smoothing off.
    smoothing_offset_ratio : float
        Garment within this × the body's bounding-box diagonal of the body (0.01, 2 cm on
        the sample adults) keeps its matched weights unsmoothed: tight cloth follows the skin.
    max_influences : int, optional
        Influences kept per vertex; None = the body's own element size.
    layer_link_ratio : float
        Layers of a group are tied where their vertices are closer than this × the body's
        bounding-box diagonal (0.05, the match radius's default).
    """

    max_distance: float | None = None
    distance_ratio: float = 0.05
    max_angle_deg: float = 30.0
    smoothing_ratio: float = 1.0
    smoothing_offset_ratio: float = 0.01
    max_influences: int | None = None
    layer_link_ratio: float = 0.05


@dataclass
class WeightTransfer:
    """Result of :func:`transfer_weights`.

    Attributes
    ----------
    skin : SkinWeights
        (n, k) influences of all garment vertices (garments concatenated in input order).
    per_garment : list of SkinWeights
        The same split per garment.
    matched : (n,) bool
        Vertices whose weights came from the body directly.
    distance : (n,) float
        Distance of each vertex to its closest body point.
    filled_pieces : list of dict
        Pieces that had no matched vertex: ``garment`` (index), ``vertices`` (count),
        ``from_vertex`` (the matched vertex they copy, global index), ``distance``.
    max_distance : float
        The match radius used.
    """

    skin: SkinWeights
    per_garment: list
    matched: np.ndarray
    distance: np.ndarray
    filled_pieces: list = field(default_factory=list)
    max_distance: float = 0.0


def cotan_laplacian(mesh: Mesh) -> sp.csr_matrix:
    """(n, n) positive semi-definite cotan stiffness matrix of the fan triangulation.

    K = Σ_T K_T with K_T the linear finite-element stiffness of triangle T, so
    xᵀ K x is the Dirichlet energy of the piecewise-linear interpolant and K reproduces
    linear functions exactly on planar meshes. Sliver triangles have their doubled
    area floored at 1e-12 × (longest edge)², which keeps each K_T semi-definite.
    """
    tri = mesh.triangles
    p = mesh.points
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    doubled_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest_sq = np.max([row_dots(d, d) for d in (b - a, c - b, a - c)], axis=0)
    # one floor per triangle for all three cotangents keeps K_T semi-definite
    doubled_area = np.maximum(doubled_area, 1e-12 * np.maximum(longest_sq, 1e-300))
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = tri[:, (k + 1) % 3], tri[:, (k + 2) % 3], tri[:, k]  # edge (i, j), opposite corner o
        cot = row_dots(p[i] - p[o], p[j] - p[o]) / doubled_area
        w = 0.5 * cot
        rows += [i, j, i, j]
        cols += [j, i, i, j]
        vals += [-w, -w, w, w]
    n = mesh.n_vertices
    k_mat = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    k_mat.sum_duplicates()
    return k_mat


def harmonic_fill(stiffness: sp.spmatrix, values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Fill unknown rows of ``values`` by the harmonic interpolant of the known rows.

    Solves K_uu X_u = -K_uk X_k for all columns with one factorisation.

    Parameters
    ----------
    stiffness : (n, n) sparse
        Positive semi-definite, e.g. :func:`cotan_laplacian`; every connected set of
        unknown vertices must touch a known one (else K_uu is singular).
    values : (n, c) float
        Known rows are used; unknown rows are ignored.
    known : (n,) bool

    Returns
    -------
    (n, c) float: known rows unchanged, unknown rows filled.
    """
    k_mat = sp.csr_matrix(stiffness)
    known = np.asarray(known, dtype=bool)
    values = np.asarray(values, dtype=np.float64)
    out = values.copy()
    unknown = np.flatnonzero(~known)
    if unknown.size == 0:
        return out
    fixed = np.flatnonzero(known)
    k_uu = k_mat[unknown][:, unknown]
    rhs = -(k_mat[unknown][:, fixed] @ values[fixed])
    out[unknown] = SPDSolver(k_uu).solve(np.ascontiguousarray(rhs)).reshape(unknown.size, -1)
    return out


def screened_smoothing(stiffness: sp.spmatrix, areas: np.ndarray, values: np.ndarray,
                       length: np.ndarray) -> np.ndarray:
    """Smooth ``values`` along a mesh over a length that varies per vertex.

    Minimises Σ_v a_v |X_v − values_v|² / ℓ_v² + tr(Xᵀ K X), i.e. solves
    (K + diag(a/ℓ²)) X = diag(a/ℓ²) values for all columns with one factorisation: a
    discretised screened Poisson equation, so the smoothing length is ℓ whatever the
    mesh density. Constants are kept exactly (K annihilates them).

    Parameters
    ----------
    stiffness : (n, n) sparse
        Positive semi-definite, e.g. :func:`cotan_laplacian`.
    areas : (n,) float, >= 0
        Vertex areas (the lumped mass matrix); a vertex in no face (area 0) is kept as it is.
    values : (n, c) float
    length : (n,) float, > 0
        Smoothing length per vertex (scene units).

    Returns
    -------
    (n, c) float
    """
    a = np.asarray(areas, dtype=np.float64)
    a = np.where(a > 0, a, max(float(a.max(initial=0.0)), 1.0))  # faceless vertices: held, not singular
    screen = sp.diags(a / np.asarray(length, dtype=np.float64) ** 2)
    rhs = np.ascontiguousarray(screen @ np.asarray(values, dtype=np.float64))
    return SPDSolver((sp.csr_matrix(stiffness) + screen).tocsc()).solve(rhs).reshape(rhs.shape)


#: influences below this weight are dropped before the ``k`` largest are kept. The distance
#: smoothing leaves every joint an exponentially small tail far from where it acts; such a
#: weight moves no vertex, and its value (and which joint holds it) is round-off that differs
#: with the BLAS thread count, so keeping it would make the written weights (float32
#: denormals) depend on how a run is split into processes.
MIN_INFLUENCE = 1e-6


def limit_influences(weights: np.ndarray | sp.spmatrix, k: int, joints: np.ndarray | None = None,
                     min_weight: float = MIN_INFLUENCE) -> SkinWeights:
    """Clamp to >= 0, drop influences under ``min_weight``, keep the ``k`` largest per row,
    normalise to sum 1.

    Parameters
    ----------
    weights : (n, J) dense or sparse float
    k : int, >= 1
    joints : (J,) int, optional
        The joint of each column, when ``weights`` holds only some joints' columns (the
        others all zero): selecting among the few columns given is much faster than among
        all the rig's joints (docs/BENCHMARKS.md, "Figures behind code choices").
    min_weight : float
        Influences below it count as none (:data:`MIN_INFLUENCE`).

    Returns
    -------
    SkinWeights with (n, k) arrays, influences sorted by decreasing weight (equal weights
    by joint index, so the order does not depend on the columns given). A row with
    no positive weight keeps its largest joint at weight 1 (cannot happen for rows
    filled from non-negative matched weights; guards round-off).
    """
    w = weights.toarray() if sp.issparse(weights) else np.array(weights, dtype=np.float64)
    n, n_joints = w.shape
    np.maximum(w, 0.0, out=w)
    small = w < min_weight
    if n and n_joints:
        small[np.arange(n), np.argmax(w, axis=1)] = False  # a row keeps its largest influence
    w[small] = 0.0
    k_eff = min(k, n_joints)
    top = np.argpartition(-w, k_eff - 1, axis=1)[:, :k_eff] if k_eff < n_joints else np.tile(np.arange(n_joints), (n, 1))
    tw = np.take_along_axis(w, top, axis=1)
    if joints is not None:
        top = np.asarray(joints, dtype=np.int64)[top]
    order = np.lexsort((top, -tw), axis=1)  # by decreasing weight, equal weights by joint
    top, tw = np.take_along_axis(top, order, axis=1), np.take_along_axis(tw, order, axis=1)
    total = tw.sum(axis=1)
    empty = total <= 0
    tw[empty, 0], total[empty] = 1.0, 1.0
    tw /= total[:, None]
    if k_eff < k:  # fewer joints than slots: pad with zero weights
        top = np.pad(top, ((0, 0), (0, k - k_eff)))
        tw = np.pad(tw, ((0, 0), (0, k - k_eff)))
    top[tw == 0] = 0
    return SkinWeights(top.astype(np.int64), tw)


def _blended_transforms(skin: SkinWeights, transforms: np.ndarray) -> np.ndarray:
    """(n, 4, 4): Σ_j w_j S_j per vertex."""
    t = np.asarray(transforms, dtype=np.float64)
    return np.einsum("nk,nkab->nab", skin.weights, t[skin.indices])


def linear_blend_skinning(points: np.ndarray, skin: SkinWeights, transforms: np.ndarray) -> np.ndarray:
    """Linear blend skinning in USD's row-vector convention.

    Parameters
    ----------
    points : (n, 3) float
        Rest points in skeleton space (geomBindTransform already applied).
    skin : SkinWeights, (n, k)
    transforms : (J, 4, 4) float
        Skinning transforms (UsdSkel: inverse bind × joint skeleton-space transform).

    Returns
    -------
    (n, 3) float: Σ_j w_j (p, 1)·S_j.
    """
    m = _blended_transforms(skin, transforms)
    p = np.asarray(points, dtype=np.float64)
    return np.einsum("na,nab->nb", p, m[:, :3, :3]) + m[:, 3, :3]


def unpose(points: np.ndarray, skin: SkinWeights, transforms: np.ndarray) -> np.ndarray:
    """Invert :func:`linear_blend_skinning`: rest points that skin to ``points``.

    Per vertex, LBS is the affine map p ↦ p·A + t with (A, t) the blended transform, so
    the rest point is (x − t)·A⁻¹. A vertex whose blended A is singular (weights split
    between opposite rotations: cond > 1e8) uses the pseudo-inverse.

    Parameters
    ----------
    points : (n, 3) float, posed, in skeleton space
    skin : SkinWeights, (n, k)
    transforms : (J, 4, 4) float

    Returns
    -------
    (n, 3) float rest points in skeleton space.
    """
    m = _blended_transforms(skin, transforms)
    a, t = m[:, :3, :3], m[:, 3, :3]
    y = np.asarray(points, dtype=np.float64) - t
    cond = np.linalg.cond(a)
    ok = cond < 1e8
    out = np.empty_like(y)
    # p·A = y  <=>  Aᵀ pᵀ = yᵀ
    out[ok] = np.linalg.solve(np.transpose(a[ok], (0, 2, 1)), y[ok][:, :, None])[:, :, 0]
    if (~ok).any():
        out[~ok] = np.einsum("na,nab->nb", y[~ok], np.linalg.pinv(a[~ok]))
    return out


def posed_agreement(skinned: np.ndarray, refit: np.ndarray, body_height: float) -> dict:
    """Distance between a skinned garment and the per-pose refit, in % of the body height.

    Parameters
    ----------
    skinned, refit : (n, 3) float
    body_height : float, scene units

    Returns
    -------
    dict with ``mean_percent``, ``p95_percent``, ``max_percent``.
    """
    d = np.linalg.norm(np.asarray(skinned) - np.asarray(refit), axis=1) / body_height * 100.0
    return {"mean_percent": float(d.mean()), "p95_percent": float(np.percentile(d, 95)),
            "max_percent": float(d.max())}


def opposite_side_weight(skin: SkinWeights, joint_side: np.ndarray, vertices: np.ndarray, side: int) -> float:
    """Mean weight the ``vertices`` put on joints of the other body side.

    Parameters
    ----------
    skin : SkinWeights, (n, k)
    joint_side : (J,) int
        +1 left, -1 right, 0 centre (e.g. from the joint names' ``_L`` / ``_R`` suffix).
    vertices : (m,) int
        Garment vertices on side ``side``.
    side : {+1, -1}

    Returns
    -------
    float in [0, 1]: mean over ``vertices`` of Σ weights on joints with side == -side.
    """
    sel = skin.take(np.asarray(vertices))
    other = np.asarray(joint_side)[sel.indices] == -side
    return float((sel.weights * other).sum(axis=1).mean()) if len(sel.indices) else 0.0


def _barycentric_matrix(tri_vertices: np.ndarray, bary: np.ndarray, n_body: int) -> sp.csr_matrix:
    n = tri_vertices.shape[0]
    return sp.csr_matrix((bary.reshape(-1), (np.repeat(np.arange(n), 3), tri_vertices.reshape(-1))),
                         shape=(n, n_body))


def _carrier_distance(distance: np.ndarray, ties: sp.csr_matrix, owners: np.ndarray) -> np.ndarray:
    """(n,) per vertex of a layer group, the smaller of its own distance to the body and that of
    the closest point it is tied to on another layer: a jacket over a shirt is carried by the
    shirt, so it is smoothed no more than the shirt under it."""
    out = np.asarray(distance, dtype=np.float64).copy()
    if ties.shape[0]:
        np.minimum.at(out, owners, out[owners] - ties @ out)
    return out


def _layer_links(meshes: list[Mesh], offsets: np.ndarray, radius: float) -> tuple[sp.csr_matrix, np.ndarray]:
    """(m, n) sparse rows c = e_v − Σ_i b_i e_i tying each vertex v to its closest point on
    every other layer of the group (barycentric b in that layer's triangle), when closer than
    ``radius``, and the (m,) int vertex v of each row. cᵀc added to the stiffness is a penalty
    (w_v − w(closest point))², exact for weights linear across the layers, so coarse and fine
    layers tie without sampling error."""
    n = int(offsets[-1])
    rows, cols, vals, owners = [], [], [], []
    m = 0
    for b, mb in enumerate(meshes):
        prox = BodyProximity(mb)
        for a, ma in enumerate(meshes):
            if a == b:
                continue
            hit = prox.query(ma.points)
            ok = np.flatnonzero(hit.distance < radius)
            r = m + np.arange(ok.size)
            tri = mb.triangles[hit.triangle[ok]] + offsets[b]
            owners.append(offsets[a] + ok)
            rows += [r, np.repeat(r, 3)]
            cols += [owners[-1], tri.reshape(-1)]
            vals += [np.ones(ok.size), -hit.bary[ok].reshape(-1)]
            m += ok.size
    if m == 0:
        return sp.csr_matrix((0, n)), np.zeros(0, dtype=np.int64)
    matrix = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, n))
    return matrix, np.concatenate(owners).astype(np.int64)


#: smallest distance the smoothing length is taken from, × the body's bounding-box diagonal
#: (0.2 cm on the sample adults): a vertex on the skin keeps its weights without a division by 0
SMOOTHING_MIN_DISTANCE_RATIO = 1e-3

#: weight of a layer tie against the cotan stiffness (whose entries are O(1)): strong
#: enough that tied layers agree to a few % where their own meshes would differ
LAYER_TIE_WEIGHT = 100.0


def transfer_weights(garments: Mesh | list[Mesh], body: Mesh, body_skin: BodySkin,
                     options: TransferOptions | None = None,
                     proximity: BodyProximity | None = None) -> WeightTransfer:
    """Transfer a body's skin weights onto garments fitted on it (see the module notes).

    Parameters
    ----------
    garments : Mesh or list of Mesh
        The garment(s) as worn on ``body`` (a list = one layer group: one transfer).
    body : Mesh
        The body in the pose the garments are in.
    body_skin : BodySkin
        Influences per body vertex ((b, k) arrays, b = body.n_vertices).
    options : TransferOptions, optional
    proximity : BodyProximity, optional
        A closest-point index already built on ``body``.

    Returns
    -------
    WeightTransfer

    Raises
    ------
    InputError
        No garment vertex is matched (the garment is not near the body), or the skin
        does not have one row per body vertex.
    """
    opts = options or TransferOptions()
    meshes = [garments] if isinstance(garments, Mesh) else list(garments)
    names = "+".join(m.name for m in meshes)
    if body_skin.indices.shape[0] != body.n_vertices:
        raise InputError(f"{body_skin.name}: {body_skin.indices.shape[0]} skinned vertices, the body has "
                         f"{body.n_vertices}")
    size = body.bbox_diagonal()
    radius = opts.max_distance if opts.max_distance is not None else opts.distance_ratio * size
    k = opts.max_influences or body_skin.element_size
    offsets = np.cumsum([0] + [m.n_vertices for m in meshes])
    pts = np.concatenate([m.points for m in meshes])
    normals = np.concatenate([m.vertex_normals() for m in meshes])

    # 1. match
    hit, bary_m, matched = _match(pts, normals, body, body_proximity(body, proximity), radius, opts.max_angle_deg,
                                  names)
    blended = (bary_m @ body_skin.matrix()).tocsc()
    used = np.flatnonzero(np.asarray(abs(blended).sum(axis=0)).ravel() > 0)  # joints that appear at all
    values = blended[:, used].toarray()

    # 2.-3. inpaint, pieces without a match first
    joined = Mesh.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    surface_stiffness, stiffness, graph, ties = _group_stiffness(meshes, joined, offsets, opts.layer_link_ratio * size)
    known, filled = _fill_pieces_without_a_match(graph, matched, values, pts, offsets)
    values = harmonic_fill(stiffness, values, known)
    # 4. smooth by distance
    if opts.smoothing_ratio > 0:
        carried = hit.distance if len(meshes) == 1 else _carrier_distance(hit.distance, *ties)
        length = opts.smoothing_ratio * np.maximum(carried - opts.smoothing_offset_ratio * size,
                                                   SMOOTHING_MIN_DISTANCE_RATIO * size)
        # along each layer's own surface: a tie to the closest point of another layer (a shirt's
        # side to the sleeve of the jacket over it) must not carry weights across
        values = screened_smoothing(surface_stiffness, joined.vertex_areas(), values, length)
    # 5. clean
    skin = limit_influences(values, k, joints=used)
    per = [skin.take(slice(offsets[i], offsets[i + 1])) for i in range(len(meshes))]
    return WeightTransfer(skin, per, matched, hit.distance, filled, float(radius))


def _match(pts: np.ndarray, normals: np.ndarray, body: Mesh, prox: BodyProximity, radius: float,
           max_angle_deg: float, names: str):
    """Step 1 of :func:`transfer_weights`: closest body points of the garment points (n,3).

    Returns
    -------
    hit : SurfacePoints
    bary_m : (n, b) sparse
        Barycentric rows: ``bary_m @ (body values)`` is the values at the closest points.
    matched : (n,) bool
        Within ``radius``, with the garment normal within ``max_angle_deg`` of the body's
        (either way round).

    Raises
    ------
    InputError
        No vertex is matched.
    """
    hit = prox.query(pts)
    tri = body.triangles[hit.triangle]
    bary_m = _barycentric_matrix(tri, hit.bary, body.n_vertices)
    body_n = bary_m @ body.vertex_normals()
    unitize(body_n, 1e-300, out=body_n)
    cos = np.abs(row_dots(normals, body_n))  # |cos|: flipped garment normals accepted
    matched = (hit.distance <= radius) & (cos >= np.cos(np.radians(max_angle_deg)))
    if not matched.any():
        raise InputError(f"{names}: no garment vertex within {radius:.4g} of the body with its normal within "
                         f"{max_angle_deg:g}° of the body's (closest: {hit.distance.min():.4g}); "
                         "is the garment on this body?")
    return hit, bary_m, matched


def _group_stiffness(meshes: list[Mesh], joined: Mesh, offsets: np.ndarray, link_radius: float):
    """The inpainting's stiffness of a garment or a layer group (``joined``: its meshes as one).

    Returns
    -------
    surface_stiffness : (n, n) sparse
        The cotan stiffness of the meshes' own surfaces.
    stiffness : (n, n) sparse
        That plus the ties between layers (:func:`_layer_links`, closer than ``link_radius``).
    graph : (n, n) sparse
        Vertex adjacency, ties included: the pieces of :func:`_fill_pieces_without_a_match`.
    ties : ((m, n) sparse, (m,) int) or None
        The ties and each tie's vertex (:func:`_layer_links`; None for one garment).
    """
    surface_stiffness = cotan_laplacian(joined)
    stiffness = surface_stiffness
    graph = joined.topology.vertex_adjacency
    ties = None
    if len(meshes) > 1:
        ties = _layer_links(meshes, offsets, link_radius)
        tie_matrix = (ties[0].T @ ties[0]).tocsr()
        stiffness = stiffness + LAYER_TIE_WEIGHT * tie_matrix
        graph = graph + abs(tie_matrix)
    return surface_stiffness, stiffness, graph, ties


def _fill_pieces_without_a_match(graph, matched: np.ndarray, values: np.ndarray, pts: np.ndarray,
                                 offsets: np.ndarray):
    """Step 3 of :func:`transfer_weights`: a connected piece of ``graph`` with no matched
    vertex takes the ``values`` row (written in place) of the matched vertex nearest to it.

    Returns
    -------
    known : (n,) bool
        The vertices whose values are fixed for the harmonic fill: matched or filled.
    filled : list of dict
        One per filled piece (:attr:`WeightTransfer.filled_pieces`).
    """
    n_pieces, piece = connected_components(graph)
    matched_per_piece = np.bincount(piece, weights=matched, minlength=n_pieces)
    known = matched.copy()
    filled = []
    lonely = np.flatnonzero(matched_per_piece == 0)
    if lonely.size:
        from scipy.spatial import cKDTree

        tree = cKDTree(pts[matched])
        matched_idx = np.flatnonzero(matched)
        for pc in lonely:
            members = np.flatnonzero(piece == pc)
            d, j = tree.query(pts[members])
            src = matched_idx[j[np.argmin(d)]]
            values[members] = values[src]  # constant: the harmonic fill from one vertex
            known[members] = True
            g = int(np.searchsorted(offsets, members[0], side="right") - 1)
            filled.append({"garment": g, "vertices": int(members.size), "from_vertex": int(src),
                           "distance": float(d.min())})
    return known, filled
