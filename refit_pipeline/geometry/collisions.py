"""Post-process: move garment vertices out of the target body, smoothly.

The talk removed garment/body intersections with a proprietary cloth simulator; this is
our open replacement. Each round:

1. find garment vertices inside the target body (Embree ray parity, :mod:`.rays`) that
   were not inside the source body (a tucked belt stays tucked), and, for layer groups,
   outer-layer vertices that sank below the layer under them, measured on that layer's own
   surface over each vertex's source partner point (:mod:`.layers`);
2. give each offender a target just outside (closest body point + ``clearance`` along the
   body normal, or, for an outer-layer vertex, moved along the inner layer's normal to a
   clearance over it), with its weight boosted;
3. solve for the smallest affine-invariant change that moves them there: every other vertex
   is pulled to stay put (:meth:`.GarmentRefitter.stay_weights`: a layer group's with the
   normal tightness's weight), and the change spreads through the same energy the refit
   minimises, so the garment stays smooth instead of getting a per-vertex snap.

The rounds stop when no offender is left, or when the only ones left cannot be pushed
(squeezed between body parts, left for a simulator): their solve would move nothing.

The modified system L + diag(w), w boosted on the pinned vertices, differs from the
matrix of the stay weights only on the pinned diagonal, so it is solved with that factor (the
refit's, or the normal tightness's made with it)
through the Woodbury identity (:class:`PinnedUpdate`: one back-substitution per newly
pinned vertex, kept whole while the n × k columns fit in ``_COLUMNS_BYTES``, past that only
their k × k block on the pinned vertices, so memory stops growing with the garment). When
the back-substitutions a round needs would cost more than a factorisation (more than
``MAX_LOW_RANK`` new pins), the system is factored anew with every pin so far (sparse,
linear memory) and later pins update that factor. Conjugate gradients are not used: even
preconditioned with the refit's factor they need too many iterations at the boost that pins
vertices.

On the happy path (no vertex inside the target, no layer below another) the pass costs one
inside test: the target's ray scene is shared by every refit to the same pose
(:func:`.rays.body_rays`) and the source's inside test is only run when something is
inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .binding import BodyProximity, body_proximity
from .mesh import Mesh
from .rays import body_rays

#: back-substitutions a round may add to a factor's update; more: factor anew (where that is
#: cheaper: docs/BENCHMARKS.md, "Memory"). A count, not a timed choice, so a re-run gives the
#: same bytes
MAX_LOW_RANK = 24
_BLOCK_BYTES = 128 << 20  # back-substitutions solved together: an n x b block of at most this, dropped after use
#: the pinned columns A⁻¹U are kept while they fit in this: a solve is then one back-substitution
#: instead of two; past it memory stays bounded however large the garment (what it holds at
#: which size: docs/BENCHMARKS.md, "Figures behind code choices")
_COLUMNS_BYTES = 64 << 20

__all__ = ["IntersectionReport", "PinnedUpdate", "resolve_intersections"]


class PinnedUpdate:
    """Solves with ``A + diag(d)``, ``d`` nonzero on a growing set of pinned vertices.

    Woodbury with U = the identity's columns at the pinned vertices:
    ``(A + U D Uᵀ)⁻¹ b = x₀ - A⁻¹ U (D⁻¹ + S)⁻¹ Uᵀ x₀``, ``x₀ = A⁻¹ b``, S = Uᵀ A⁻¹ U the
    k × k block of A⁻¹ on the pinned vertices. S is kept and grown as vertices are pinned
    (their columns of A⁻¹ are solved in blocks of at most ``_BLOCK_BYTES``). While the
    columns Z = A⁻¹ U fit in ``_COLUMNS_BYTES`` they are kept and ``A⁻¹ U y = Z y``: one
    solve per call. Past that only their pinned rows are kept and ``A⁻¹ U y`` is one more
    solve with the sparse right-hand side ``U y``: memory k² floats plus one block, whatever n.

    Parameters
    ----------
    solver
        A factor of A with ``solve(rhs)`` for (n,) or (n, m) right-hand sides.
    n : int
        Unknowns.
    """

    def __init__(self, solver, n: int):
        self.solver = solver
        self.n = int(n)
        self.index: dict[int, int] = {}  # vertex -> row/column of S
        self.s = np.zeros((0, 0))
        self.columns: np.ndarray | None = np.zeros((self.n, 0))  # Z = A⁻¹ U, None once too large

    def _grow(self, idx: np.ndarray) -> None:
        new = [int(i) for i in idx if int(i) not in self.index]
        if not new:
            return
        k0 = len(self.index)
        for i in new:
            self.index[i] = len(self.index)
        k = len(self.index)
        s = np.zeros((k, k))
        s[:k0, :k0] = self.s
        rows = np.fromiter(self.index, dtype=np.int64, count=k)  # pinned vertices in S's order
        block = max(8, _BLOCK_BYTES // (8 * self.n))
        if self.columns is not None and 8 * self.n * k > _COLUMNS_BYTES:
            self.columns = None
        if self.columns is not None:
            self.columns = np.hstack([self.columns, np.zeros((self.n, len(new)))])
        for b in range(0, len(new), block):
            cols = new[b:b + block]
            e = np.zeros((self.n, len(cols)))
            e[cols, np.arange(len(cols))] = 1.0
            z = self.solver.solve(e).reshape(self.n, len(cols))
            j = k0 + b + np.arange(len(cols))
            s[:, j] = z[rows]
            s[j, :k0] = s[:k0, j].T
            if self.columns is not None:
                self.columns[:, j] = z
        self.s = 0.5 * (s + s.T)

    def solve(self, idx: np.ndarray, d: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solve ``(A + diag(d at idx)) x = rhs``.

        Parameters
        ----------
        idx : (k,) int
            Updated vertices (distinct).
        d : (k,) float
            Their added diagonal weights, > 0.
        rhs : (n,) or (n, m) float

        Returns
        -------
        Same shape as ``rhs``.
        """
        x0 = self.solver.solve(rhs)
        idx = np.asarray(idx, dtype=np.int64)
        if idx.size == 0:
            return x0
        self._grow(idx)
        pos = np.array([self.index[int(i)] for i in idx])
        c = self.s[np.ix_(pos, pos)] + np.diag(1.0 / np.asarray(d, dtype=np.float64))
        x0_2d = x0.reshape(self.n, -1)
        y = np.linalg.solve(0.5 * (c + c.T), x0_2d[idx])  # k x k, SPD; numpy's: scipy.linalg is slow to import
        if self.columns is not None:
            return (x0_2d - self.columns[:, pos] @ y).reshape(x0.shape)
        uy = np.zeros_like(x0_2d)
        uy[idx] = y
        return (x0_2d - self.solver.solve(uy).reshape(self.n, -1)).reshape(x0.shape)


