"""The refit loop: bind, warp, then alternate relaxation and rebinding.

:class:`GarmentRefitter` does everything that depends only on the garment pose and the
source body once (binding, tightness, stencils, the affine-invariant system matrix and
its Cholesky factorisation); :meth:`GarmentRefitter.refit` then moves the garment to any
number of target bodies, reusing all of it.

Per target (:meth:`GarmentRefitter.refit`):

1. :meth:`~GarmentRefitter.warp`: every bound point is re-evaluated on the target (same
   face, same coordinates) and its displacement rotated by the blended source→target
   rotation;
2. :meth:`~GarmentRefitter.relax`: solve A X = diag(m) Z, A = L + diag(m) (smooth,
   affine-invariant), then restore the gap: the offsets n·(Z − X) across the body,
   relaxed with the tightness κ m, are added back along n;
3. rebinding (:class:`_Rebinder`): closest point of X on the target; the displacement is
   carried to the new point (smallest rotation between the normals, or a body frame
   field); Z = new point + displacement;
4. :class:`_RelaxRebindLoop` repeats 2-3 until one more round without damping or
   annealing would move no point by more than ``tolerance`` × the garment's bounding-box
   diagonal (converged), the damped rounds stall, or ``max_iterations``;
5. :meth:`~GarmentRefitter.settle`: the intersection post-pass, when asked for.

Weights (resolution independent, see :mod:`.affine`): ring v weighs area_v / (k_v r_v⁴),
tightness m_v = w_v area_v / ℓ⁴ with ℓ = ``relax_length`` × the source body's bounding-box
diagonal, so the energy approximates ∫ |D²φ|² + (w / ℓ⁴) |φ − z|² dA and the relaxation
reaches about ℓ · w^(-1/4) at any mesh density. Seam outlines and layer clusters are
whole-set terms with their own affine fit. The offsets across the body are then relaxed
again with tightness κ m (``normal_tightness``): the gap follows the body over
ℓ κ^(-1/4), the layout is smoothed over ℓ.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np
import scipy.sparse as sp

from ..errors import InputError, OptionsError
from .affine import SetTerms, affine_laplacian, affine_set_terms, ring_weights
from .binding import BodyProximity, SurfacePoints
from .bodies import check_body, check_garment_reach, check_target_scale
from .frames import (
    apply_rotations,
    blend_rotations,
    direction_field,
    frames_at,
    interpolate_normals,
    rotate_between,
    smooth_normals,
    transport,
    vertex_rotations,
    ROTATION_RINGS,
)
from .layers import Layer, layer_stack
from .mesh import Mesh, check_same_connectivity
from .pose_cache import BODY_POSES_SIZE, PoseCache, pose_key
from .solver import SchurSolver
from .stencils import Stencils, layer_clusters, one_ring_stencils, panel_outlines
from .util import row_dots, row_lengths, unitize

__all__ = ["RefitOptions", "RefitResult", "GarmentRefitter", "refit", "looseness", "tightness_weights"]

Mode = Literal["full", "relax", "warp"]

# looseness (:func:`looseness`): the relaxation reaches at least GAP_REACH × a vertex's gap to
# the source body, turning from ℓ to that over a smooth max of this sharpness (a lower one
# loosens the tight garments too: docs/BENCHMARKS.md, "Looseness")
GAP_REACH = 1.0
LOOSENESS_SHARPNESS = 8.0


@dataclass(frozen=True)
class RefitOptions:
    """Options of a refit.

    Attributes
    ----------
    mode : {"full", "relax", "warp"}
        ``"full"``: the whole method. ``"relax"``: relaxation and rebinding with one-ring
        stencils only (no seam sets, no clusters; the talk's Figure 2 middle column).
        ``"warp"``: the initial warp only, no relaxation.
    seams : bool
        Seam sets from UV islands (ignored without UVs; off in ``"relax"``).
    clusters : bool
        Same-body-face clusters for layers and fold-overs (off in ``"relax"``).
    max_iterations : int
        Cap on relaxation/rebinding rounds.
    tolerance : float
        Stop when the largest point change is below ``tolerance`` × the garment's
        bounding-box diagonal. The default, 5e-4 (0.05 %), stops within 1 mm of the tight
        fixed point on the sample garments, and a tighter tolerance brings no less
        frame-to-frame change, only more rounds (docs/BENCHMARKS.md, "Tolerance and
        rounds"). This is the one statement of that reason; the pipeline's defaults take the
        value from here.
    tightness : float
        Default per-vertex tightness weight where none is given. The relaxation's reach
        is about ``relax_length`` × w^(-1/4): tightness 16 halves it, 1/16 doubles it.
    relax_length : float
        ℓ, the length over which the relaxation smooths the warp at tightness 1, as a
        fraction of the source body's bounding-box diagonal (0.015: about 3 cm on a
        1.8 m character). The same at every mesh density.
    max_twist_deg : float
        Largest frame-field twist accepted per transport step before falling back to the
        smallest rotation between normals.
    gap_scale : float
        The anchor grows as anchor × (1 + gap / (gap_scale × target bbox diagonal)):
        vertices far from the body keep their warp binding, tight ones slide freely.
    max_jump_ratio : float
        A rebinding whose closest point moves more than this many times as far as its
        query point did is a jump across the body's medial axis and is refused.
    max_turn_deg : float
        A rebinding that turns a displacement by more than this in one round is refused.
    anneal_after, anneal_rate : int, float
        After ``anneal_after`` rounds the rebinding update of every vertex is capped at
        ``anneal_rate ** (round - anneal_after)``, so small residual cycles (a hood edge
        hesitating between two bindings) die out instead of running to the cap.
    damping : bool
        Halve the rebinding step of a vertex whose target reversed direction (moves of
        less than ``REVERSAL_FLOOR`` tolerances in either round do not count: round-off).
    refuse_flips : bool
        Refuse a rebinding back to the face a vertex had two rounds ago.
    lock_after : int
        A vertex whose rebinding target reversed direction this many times keeps its
        binding, and the target it has then, for the rest of the refit (0: never). With
        damping.
    stall_ratio : float
        The loop stops when the residual is below the tolerance (converged), or when a
        damped or annealed round moves no point by more than ``stall_ratio`` × the
        tolerance (stalled; not converged unless the residual is below it too).
    normal_smoothing : int
        One-ring averaging rounds of the target's normals used for transport (see
        :func:`.frames.smooth_normals`); 0 uses the raw vertex normals.
    set_weight : float
        Stiffness of each seam outline's affine fit, relative to the bending energy of
        its panel (see ``_vertex_sets``).
    cluster_weight : float
        Stiffness of each layer cluster's affine fit, relative to the bending energy of
        the garment area it covers.
    gap_reach : float
        Looseness: the relaxation reaches at least ``gap_reach`` times each vertex's gap to
        the source body. Where the garment stands off the body (a skirt's hem, a hood) the
        body's shape is smoothed over a reach as long as the gap, so details of the body
        smaller than the gap do not print through; where it hugs the body the reach stays
        ℓ and the garment follows the skin. Both tightnesses (the layout's and the gap's,
        ``normal_tightness``) are scaled by :func:`looseness`, and the user's tightness
        multiplies the result as before (1 = as tight as modelled). 0 turns it off: one
        reach everywhere.
    rotation_rings : int
        The warp's body rotations (source to target, per body vertex) are fitted on each
        vertex's one-ring summed with its neighbours' this many times
        (:func:`.frames.vertex_rotations`): a folded ring then does not turn the garment
        bound there by its own, possibly flipped, rotation. 0: one-rings alone.
    normal_tightness : float
        κ, how much tighter the garment keeps its gap to the body than its place along
        it: each relaxation is followed by one of the offsets across the body (along the
        smoothed body normals) with κ times the layout's tightness, so the gap follows the
        body's new shape over κ^(-1/4) of the layout's reach (16: half of it). 1
        turns it off (one factorisation fewer). The default, 16, about halves the sample
        refits' gap error at some more distortion of the layout; larger values gain
        little more (docs/BENCHMARKS.md, "Gap and layout: the normal tightness").
    resolve_intersections : bool
        Run the intersection post-pass (:mod:`.collisions`) after the loop: vertices
        inside the target body (that were outside the source) move out smoothly, outer
        layers stay above inner ones. On by default, for the Python API as for the CLI and
        configs (this field is the default they take). False gives the loop's fixed point
        alone.
    clearance : float, optional
        Clearance of that post-pass (default 0.15 % of the target's bbox diagonal).
    frame_field : {"normals", "source", "target"}
        How rebinding carries a displacement to its new binding point. ``"normals"``
        (default): the smallest rotation between the two points' normals, the discrete
        parallel transport of a short step. On the sample refits it gives the same fits
        as the frame fields and converges more often, without their field computation per
        body pose (docs/BENCHMARKS.md, "Rebinding heuristics, on and off").
        ``"source"``: the source body's smoothest direction field carried to the target by
        the per-vertex body rotations (computed once per source pose). ``"target"``: the
        target's own smoothest field (one field computation per target).
    anchor : float
        Rebinding weight pulling each binding point back toward its initial-warp point
        (0 = the talk's plain closest point). Without it, a body with a near-symmetry
        (a limb, a torso) lets the garment slide or twist along it by a small amount every
        round and the loop never settles; with it, tangential forces reach equilibrium.
    solver : {"auto", "cvxopt", "cholespy", "scipy"}
        The sparse Cholesky backend (:mod:`.solver`); "auto" takes the first importable one of :data:`.solver.BACKENDS`.

    Raises
    ------
    OptionsError
        A value out of range (:class:`~refit_pipeline.errors.OptionsError`: a usage error and a ``ValueError``).
    """

    mode: Mode = "full"
    seams: bool = True
    clusters: bool = True
    max_iterations: int = 25
    tolerance: float = 5e-4
    tightness: float = 1.0
    relax_length: float = 0.015
    max_twist_deg: float = 30.0
    frame_field: str = "normals"
    resolve_intersections: bool = True
    clearance: float | None = None
    anchor: float = 0.3
    gap_scale: float = 0.01
    max_jump_ratio: float = 4.0
    max_turn_deg: float = 20.0
    anneal_after: int = 6
    anneal_rate: float = 0.75
    stall_ratio: float = 0.1
    lock_after: int = 3
    normal_smoothing: int = 4
    damping: bool = True
    refuse_flips: bool = True
    set_weight: float = 1.0
    cluster_weight: float = 1.0
    gap_reach: float = GAP_REACH
    rotation_rings: int = ROTATION_RINGS
    normal_tightness: float = 16.0
    solver: str = "auto"

    def __post_init__(self):
        if self.mode not in ("full", "relax", "warp"):
            raise OptionsError(f"RefitOptions.mode must be 'full', 'relax' or 'warp', not {self.mode!r}")
        if self.max_iterations < 0:
            raise OptionsError("RefitOptions.max_iterations must be >= 0")
        if not self.tolerance > 0:
            raise OptionsError("RefitOptions.tolerance must be > 0")
        if not self.tightness > 0:
            raise OptionsError("RefitOptions.tightness must be > 0")
        if self.frame_field not in ("source", "target", "normals"):
            raise OptionsError("RefitOptions.frame_field must be 'source', 'target' or 'normals'")
        if not self.anchor >= 0:
            raise OptionsError("RefitOptions.anchor must be >= 0")
        if not self.relax_length > 0:
            raise OptionsError("RefitOptions.relax_length must be > 0")
        if not (self.set_weight >= 0 and self.cluster_weight >= 0):
            raise OptionsError("RefitOptions.set_weight and cluster_weight must be >= 0")
        if not self.normal_tightness >= 1:
            raise OptionsError("RefitOptions.normal_tightness must be >= 1")
        if not self.gap_reach >= 0:
            raise OptionsError("RefitOptions.gap_reach must be >= 0")

    @property
    def use_seams(self) -> bool:
        return self.seams and self.mode == "full"

    @property
    def use_clusters(self) -> bool:
        return self.clusters and self.mode == "full"


@dataclass
class RefitResult:
    """Result of refitting one garment (or one layer group) to one target.

    Attributes
    ----------
    points : (n,3) float64
        Refit positions, same vertex order as the input (garments concatenated in order
        when several were refit together).
    garment_points : list of (n_i,3) float64
        The same, split per input garment.
    iterations : int
        Relaxation/rebinding rounds run.
    converged : bool
        Whether the refit is a fixed point of relax-and-rebind within the tolerance:
        ``residual < tolerance`` (True for ``"warp"``). A loop stopped by the annealing
        cap or the round cap with a larger residual is not converged.
    max_step : list of float
        Largest point change of every round (with damping and annealing), scene units.
    residual : float
        Fixed-point residual: the largest point change that one more round would make
        WITHOUT damping or the annealing cap (rebind the final points, relax), scene units.
    rebind_residual : float
        The largest change of a rebinding target (binding point + displacement) in that
        round, scene units.
    tolerance : float
        The tolerance in scene units (``options.tolerance`` × the garment's bbox diagonal).
    refused : int
        Rebindings refused over all rounds (vertex × round: jumps, sharp turns, flips;
        locked vertices are not counted again every round).
    locked : int
        Vertices whose target kept reversing and that kept their binding (``lock_after``).
    round_residuals : list of float
        The fixed-point residual of every round, NaN where it was not solved for (while
        the last step exceeded ``RESIDUAL_AFTER_STEP`` tolerances).
    warp_points : (n,3) float64
        The initial warp (the ``"warp"`` baseline), for comparisons.
    timings : dict
        Seconds spent per stage.
    transport_fallbacks : int
        Displacement transports that fell back to the smallest normal rotation.
    intersections : IntersectionReport or None
        What the intersection post-pass did, when it ran.
    """

    points: np.ndarray
    garment_points: list
    iterations: int
    converged: bool
    max_step: list
    warp_points: np.ndarray
    timings: dict = field(default_factory=dict)
    transport_fallbacks: int = 0
    intersections: object = None
    residual: float = 0.0
    rebind_residual: float = 0.0
    tolerance: float = 0.0
    refused: int = 0
    locked: int = 0
    round_residuals: list = field(default_factory=list)

    def convergence(self) -> dict:
        """What happened, as plain JSON-able values (recorded per frame in task layers).

        Keys: ``converged``, ``rounds``, ``residual``, ``rebind_residual``, ``tolerance``
        (scene units), ``residual_ratio`` (residual / tolerance), ``refused_rebindings``,
        ``locked_vertices``,
        ``transport_fallbacks``.
        """
        return {
            "converged": bool(self.converged),
            "rounds": int(self.iterations),
            "residual": float(self.residual),
            "rebind_residual": float(self.rebind_residual),
            "tolerance": float(self.tolerance),
            "residual_ratio": float(self.residual / self.tolerance) if self.tolerance > 0 else 0.0,
            "refused_rebindings": int(self.refused),
            "locked_vertices": int(self.locked),
            "transport_fallbacks": int(self.transport_fallbacks),
        }


def _vertex_areas(garment: Mesh) -> np.ndarray:
    """(n,) float vertex areas, floored so no vertex drops out of the system.

    Vertices in no face get the mean area; sliver corners get at least 1e-6 of it.
    """
    area = garment.vertex_areas()
    used = area > 0
    mean = area[used].mean() if used.any() else 1.0
    return np.maximum(np.where(used, area, mean), 1e-6 * mean)


def user_tightness(garment: Mesh, user_weights: np.ndarray | None = None, default: float = 1.0) -> np.ndarray:
    """(n,) float: the user's tightness weights, checked (``default`` everywhere when None).

    Raises
    ------
    InputError
        Not one per vertex, not finite, or not > 0.
    """
    if user_weights is None:
        return np.full(garment.n_vertices, float(default))
    w = np.asarray(user_weights, dtype=np.float64).reshape(-1)
    if w.size != garment.n_vertices:
        raise InputError(f"{garment.name}: {w.size} tightness weights for {garment.n_vertices} vertices")
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise InputError(f"{garment.name}: tightness weights must be finite and > 0")
    return w


def looseness(gap: np.ndarray, length: float, gap_reach: float = GAP_REACH) -> np.ndarray:
    """(n,) float in (0, 1]: the tightness scale that makes the reach at least the gap.

    s = (1 + (gap_reach g / ℓ)^p)^(-4/p), p = ``LOOSENESS_SHARPNESS``, makes the reach at
    tightness 1, ℓ s^(-1/4) = (ℓ^p + (gap_reach g)^p)^(1/p), a smooth max(ℓ, gap_reach g):
    ℓ on the body, growing with the gap once it is about as long as ℓ.

    Parameters
    ----------
    gap : (n,) float
        Each vertex's distance to the source body (its binding distance), scene units.
    length : float
        ℓ in scene units.
    gap_reach : float
        0 turns the rule off (s = 1).
    """
    g = np.asarray(gap, dtype=np.float64)
    if not gap_reach > 0:
        return np.ones(g.shape)
    p = LOOSENESS_SHARPNESS
    return (1.0 + (gap_reach * g / length) ** p) ** (-4.0 / p)


def tightness_weights(garment: Mesh, user_weights: np.ndarray | None = None, default: float = 1.0,
                      length: float = 1.0, areas: np.ndarray | None = None) -> np.ndarray:
    """Per-vertex tightness m_v = w_v × vertex area / ℓ⁴.

    With the rings weighted as ∫ |D²φ|² dA (:func:`.affine.ring_weights`), this makes the
    tightness term ∫ w |φ − z|² dA / ℓ⁴: the balance of the two, and so the reach of the
    relaxation (about ℓ · w^(-1/4)), is the same at any mesh density.

    Parameters
    ----------
    garment : Mesh
    user_weights : (n,) float, optional
        User tightness weights (1 = as tight as modelled); ``default`` where None.
    default : float
    length : float
        ℓ in scene units.
    areas : (n,) float, optional
        The garment's floored vertex areas, if the caller has them.

    Returns
    -------
    (n,) float, positive.
    """
    area = _vertex_areas(garment) if areas is None else areas
    return user_tightness(garment, user_weights, default) * area / float(length) ** 4


def _require_finite(points: np.ndarray, target_body: Mesh) -> None:
    """Refuse a refit whose points are not all finite, in any mode: the target is bad input.

    Raises
    ------
    InputError
        Naming the target body (its mesh name: ``file:prim`` in the pipeline).
    """
    if not np.all(np.isfinite(points)):
        bad = int((~np.isfinite(points)).any(axis=1).sum())
        raise InputError(f"{target_body.name or 'target body'}: the refit to it gave non-finite points "
                         f"({bad} vertices; degenerate input geometry)")


def _require_area(mesh: Mesh, role: str, vertex_areas: np.ndarray | None = None) -> None:
    """Refuse a mesh whose faces all have zero area: it has collapsed to a point or a line.

    Single zero-area faces are fine (posed garments have a few); with none of positive
    area there is no surface to bind to or to keep the shape of. ``vertex_areas``: the
    mesh's, when already known (a body pose's, :func:`_body_surface`).
    """
    areas = mesh.face_areas() if vertex_areas is None else vertex_areas
    if not (areas > 0).any():
        raise InputError(f"{mesh.name or 'mesh'}: every face of the {role} has zero area "
                         "(collapsed to a point or a line)")


# per-pose body data (surface, closest-point index, smoothed normals, vertex rotations) shared
# by every refit to the same pose in this process: a batch refits each unit to the same targets
# (size: see .pose_cache)
_BODY_POSES = PoseCache(size=BODY_POSES_SIZE)


# The fixed-point residual is solved for only once the last step is below this many
# tolerances: with a larger step it has not come out below tolerance on the sample refits,
# so those solves would be wasted (bench/bench_rounds.py; docs/BENCHMARKS.md, "Tolerance
# and rounds").
RESIDUAL_AFTER_STEP = 4.0

# A target "reverses" only if it moved by more than this many tolerances in both rounds:
# the sign of a dot product of round-off-sized moves (1e-15 of the garment) is noise, and
# counting it would lock vertices at random, so that any change at round-off level (another
# solver, factor ordering or BLAS) could change which vertices lock, and the refit with them
REVERSAL_FLOOR = 1e-6


def _body_surface(body: Mesh, key: str) -> tuple[np.ndarray, np.ndarray]:
    """((n,3) vertex normals, (n,) vertex areas) of a body pose (``key``: its :func:`.pose_key`),
    from one pass over its faces, shared by every refit to the pose; read-only."""
    def build():
        normals, areas = body.vertex_normals_and_areas()
        for a in (normals, areas):
            a.setflags(write=False)
        return normals, areas

    return _BODY_POSES.get(("surface", key), build)


def _proximity(body: Mesh, key: str | None = None) -> BodyProximity:
    """The closest-point index of a body pose (``key``: its :func:`.pose_key`, if known),
    shared by every refit from or to that pose."""
    return _BODY_POSES.get(("proximity", key or pose_key(body)), lambda: BodyProximity(body))


def closest_binding(points: np.ndarray, source_body: Mesh) -> SurfacePoints:
    """The binding :class:`GarmentRefitter` makes of garment ``points`` (n,3): closest points
    on ``source_body``, with the index that pose's refitters share. For the ``binding`` of
    other poses of a sequence."""
    return _proximity(source_body).query(points)


def _rebound(binding: SurfacePoints, body: Mesh, points: np.ndarray) -> SurfacePoints:
    """``binding``'s surface coordinates evaluated on ``body`` for the garment ``points`` (n,3)."""
    n = len(points)
    if len(binding.triangle) != n:
        raise InputError(f"a binding of {len(binding.triangle)} vertices for a garment of {n}")
    if binding.triangle.size and not 0 <= binding.triangle.min() <= binding.triangle.max() < len(body.triangles):
        raise InputError(f"the binding's triangles are not the body's ({len(body.triangles)} triangles)")
    point = binding.evaluate(body)
    return SurfacePoints(binding.triangle.copy(), binding.bary.copy(), point,
                         np.linalg.norm(points - point, axis=1), binding.face.copy())


class GarmentRefitter:
    """Everything a refit needs that does not depend on the target: prepared once.

    Parameters
    ----------
    garment : Mesh or sequence of Mesh
        The garment in the pose it has on ``source_body``. Several garments (e.g. a shirt
        and the jacket over it) are refit together so their clusters see each other.
    source_body : Mesh
        The body the garment was fitted on, in the same pose.
    options : RefitOptions, optional
    tightness : (n,) float, or sequence of them (one per garment), optional
        Per-vertex user tightness weights (default ``options.tightness``).
    binding : SurfacePoints, optional
        Surface coordinates (triangle, barycentrics) on ``source_body``'s topology to bind
        the garment to, instead of each vertex's closest point: the ``binding`` of
        another pose's refitter in the same sequence, so that every pose binds each
        vertex to the same spot of the body.

    Examples
    --------
    >>> refitter = GarmentRefitter(garment, source_body)          # doctest: +SKIP
    >>> results = [refitter.refit(t) for t in target_bodies]      # doctest: +SKIP
    """

    def __init__(self, garment: Mesh | Sequence[Mesh], source_body: Mesh,
                 options: RefitOptions | None = None, tightness=None, binding: SurfacePoints | None = None):
        self.options = options or RefitOptions()
        t0 = time.perf_counter()
        garments = self._take_inputs(garment, source_body)
        self.timings: dict[str, float] = {}
        self._bind(binding)  # 1. binding to the source body
        t1 = time.perf_counter()
        self.timings["bind"] = t1 - t0
        self._tightness(garments, tightness)  # 2. tightness
        # 3. stencils: one-rings, plus whole seam outlines and layer clusters
        self.stencils: Stencils = one_ring_stencils(self.garment)
        self.sets = self._vertex_sets()
        t2 = time.perf_counter()
        self.timings["stencils"] = t2 - t1
        # 4. the energy and the system matrix, factored once (the warp baseline needs neither)
        self.laplacian = None
        self.set_terms: SetTerms | None = None
        self.solver = None
        self.normal_solver = None
        if self.options.mode != "warp":
            self._assemble()
            t3 = time.perf_counter()
            self.timings["assemble"] = t3 - t2
            self.system = self.set_terms.system(self.laplacian + sp.diags(self.mass))
            self._factor()
            self.timings["factor"] = time.perf_counter() - t3
        self.bbox_diagonal = self.garment.bbox_diagonal()
        self.timings["prepare"] = time.perf_counter() - t0

    def _take_inputs(self, garment: Mesh | Sequence[Mesh], source_body: Mesh) -> list[Mesh]:
        """Check the garments and the source body; set ``garment`` (concatenated), ``source``.

        Returns the garments as a list.
        """
        garments = [garment] if isinstance(garment, Mesh) else list(garment)
        if not garments:
            raise InputError("no garment given")
        for g in garments:
            _require_area(g, "garment")
        self.source_key = pose_key(source_body)
        _require_area(source_body, "source body", _body_surface(source_body, self.source_key)[1])
        check_body(source_body, "source body")  # targets share its connectivity
        self.garment_sizes = [g.n_vertices for g in garments]
        self._garment_meshes, self._layer_stack = garments, None
        self.garment = garments[0] if len(garments) == 1 else Mesh.concatenate(garments)
        check_garment_reach(self.garment, source_body)
        self.source = source_body
        return garments

    def _bind(self, binding: SurfacePoints | None) -> None:
        """Bind the garment to the source body: ``binding``, ``displacement``, ``unused``."""
        if binding is None:
            self.binding: SurfacePoints = _proximity(self.source, self.source_key).query(self.garment.points)
        else:  # no closest-point index of this pose needed
            self.binding = _rebound(binding, self.source, self.garment.points)
        self.displacement = self.garment.points - self.binding.point
        # points no face uses (modelling leftovers) follow the warp and never rebind: far from
        # the garment they would swing on a long lever and keep the loop from converging
        self.unused = np.ones(self.garment.n_vertices, dtype=bool)
        self.unused[self.garment.topology.used_vertices] = False

    def _tightness(self, garments: list[Mesh], tightness) -> None:
        """The per-vertex tightness: ``relax_length``, ``areas``, ``mass``, ``normal_mass``."""
        if tightness is None:
            weights = None
        elif len(garments) > 1:
            parts = list(tightness)
            if len(parts) != len(garments):
                raise InputError(f"{len(parts)} tightness arrays for {len(garments)} garments")
            weights = np.concatenate([
                np.full(g.n_vertices, self.options.tightness) if w is None else np.broadcast_to(
                    np.asarray(w, dtype=float), (g.n_vertices,))
                for g, w in zip(garments, parts)
            ])
        else:
            weights = np.broadcast_to(np.asarray(tightness, dtype=float), (self.garment.n_vertices,)) \
                if np.ndim(tightness) == 0 else tightness
        self.relax_length = self.options.relax_length * self.source.bbox_diagonal()
        self.areas = _vertex_areas(self.garment)
        # the user's tightness w × looseness for the layout, κ times that for the gap
        w = user_tightness(self.garment, weights, self.options.tightness)
        gap = np.where(self.unused, 0.0, self.binding.distance)  # unused points: no looseness (any gap)
        self.mass = tightness_weights(self.garment, w * looseness(gap, self.relax_length, self.options.gap_reach),
                                      length=self.relax_length, areas=self.areas)
        self.normal_mass = self.options.normal_tightness * self.mass

    def _assemble(self) -> None:
        """The energy's terms: ``laplacian`` (the one-rings') and ``set_terms`` (seams, clusters)."""
        pts = self.garment.points
        self.laplacian = affine_laplacian(pts, self.stencils, ring_weights(pts, self.stencils, self.areas))
        self.set_terms = affine_set_terms(pts, [m for m, _ in self.sets], [a for _, a in self.sets])

    def _factor(self) -> None:
        """Factor ``system`` (``solver``) and, with a normal tightness, its shift (``normal_solver``),
        the two in parallel.

        Raises
        ------
        InputError
            The system cannot be factored: the garment's points are degenerate or damaged.
        """
        try:
            # the normal tightness's factor, of the same system shifted, runs beside the
            # refit's own on the second core
            self.solver = SchurSolver(self.system, self.garment.n_vertices, self.options.solver, background=True)
            if self.options.normal_tightness > 1.0:
                self.normal_solver = self.factor(self.normal_mass, background=True)
            failed = None
            for solver in (self.solver, self.normal_solver):  # both joined, whichever fails
                try:
                    if solver is not None:
                        solver.wait()
                except np.linalg.LinAlgError as exc:
                    failed = failed or exc
            if failed is not None:
                raise failed
        except np.linalg.LinAlgError as exc:
            # SPD by construction for any sane garment: points like 1e23 (damaged values
            # a file still parses) are bad input, not an internal error
            raise InputError(f"{self.garment.name or 'garment'}: its relaxation system cannot be factored "
                             f"({exc}); the garment's points are degenerate or damaged (bounding-box "
                             f"diagonal {self.garment.bbox_diagonal():.3g})") from None

    def _vertex_sets(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Seam outlines and layer clusters with their members' weights α.

        Each set's affine-fit residual is about R⁴ |D²φ|² per member (R: the set's rms
        radius), so weights α_i = weight × (the set's quadrature weight of i) × A / R⁴
        make a set's term comparable to the bending energy of the area A it spans, at any
        density: a seam outline uses its vertices' share of the outline length (a line
        integral, A the panel's area), a cluster its vertices' areas.
        """
        opts, pts = self.options, self.garment.points
        found: list[tuple[np.ndarray, np.ndarray, float]] = []  # (members, quadrature weights, A)
        if opts.use_seams and opts.set_weight > 0:
            for verts, share, area in panel_outlines(self.garment):
                found.append((verts, opts.set_weight * share / share.sum(), area))
        if opts.use_clusters and opts.cluster_weight > 0:
            for members in layer_clusters(self.garment, self.source.topology, self.binding.face):
                a = self.areas[members]
                found.append((members, opts.cluster_weight * a / a.sum(), float(a.sum())))
        sets = []
        for members, q, area in found:
            if members.size < 5 or not q.sum() > 0:
                continue
            c = q @ pts[members] / q.sum()
            r2 = q @ np.sum((pts[members] - c) ** 2, axis=1) / q.sum()
            if r2 > 0:
                sets.append((members, q * area / r2 ** 2))
        return sets

    def stay_weights(self) -> tuple[np.ndarray, SchurSolver]:
        """(n,) weights pulling every vertex to stay where it is in the intersection post-pass,
        and the factor of the system with them.

        A layer group's: the normal tightness's (κ m, its factor already made), so that a
        layer lift spreads over κ^(-1/4) of the layout's reach, as the gap does; with the
        layout's own weights the affine-invariant energy carries a lift of a few hoodie
        vertices on to a wider, larger move of the loose layer around them, a new one every
        frame of an animation. A single garment's: the layout's, under which its pushes out of
        the body also carry the neighbours out that they squeeze (with κ m more of the seated
        jeans stays inside; docs/BENCHMARKS.md, "Animated sequences")."""
        if self.normal_solver is not None and len(self.garment_sizes) > 1:
            return self.normal_mass, self.normal_solver
        return self.mass, self.solver

    def layer_stack(self) -> list[Layer]:
        """The group's outer layers with the layers under them (:func:`.layers.layer_stack`), cached;
        empty for a single garment."""
        if self._layer_stack is None:
            if len(self._garment_meshes) < 2:
                self._layer_stack = []
            else:
                normals = interpolate_normals(self.binding, self.source, _body_surface(self.source, self.source_key)[0])
                self._layer_stack = layer_stack(self._garment_meshes, self.garment.points, normals)
        return self._layer_stack

    def inside_source(self) -> np.ndarray:
        """(n,) bool: garment vertices inside the source body (tucked in), cached."""
        if getattr(self, "_inside_source", None) is None:
            from .rays import points_inside  # noqa: PLC0415

            self._inside_source = points_inside(self.source, self.garment.points)
        return self._inside_source

    # ------------------------------------------------------------------------------
    def split(self, points: np.ndarray) -> list[np.ndarray]:
        """Split concatenated points back into one array per input garment."""
        return np.split(points, np.cumsum(self.garment_sizes)[:-1])

    def warp(self, target_body: Mesh, rotations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Initial warp onto ``target_body``.

        Returns
        -------
        points : (n,3) float
            Bound points evaluated on the target plus rotated displacements.
        displacements : (n,3) float
            The rotated displacements (world space, at the warped surface points).
        """
        check_same_connectivity(self.source, target_body)
        if rotations is None:
            rotations = vertex_rotations(self.source, target_body, self.options.rotation_rings)
        rot = blend_rotations(rotations, self.binding, target_body)
        d = apply_rotations(rot, self.displacement)
        return self.binding.evaluate(target_body) + d, d

    def refit(self, target_body: Mesh) -> RefitResult:
        """Refit the prepared garment(s) to one target body.

        The steps: :meth:`warp`, then rounds of :class:`_RelaxRebindLoop` (relax, rebind)
        until the fixed point, then :meth:`settle` (the intersection post-pass, if on).

        Parameters
        ----------
        target_body : Mesh
            Same connectivity as the source body (else ``ConnectivityMismatchError``).

        Returns
        -------
        RefitResult
        """
        opts = self.options
        t0 = time.perf_counter()
        check_same_connectivity(self.source, target_body)
        target_key = pose_key(target_body)
        _require_area(target_body, "target body", _body_surface(target_body, target_key)[1])
        check_target_scale(self.source, target_body)
        rotations = _BODY_POSES.get(
            ("rotations", self.source_key, target_key, opts.rotation_rings),
            lambda: vertex_rotations(self.source, target_body, opts.rotation_rings,
                                     normals=(_body_surface(self.source, self.source_key)[0],
                                              _body_surface(target_body, target_key)[0])))
        z, d = self.warp(target_body, rotations)
        timings = {"warp": time.perf_counter() - t0}
        tol = opts.tolerance * self.bbox_diagonal
        if opts.mode == "warp" or opts.max_iterations == 0:
            _require_finite(z, target_body)
            return RefitResult(z, self.split(z), 0, True, [], z.copy(), timings, tolerance=tol)

        t1 = time.perf_counter()
        rebinder = _Rebinder(self, target_body, rotations, z, d, target_key)
        rebinder.locked |= self.unused
        timings["frames"] = time.perf_counter() - t1
        loop = _RelaxRebindLoop(self, rebinder, z, tol)
        while loop.round():
            pass
        timings["solve"], timings["rebind"] = loop.t_solve, loop.t_rebind
        x, report = loop.x, None
        if opts.resolve_intersections and self.solver is not None:
            tc = time.perf_counter()
            x, report = self.settle(x, target_body, rebinder.proximity)
            timings["intersections"] = time.perf_counter() - tc
        timings["total"] = time.perf_counter() - t0
        _require_finite(x, target_body)
        return RefitResult(x, self.split(x), len(loop.steps), loop.residual < tol, loop.steps, z, timings,
                           rebinder.fallbacks, report, residual=loop.residual,
                           rebind_residual=loop.rebind_residual, tolerance=tol, refused=rebinder.refused,
                           locked=int((rebinder.locked & ~self.unused).sum()), round_residuals=loop.round_residuals)

    def relax(self, targets: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
        """Relaxation: the smooth affine-invariant fit to rebinding targets.

        Solves (L + diag(m) + set terms) X = diag(m) Z with the prepared factor. With
        ``normals`` and ``normal_tightness`` κ > 1, the gap to the body is then restored
        over a shorter length: the normal offsets s = n·(Z − X) are relaxed with the
        tightness κ m (length ℓ κ^(-1/4)) and added back along n.

        Parameters
        ----------
        targets : (n,3k) float
            k sets of targets Z side by side (one solve for all).
        normals : (n,3) float, optional
            Unit directions across the body (:meth:`first_relax`).

        Returns
        -------
        (n,3k) float
        """
        x = self.solver.solve(self.mass[:, None] * targets)
        if normals is None or self.normal_solver is None:
            return x
        return self._restore_gap(x, targets, normals)

    def _restore_gap(self, x: np.ndarray, targets: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """:meth:`relax`'s normal step: the offsets n·(Z − X) relaxed with the normal tightness, added back."""
        n, k = len(x), targets.shape[1] // 3
        offsets = np.einsum("nkc,nc->nk", (targets - x).reshape(n, k, 3), normals)
        offsets = self.normal_solver.solve(self.normal_mass[:, None] * offsets)
        return x + (offsets[:, :, None] * normals[:, None, :]).reshape(n, 3 * k)

    def first_relax(self, targets: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The loop's first :meth:`relax`, and the directions along which every relax restores the gap.

        Those directions are the body ``normals`` (n,3) at the warp's binding points, relaxed
        over ℓ like the garment: raw normals turn from vertex to vertex where neighbours bind
        to different body parts, and offsets along them would put those turns into the
        garment as spikes. They and ``targets`` (n,3) solve with the same factor, in one pass.

        Returns
        -------
        x : (n,3) float
        gap_normals : (n,3) float or None
        """
        if self.normal_solver is None:
            return self.relax(targets), None
        both = self.solver.solve(self.mass[:, None] * np.hstack([normals, targets]))
        smooth = both[:, :3]
        gap = unitize(smooth, 1e-300)
        return self._restore_gap(both[:, 3:], targets, gap), gap

    def settle(self, points: np.ndarray, target_body: Mesh, proximity: BodyProximity | None = None):
        """The intersection post-pass (:func:`.collisions.resolve_intersections`).

        Returns
        -------
        points : (n,3) float
        report : IntersectionReport
        """
        from .collisions import resolve_intersections  # noqa: PLC0415

        return resolve_intersections(self, points, target_body, clearance=self.options.clearance,
                                     proximity=proximity)

    def factor(self, diagonal: np.ndarray, background: bool = False) -> SchurSolver:
        """A factor of the relaxation system with ``diagonal`` (n,) in place of the tightness.

        The normal tightness's factor, and the intersection post-pass's when too many
        vertices are pinned for low-rank updates of the refit's own factor. The system is the
        refit's own with its diagonal shifted (the same pattern, not assembled again).
        ``background``: factor in a thread (:class:`.solver.SPDSolver`); ``wait()`` joins it.
        """
        return self.solver.shifted(np.asarray(diagonal, dtype=np.float64) - self.mass, background)


def _max_row_norm(a: np.ndarray) -> float:
    """The longest row of (n,3) ``a``."""
    return float(np.sqrt(np.max(row_dots(a, a)))) if len(a) else 0.0


class _RelaxRebindLoop:
    """Rounds of relax and rebind for one refit, from the warp to the fixed point.

    Each :meth:`round` rebinds the current points, relaxes to the new targets and
    measures the fixed-point residual: the largest point change of a round WITHOUT
    damping or annealing. It stops when that residual is below ``tol`` (converged), when
    the damped rounds stall (one more residual, then stop), or at ``max_iterations``.

    Per-vertex damping: a vertex whose target reverses direction between rounds (a
    two-state cycle over a body crease) takes half steps; one that reverses
    ``lock_after`` times keeps its binding and its current target (no fixed point
    nearby: a hem vertex between two legs). Past ``anneal_after`` rounds every target's
    step shrinks by ``anneal_rate`` per round.

    Attributes
    ----------
    x : (n,3) float
        The current points (relaxed).
    steps : list of float
        Largest point change of every round, scene units.
    residual, rebind_residual : float
        Of the last round (see :class:`RefitResult`).
    round_residuals : list of float
    """

    def __init__(self, refitter: GarmentRefitter, rebinder: "_Rebinder", warp: np.ndarray, tol: float):
        self.refitter, self.rebinder, self.opts, self.tol = refitter, rebinder, refitter.options, tol
        self.t_solve = self.t_rebind = 0.0
        self.z = warp
        t0 = time.perf_counter()
        self.x, self.gap_normals = refitter.first_relax(warp, rebinder.frames[:, :, 2])
        self.t_solve += time.perf_counter() - t0
        self.steps = [_max_row_norm(self.x - warp)]
        n = len(warp)
        self.gain = np.ones(n)
        self.reversals = np.zeros(n, dtype=np.int64)
        self.last_dz = np.zeros_like(warp)
        self.last_round = False
        self.residual = np.inf
        self.rebind_residual = 0.0
        self.round_residuals: list[float] = []

    def _relax(self, targets: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        out = self.refitter.relax(targets, self.gap_normals)
        self.t_solve += time.perf_counter() - t0
        return out

    def _gains(self, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Next per-vertex gains (n,) and which targets reversed (n,) bool."""
        opts, gain = self.opts, self.gain
        reversed_ = np.zeros(len(dz), dtype=bool)
        if opts.damping:
            floor = (REVERSAL_FLOOR * self.tol) ** 2
            reversed_ = ((row_dots(dz, self.last_dz) < 0) & (row_dots(dz, dz) > floor)
                         & (row_dots(self.last_dz, self.last_dz) > floor))
            gain = np.where(reversed_, np.maximum(gain * 0.5, 1.0 / 64), np.minimum(gain * 1.25, 1.0))
        # past `anneal_after` rounds, rebinding settles: targets move less every round
        gain = np.minimum(gain, opts.anneal_rate ** max(0, len(self.steps) - opts.anneal_after))
        return gain, reversed_

    def round(self) -> bool:
        """One rebind + relax round; False once the loop is done."""
        opts, tol, x, z = self.opts, self.tol, self.x, self.z
        _require_finite(x, self.rebinder.body)  # before its closest points: no query of a NaN
        t0 = time.perf_counter()
        proposal = self.rebinder.propose(x)
        self.t_rebind += time.perf_counter() - t0
        z_free = self.rebinder.target(proposal)
        # a locked vertex keeps the target it had when it locked: closing in on its kept
        # binding's target at its damped gain costs rounds and no fit changes for it
        locked = self.rebinder.locked
        z_free[locked] = z[locked]
        dz = z_free - z
        gain, reversed_ = self._gains(dz)
        z_next = z + dz * gain[:, None]
        # the undamped round (for the residual) and the damped round, in one solve
        final = self.last_round or len(self.steps) >= opts.max_iterations
        if final or np.all(gain == 1.0):
            x_free = x_next = self._relax(z_free)
        elif self.steps[-1] > RESIDUAL_AFTER_STEP * tol:
            x_free, x_next = None, self._relax(z_next)  # the residual cannot be below tolerance yet
        else:
            both = self._relax(np.hstack([z_free, z_next]))
            x_free, x_next = both[:, :3], both[:, 3:]
        self.residual = np.inf if x_free is None else _max_row_norm(x_free - x)
        self.round_residuals.append(float("nan") if x_free is None else self.residual)
        self.rebind_residual = _max_row_norm(dz)
        if self.residual < tol or final:
            return False
        self.rebinder.commit(proposal)
        self.gain = gain
        if opts.damping and opts.lock_after:
            self.reversals += reversed_
            self.rebinder.locked |= self.reversals >= opts.lock_after
        self.last_dz = z_next - z
        self.z = z_next
        self.steps.append(_max_row_norm(x_next - x))
        self.x = x_next
        # stalled by damping or annealing: one more residual, then stop (converged only
        # if that residual says so)
        self.last_round = self.steps[-1] < opts.stall_ratio * tol
        return True


@dataclass
class _Proposal:
    surface: SurfacePoints
    frames: np.ndarray
    ok: np.ndarray
    d: np.ndarray
    stay: np.ndarray
    fallback: np.ndarray
    query: np.ndarray


class _Rebinder:
    """The rebinding of one refit: closest point on the target, displacement transported.

    Holds the binding state (surface points, frames, displacements) between rounds.
    :meth:`propose` computes a rebinding of given points without changing the state,
    :meth:`commit` makes it the state; :meth:`target` is a proposal's target z.
    """

    def __init__(self, refitter: GarmentRefitter, target_body: Mesh, rotations: np.ndarray,
                 warp: np.ndarray, d: np.ndarray, target_key: str | None = None):
        opts = refitter.options
        self.opts = opts
        self.body = target_body
        key = target_key or pose_key(target_body)
        self.proximity = _proximity(target_body, key)
        self.normals = _BODY_POSES.get(("normals", key, opts.normal_smoothing),
                                       lambda: smooth_normals(target_body, opts.normal_smoothing,
                                                              *_body_surface(target_body, key)))
        if opts.frame_field == "normals":
            field = None  # transport by the smallest rotation between normals alone
        elif opts.frame_field == "target":
            field = direction_field(target_body)  # the target's own smoothest field
            field = None if field is None else field.copy()  # cached: projected in place below
        else:
            # the source body's smooth field carried over by the per-vertex body rotations
            # (smooth, corresponds to the source's, and computed once per source pose)
            field = direction_field(refitter.source)
            field = None if field is None else apply_rotations(rotations, field)
        # field None: the body has no field (frames.direction_field logged why), normals it is
        if field is not None:
            field -= np.sum(field * self.normals, axis=1)[:, None] * self.normals
            unitize(field, 1e-300, out=field)
        self.field = field
        self.anchor_points = warp - d
        b = refitter.binding
        self.surface = SurfacePoints(b.triangle, b.bary, self.anchor_points, np.zeros(len(warp)), b.face)
        self.frames, self.ok = self._frames(self.surface)
        self.d = d
        self.last_query = self.anchor_points
        self.face_before = self.surface.face.copy()
        self.jump_floor = 1e-3 * refitter.bbox_diagonal
        self.cos_max_turn = np.cos(np.radians(opts.max_turn_deg))
        # loose vertices far from the body (a skirt hem) hang on a long lever arm: a small
        # slide of their closest point swings them by centimetres, so they hold on to their
        # warp binding more firmly than tight ones
        scale = opts.gap_scale * target_body.bbox_diagonal()
        self.anchor_w = (opts.anchor * (1.0 + np.linalg.norm(d, axis=1) / max(scale, 1e-300)))[:, None]
        self.fallbacks = 0
        self.refused = 0
        self.locked = np.zeros(len(warp), dtype=bool)  # vertices that keep their binding

    def _frames(self, surface: SurfacePoints):
        """Frames at surface points (only their normal column without a field)."""
        if self.field is None:
            n = interpolate_normals(surface, self.body, self.normals)
            frames = np.zeros((len(n), 3, 3))
            frames[:, :, 2] = n
            return frames, np.ones(len(n), dtype=bool)
        return frames_at(surface, self.body, self.normals, self.field)

    def _query(self, query: np.ndarray) -> SurfacePoints:
        """Closest points of ``query`` (n,3); locked vertices keep their binding unqueried."""
        if not self.locked.any():
            return self.proximity.query(query)
        active = np.flatnonzero(~self.locked)
        found = self.proximity.query(query[active])
        s = self.surface
        new = SurfacePoints(s.triangle.copy(), s.bary.copy(), s.point.copy(),
                            np.linalg.norm(query - s.point, axis=1), s.face.copy())
        for name in ("triangle", "bary", "point", "distance", "face"):
            getattr(new, name)[active] = getattr(found, name)
        return new

    def propose(self, x: np.ndarray) -> _Proposal:
        """Rebind points ``x`` (n,3): new surface points and displacements (state unchanged)."""
        opts, d, surface = self.opts, self.d, self.surface
        # (x - d) is where the binding point belongs for the current displacement
        query = (x - d + self.anchor_w * self.anchor_points) / (1.0 + self.anchor_w)
        new = self._query(query)
        frames, ok = self._frames(new)
        if self.field is None:
            new_d = rotate_between(self.frames[:, :, 2], frames[:, :, 2], d)
            fb = np.zeros(len(d), dtype=bool)
        else:
            new_d, fb = transport(d, self.frames, self.ok, frames, ok, opts.max_twist_deg)
        # refuse rebindings that cross a feature: a closest point that jumps much
        # farther than its query moved (across the body's medial axis, a hood between
        # head and shoulder), or one that turns the displacement sharply (over an ear)
        step, hop = query - self.last_query, new.point - surface.point
        moved, jump = row_lengths(step), row_lengths(hop)
        cos_turn = row_dots(new_d, d) / np.maximum(row_dots(d, d), 1e-300)
        stay = (jump > opts.max_jump_ratio * moved + self.jump_floor) | (cos_turn < self.cos_max_turn)
        # a binding flipping back to the face it had two rounds ago is a two-state
        # cycle (a vertex midway between two body parts): it keeps its current face
        if opts.refuse_flips:
            stay |= (new.face == self.face_before) & (new.face != surface.face)
        stay |= self.locked
        if stay.any():
            for name in ("triangle", "bary", "point", "face"):
                getattr(new, name)[stay] = getattr(surface, name)[stay]
            frames[stay], ok[stay], new_d[stay] = self.frames[stay], self.ok[stay], d[stay]
        return _Proposal(new, frames, ok, new_d, stay, fb & ~stay, query)

    @staticmethod
    def target(p: _Proposal) -> np.ndarray:
        """(n,3) the proposal's rebinding target z = binding point + displacement."""
        return p.surface.point + p.d

    def commit(self, p: _Proposal) -> None:
        """Make a proposal the binding state."""
        self.face_before = self.surface.face.copy()
        self.surface, self.frames, self.ok, self.d = p.surface, p.frames, p.ok, p.d
        self.last_query = p.query
        self.fallbacks += int(p.fallback.sum())
        self.refused += int((p.stay & ~self.locked).sum())


def refit(garment: Mesh | Sequence[Mesh], source_body: Mesh, target_body: Mesh,
          options: RefitOptions | None = None, tightness=None) -> RefitResult:
    """Refit a garment from ``source_body`` to ``target_body`` (one-off).

    For several targets, build one :class:`GarmentRefitter` and call its ``refit``: the
    binding and the factorisation are then done once.

    Parameters
    ----------
    garment : Mesh or sequence of Mesh
    source_body, target_body : Mesh
        Same connectivity.
    options : RefitOptions, optional
    tightness : (n,) float, optional

    Returns
    -------
    RefitResult
    """
    check_same_connectivity(source_body, target_body)
    return GarmentRefitter(garment, source_body, options, tightness).refit(target_body)