@dataclass
class IntersectionReport:
    """What the post-pass did.

    Attributes
    ----------
    inside_before, inside_after : int
        Garment vertices inside the target body that were outside the source body.
    layer_before, layer_after : int
        Outer-layer vertices below the inner layer (layer groups only).
    rounds : int
    moved : int
        Vertices given a push target in any round.
    """

    inside_before: int
    inside_after: int
    layer_before: int
    layer_after: int
    rounds: int
    moved: int


def _layer_offenders(refitter, points: np.ndarray, clearance: float, max_push: float):
    """Outer-layer vertices less than half a clearance over their partner points on the layer
    under them (:mod:`.layers`): sunk into it by at most ``max_push``, at most ``max_push``
    beside the partner along it, and not under it in the source (a tucked-in layer stays tucked).

    Returns
    -------
    indices : (k,) int
    targets : (k,3) float
        Each one moved along the inner layer's normal at its partner point to a clearance
        over the layer there.
    """
    found, targets = [np.zeros(0, dtype=np.int64)], [np.zeros((0, 3))]
    for layer in refitter.layer_stack():
        h = layer.heights(points)
        # detect below half the clearance, lift to the full clearance: hysteresis, so a
        # lifted vertex is not flagged again by the solve's last fraction of a millimetre
        bad = (layer.paired & ~layer.tucked & (h.height < 0.5 * clearance) & (h.height >= -max_push)
               & (h.lateral <= max_push))
        found.append(layer.outer[bad])
        # straight up to the clearance: a lift onto the partner point would also move the
        # vertex along the layer, by up to max_push, in the frames where it is flagged
        targets.append(points[layer.outer[bad]] + (clearance - h.height[bad])[:, None] * h.normal[bad])
    return np.concatenate(found), np.concatenate(targets)


def update_pinned(update: "PinnedUpdate", base_pinned: np.ndarray) -> np.ndarray:
    """(n,) bool: vertices whose back-substitution ``update`` holds, or that its factor includes."""
    held = base_pinned.copy()
    if update.index:
        held[np.fromiter(update.index, dtype=np.int64)] = True
    return held


def resolve_intersections(refitter, points: np.ndarray, target_body: Mesh, *, clearance: float | None = None,
                          rounds: int = 6, boost: float = 1000.0,
                          max_push_ratio: float = 5.0,
                          proximity: BodyProximity | None = None) -> tuple[np.ndarray, IntersectionReport]:
    """Push refit garment vertices out of the target body (and outer layers above inner ones).

    Parameters
    ----------
    refitter : GarmentRefitter
        The refitter that produced ``points`` (its system matrix and factor are reused).
    points : (n,3) float
        Refit positions (``RefitResult.points``).
    target_body : Mesh
    clearance : float, optional
        Distance kept from the body (and between layers); default 0.15 % of the target's
        bounding-box diagonal (about 3 mm on a 1.8 m character).
    rounds : int
        Detect/push/solve rounds.
    boost : float
        Weight multiplier of pushed vertices relative to their tightness.
    max_push_ratio : float
        Longest push, in clearances, for a vertex caught where body parts interpenetrate.
    proximity : BodyProximity, optional
        Closest-point index of ``target_body`` if the caller has one (the refit does).

    Returns
    -------
    points : (n,3) float
    report : IntersectionReport
    """
    if refitter.solver is None:
        raise ValueError("resolve_intersections needs a relaxation refitter (mode 'full' or 'relax')")
    if clearance is None:
        clearance = 1.5e-3 * target_body.bbox_diagonal()
    max_push = max_push_ratio * clearance
    x = np.array(points, dtype=np.float64)
    rays = body_rays(target_body)
    inside = rays.inside(x)
    single = len(refitter.garment_sizes) < 2
    if single and not inside.any():  # the happy path: nothing to detect against the source
        return x, IntersectionReport(0, 0, 0, 0, 0, 0)
    proximity = body_proximity(target_body, proximity)
    tri_normals = target_body.triangle_normals()
    m = refitter.mass
    stay, base = refitter.stay_weights()
    pinned = np.zeros(len(x), dtype=bool)
    push = np.zeros_like(x)
    solves = _PushSolves(refitter, len(x), stay, base)
    before = after = layer_before = layer_after = None
    done = 0
    for k in range(rounds + 1):
        if k:
            inside = rays.inside(x)
        if inside.any():  # tucked-in vertices (inside the source too) stay; asked only now
            inside &= ~refitter.inside_source()
        lay_idx, lay_y = _layer_offenders(refitter, x, clearance, max_push)
        if before is None:
            before, layer_before = int(inside.sum()), int(lay_idx.size)
        after, layer_after = int(inside.sum()), int(lay_idx.size)
        if done == rounds or (not inside.any() and lay_idx.size == 0):
            break
        y, idx = _push_targets(x, inside, lay_idx, lay_y, rays, proximity, tri_normals, clearance, max_push)
        moved_now = np.zeros(len(x), dtype=bool)
        moved_now[idx] = True
        moved_now[lay_idx] = True
        if not moved_now.any():
            # only vertices left for a simulator: the solve would move nothing (δ = 0), and
            # every further round would find the same
            break
        done += 1
        push[moved_now] = y[moved_now] - x[moved_now]
        pinned |= moved_now
        # solve (L + W) δ = W (y - x): pinned vertices go to their target (earlier pushes
        # are held: δ = 0 pulls them to stay), every other vertex is pulled to stay
        w = stay.copy()
        w[pinned] = boost * m[pinned]
        goal = np.where(moved_now[:, None], push, 0.0)
        x = x + solves.solve(w, pinned, w[:, None] * goal)
    report = IntersectionReport(before, after, layer_before, layer_after, done, int(pinned.sum()))
    return x, report


def _push_targets(x, inside, lay_idx, lay_y, rays, proximity, tri_normals, clearance, max_push):
    """One round's push targets: offenders inside the body out along the normal of their
    closest point, outer-layer offenders to ``lay_y`` (k,3), a clearance over the inner layer.

    Returns
    -------
    y : (n,3) float
        The targets (``x`` where nothing is pushed).
    idx : (k,) int
        The vertices inside the body that are pushed: those squeezed between body parts
        beyond ``max_push`` are left out, and stay where they are.
    """
    y = x.copy()
    idx = np.flatnonzero(inside)
    if idx.size:
        cp = proximity.query(x[idx])
        n = tri_normals[cp.triangle]
        y[idx] = cp.point + clearance * n
        # where that is still inside (interpenetrating body parts), leave along the
        # same normal to the first crossing after which the point is outside
        still = rays.inside(y[idx])
        if still.any():
            ex, ok = rays.exits(x[idx][still], n[still], clearance)
            sub = idx[still]
            # exits through a whole limb would drag the garment by centimetres: a
            # vertex squeezed between two body parts is left for a simulator
            ok &= np.linalg.norm(ex - x[sub], axis=1) <= max_push
            y[sub[ok]] = ex[ok]
            keep = sub[~ok]
            y[keep] = x[keep]
            idx = np.setdiff1d(idx, keep)
    y[lay_idx] = lay_y
    return y, idx


class _PushSolves:
    """The post-pass's solves with a growing set of pinned vertices.

    Each is a low-rank update (:class:`PinnedUpdate`) of the current factor: at first the
    one of the stay weights (:meth:`.GarmentRefitter.stay_weights`). When a round brings more than ``MAX_LOW_RANK`` new pins, the
    back-substitutions would cost more than a factorisation, so the system is factored anew
    with every pin so far, and later pins update that factor.
    """

    def __init__(self, refitter, n: int, stay: np.ndarray, factor):
        self.refitter = refitter
        self.base_w = stay  # the diagonal the current factor was built with
        self.base_pinned = np.zeros(n, dtype=bool)  # pins inside that factor
        self.update = PinnedUpdate(factor, n)

    def solve(self, w: np.ndarray, pinned: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """δ (n,3) solving (L + diag(w)) δ = ``rhs``, ``w`` differing from the stay weights on ``pinned`` (n,) bool."""
        if np.count_nonzero(pinned & ~update_pinned(self.update, self.base_pinned)) > MAX_LOW_RANK:
            # a new factor with every pin so far is cheaper than that many back-substitutions
            self.update = PinnedUpdate(self.refitter.factor(w), len(w))
            self.base_w, self.base_pinned = w, pinned.copy()
        pin = np.flatnonzero(pinned & ~self.base_pinned)
        return self.update.solve(pin, w[pin] - self.base_w[pin], rhs)
