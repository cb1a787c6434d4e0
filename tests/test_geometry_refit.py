import numpy as np
import pytest

from refit_pipeline import GarmentRefitter, Mesh, RefitOptions, refit
from refit_pipeline.errors import ConnectivityMismatchError, InputError
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.binding import closest_points
from refit_pipeline.geometry.stencils import one_ring_stencils
from refit_pipeline.geometry.metrics import signed_gaps

from geometry_fixtures import band_garment, body_sphere, flat_patch, fold_over_garment, random_rotation

BODY = body_sphere(32, 16)
# the loop alone, for properties of the relaxation that the intersection post-pass would mask
LOOP = RefitOptions(resolve_intersections=False)


def _tol(mesh: Mesh) -> float:
    return 1e-6 * mesh.bbox_diagonal()


@pytest.mark.parametrize("mode", ["full", "relax", "warp"])
def test_identity_refit_returns_the_input(mode):
    g = band_garment()
    r = refit(g, BODY, BODY.with_points(BODY.points.copy()), RefitOptions(mode=mode))
    assert np.abs(r.points - g.points).max() < _tol(g)
    assert r.converged


@pytest.mark.parametrize("seed", [0, 1])
def test_rigid_motion_moves_the_garment_rigidly(seed):
    rng = np.random.default_rng(seed)
    rot, shift = random_rotation(rng), rng.normal(size=3) * 3
    g = band_garment(twist=0.4)
    r = refit(g, BODY, BODY.with_points(BODY.points @ rot.T + shift))
    assert np.abs(r.points - (g.points @ rot.T + shift)).max() < _tol(g)


def test_affine_body_change_gives_the_affine_garment_change():
    # a garment lying on the body surface (zero gap): every stage commutes with affine maps
    rng = np.random.default_rng(5)
    g = band_garment(gap=0.0, n_around=50)
    on_body = closest_points(BODY, g.points).point
    g = g.with_points(on_body)
    a = np.eye(3) + 0.25 * rng.normal(size=(3, 3))
    target = BODY.with_points(BODY.points @ a.T + [0.5, -1, 2])
    r = refit(g, BODY, target, LOOP)  # the post-pass's clearance is not affine
    expected = g.points @ a.T + [0.5, -1, 2]
    assert np.abs(r.points - expected).max() < 1e-6 * np.linalg.norm(np.ptp(expected, 0))


@pytest.mark.parametrize("scale", [0.7, 1.5])
def test_gap_to_the_body_is_kept_on_a_scaled_body(scale):
    g = band_garment(gap=0.04)
    target = BODY.with_points(BODY.points * scale)
    r = refit(g, BODY, target)
    gap_src = closest_points(BODY, g.points).distance
    gap_dst = closest_points(target, r.points).distance
    assert np.abs(gap_dst - gap_src).mean() < 0.05 * gap_src.mean()
    assert r.converged


def _inflated(body: Mesh, amount: float) -> Mesh:
    return body.with_points(body.points + amount * body.vertex_normals())


def test_gap_kept_on_an_inflated_stretched_body():
    g = band_garment(gap=0.05, twist=0.3)
    target = _inflated(BODY.with_points(BODY.points * [1.3, 0.9, 1.1]), 0.1)
    r = refit(g, BODY, target)
    gap_src = closest_points(BODY, g.points).distance
    gap_dst = closest_points(target, r.points).distance
    assert np.abs(gap_dst - gap_src).mean() < 0.1 * gap_src.mean()
    assert np.all(np.isfinite(r.points))


def _signed_gap(body, pts):
    return signed_gaps(body, pts)[0]


def test_outer_layer_stays_outside_inner_layer():
    inner = band_garment(gap=0.03, n_around=44, n_down=12, name="shirt")
    outer = band_garment(gap=0.06, n_around=37, n_down=9, y_range=(-0.4, 0.4), name="jacket")
    target = BODY.with_points(BODY.points * [1.25, 0.85, 0.9])
    refitter = GarmentRefitter([inner, outer], BODY, LOOP)  # the clusters keep the layers apart
    r = refitter.refit(target)
    shirt, jacket = r.garment_points
    assert shirt.shape == inner.points.shape and jacket.shape == outer.points.shape
    # every jacket vertex sits farther from the body than the shirt vertices under it
    gi, cp_in = signed_gaps(target, shirt)
    go, cp_out = signed_gaps(target, jacket)
    nearest = np.argmin(np.linalg.norm(cp_out[:, None] - cp_in[None], axis=2), axis=1)
    assert np.all(go > gi[nearest] + 0.01)


def test_fold_over_stays_folded():
    cuff = fold_over_garment()
    target = BODY.with_points(BODY.points * [0.8, 1.2, 0.8])
    r = refit(cuff, BODY, target, LOOP)  # the clusters keep the fold
    n_around, n_down, n_fold = 36, 8, 4
    gaps = _signed_gap(target, r.points).reshape(n_down + n_fold, n_around)
    # the folded-back rows (outer sheet) stay above the bottom rows of the leg (inner sheet)
    assert np.all(gaps[n_down:].min(axis=1) > gaps[n_down - n_fold:n_down].max(axis=1) + 0.01)


def test_refitter_reuses_preparation_for_many_targets():
    g = band_garment()
    targets = [BODY.with_points(BODY.points * s) for s in ([1.2, 1, 1], [1, 0.8, 1.1], [0.9, 0.9, 0.9])]
    refitter = GarmentRefitter(g, BODY)
    solver = refitter.solver
    batch = [refitter.refit(t) for t in targets]
    assert refitter.solver is solver  # one factorisation for every target
    for t, res in zip(targets, batch):
        np.testing.assert_allclose(res.points, refit(g, BODY, t).points, atol=1e-12)
        assert res.converged and res.iterations <= 25


def test_modes_differ_and_warp_is_the_first_stage():
    g = band_garment(twist=0.5)
    target = BODY.with_points(BODY.points * [1.3, 0.8, 1.0])
    warp = refit(g, BODY, target, RefitOptions(mode="warp"))
    full = refit(g, BODY, target)
    assert warp.iterations == 0 and full.iterations > 0
    np.testing.assert_allclose(full.warp_points, warp.points)
    assert np.abs(full.points - warp.points).max() > 1e-6


def _turn_about_y(points: np.ndarray, ang) -> np.ndarray:
    """Rotate points about the y axis by ``ang`` (radians; one angle per point or one for all)."""
    ang = np.broadcast_to(np.asarray(ang, dtype=float).reshape(-1), (len(points),))
    c, s = np.cos(ang), np.sin(ang)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    return np.stack([x * c - z * s, y, x * s + z * c], axis=1)


def test_warp_includes_the_in_plane_twist():
    # The in-plane twist is the body's turn about its own normal. A closest-point displacement
    # runs along the normal, where that turn changes nothing, so the twist only shows where a
    # displacement has a tangential part: over an open edge of the body (a neck or wrist hole).
    # A flat patch (normal +y) turned 25 degrees in its plane, a flap of garment hanging over its
    # edge: the flap must turn with it, rigidly. Aligning normals alone leaves it where it was
    # (0.17 off here), as does no rotation at all.
    patch = flat_patch(np.linspace(-1, 1, 11), np.linspace(-1, 1, 11))
    flap = flat_patch(np.linspace(0.6, 1.4, 9), np.linspace(-0.5, 0.5, 6), y=0.05, name="flap")
    ang = np.radians(25)
    w = refit(flap, patch, patch.with_points(_turn_about_y(patch.points, ang)), RefitOptions(mode="warp"))
    assert np.abs(w.points - _turn_about_y(flap.points, ang)).max() < 1e-9


def test_warp_follows_a_body_twisting_about_its_axis():
    # a sphere twisted about y, more with height: a band around it twists along (its bound
    # points do; its displacements run along the normals, so this does not see the in-plane
    # twist: test_warp_includes_the_in_plane_twist does)
    ang = np.radians(25)
    twisted = _turn_about_y(BODY.points, BODY.points[:, 1] * ang)
    g = band_garment(gap=0.05)
    w = refit(g, BODY, BODY.with_points(twisted), RefitOptions(mode="warp"))
    # compared with twisting the garment analytically (the band is thin in y); unrotated
    # displacements are 0.015 off
    assert np.abs(w.points - _turn_about_y(g.points, g.points[:, 1] * ang)).max() < 0.01


def test_bad_inputs_are_clear_errors():
    g = band_garment()
    with pytest.raises(ConnectivityMismatchError):
        refit(g, BODY, body_sphere(30, 16))
    with pytest.raises(InputError, match="tightness"):
        GarmentRefitter(g, BODY, tightness=np.ones(3))
    with pytest.raises(InputError, match="tightness"):
        GarmentRefitter(g, BODY, tightness=-np.ones(g.n_vertices))
    with pytest.raises(ValueError, match="mode"):
        RefitOptions(mode="magic")


def test_bad_options_are_a_usage_error_that_is_also_a_value_error():
    from refit_pipeline.errors import EXIT_USAGE, ConfigError, exit_code_of
    from refit_pipeline.errors import OptionsError

    for bad in ({"mode": "magic"}, {"tolerance": 0.0}, {"frame_field": "up"}, {"normal_tightness": 0.5}):
        with pytest.raises(OptionsError) as caught:
            RefitOptions(**bad)
        assert isinstance(caught.value, ConfigError) and isinstance(caught.value, ValueError)
        assert exit_code_of(caught.value) == EXIT_USAGE


def test_the_intersection_post_pass_is_on_by_default():
    assert RefitOptions().resolve_intersections
    assert refit(band_garment(), BODY, BODY.with_points(BODY.points * 1.1)).intersections is not None


def test_output_finite_under_extreme_targets():
    g = band_garment()
    rng = np.random.default_rng(9)
    for target in (BODY.with_points(BODY.points * 1e-3), BODY.with_points(BODY.points * 1e3),
                   BODY.with_points(BODY.points + rng.normal(scale=0.2, size=BODY.points.shape))):
        r = refit(g, BODY, target, RefitOptions(max_iterations=10))
        assert np.all(np.isfinite(r.points))


def test_tightness_weights_low_lets_the_garment_smooth_more():
    rng = np.random.default_rng(4)
    g = band_garment(gap=0.05)
    bumpy = BODY.with_points(BODY.points + rng.normal(scale=0.02, size=BODY.points.shape))
    tight = refit(g, BODY, bumpy, LOOP, tightness=np.full(g.n_vertices, 10.0))
    loose = refit(g, BODY, bumpy, LOOP, tightness=np.full(g.n_vertices, 0.05))
    dist_tight = np.linalg.norm(tight.points - tight.warp_points, axis=1).mean()
    dist_loose = np.linalg.norm(loose.points - loose.warp_points, axis=1).mean()
    assert dist_loose > dist_tight


def test_transport_follows_frames_and_falls_back_at_singular_spins():
    from refit_pipeline.geometry.frames import rotation_between, transport

    rng = np.random.default_rng(2)
    n = np.array([[0.0, 0.0, 1.0]] * 2)
    f_from = np.stack([np.eye(3)] * 2)
    # point 0: frame twisted 10° about the normal (a smooth field): the twist is applied
    # point 1: frame spun 120° (next to a singularity): only the normal alignment is used
    f_to = np.stack([rotation_z(10), rotation_z(120)])
    d = rng.normal(size=(2, 3))
    ok = np.ones(2, bool)
    moved, fb = transport(d, f_from, ok, f_to, ok, max_twist_deg=30)
    np.testing.assert_allclose(moved[0], rotation_z(10) @ d[0], atol=1e-12)
    np.testing.assert_allclose(moved[1], d[1], atol=1e-12)  # normals equal: no rotation
    assert list(fb) == [False, True]
    r = rotation_between(n, np.array([[1.0, 0, 0], [0, -1.0, 0]]))
    np.testing.assert_allclose(r @ [0, 0, 1.0], [[1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_rotate_between_turns_vectors_as_the_rotation_matrices_do():
    from refit_pipeline.geometry.frames import apply_rotations, rotate_between, rotation_between

    rng = np.random.default_rng(5)
    a = rng.normal(size=(200, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = a + 0.3 * rng.normal(size=a.shape)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[:3] = -a[:3]  # antiparallel: a half turn
    b[3:6] = a[3:6]  # equal: no turn
    v = rng.normal(size=a.shape)
    turned = rotate_between(a, b, v)
    np.testing.assert_allclose(turned, apply_rotations(rotation_between(a, b), v), atol=1e-13)
    np.testing.assert_allclose(rotate_between(a, b, a), b, atol=1e-13)  # a goes to b
    np.testing.assert_allclose(np.linalg.norm(turned, axis=1), np.linalg.norm(v, axis=1), rtol=1e-13)
    np.testing.assert_array_equal(turned[3:6], v[3:6])


def rotation_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_whole_body_coverage_crosses_field_singularities_sanely():
    # a garment covering the whole sphere meets every singularity of the frame field
    shell = body_sphere(40, 20, radii=(1.05, 1.05, 1.05))
    shell = Mesh(shell.points, shell.face_vertex_counts, shell.face_vertex_indices, name="shell")
    rng = np.random.default_rng(7)
    rot = random_rotation(rng)
    target = BODY.with_points((BODY.points * [1.2, 0.8, 1.0]) @ rot.T)
    r = refit(shell, BODY, target)
    assert np.all(np.isfinite(r.points))
    gap = closest_points(target, r.points).distance
    assert np.abs(gap - 0.05).max() < 0.02
    assert r.converged


def test_normal_tightness_keeps_the_gap_where_the_body_changes_within_the_relax_length():
    # lobes 8 around the equator: the body changes shape over less than the relaxation
    # length, so smoothing the garment's layout over it also smooths away its gap
    g = band_garment(gap=0.05, n_around=64, n_down=16)
    p = BODY.points
    lobes = 1.0 + 0.06 * np.cos(8 * np.arctan2(p[:, 2], p[:, 0]))
    target = BODY.with_points(p * lobes[:, None])
    gap_src = closest_points(BODY, g.points).distance
    errors, distortion = {}, {}
    for kappa in (1.0, 16.0):
        opts = RefitOptions(relax_length=0.15, normal_tightness=kappa, resolve_intersections=False)
        r = refit(g, BODY, target, opts)
        assert r.converged and np.all(np.isfinite(r.points))
        errors[kappa] = np.abs(closest_points(target, r.points).distance - gap_src).mean()
        distortion[kappa] = affine_residuals(g.points, r.points, one_ring_stencils(g)).mean()
    warp = refit(g, BODY, target, RefitOptions(mode="warp")).points
    warp_distortion = affine_residuals(g.points, warp, one_ring_stencils(g)).mean()
    assert errors[16.0] < 0.5 * errors[1.0], errors
    # following the lobes is distortion to this measure, yet the layout stays smoother
    # than the warp's
    assert distortion[1.0] < distortion[16.0] < warp_distortion, (distortion, warp_distortion)


def test_a_locked_vertex_keeps_the_target_it_had():
    """Locking (a vertex whose target kept reversing: no fixed point nearby) stops its target
    where it is; the rest of the garment still rebinds around it."""
    from refit_pipeline.geometry.refitter import _Rebinder, _RelaxRebindLoop, vertex_rotations

    g = band_garment()
    rng = np.random.default_rng(3)
    target = BODY.with_points(BODY.points + rng.normal(scale=0.05, size=BODY.points.shape))
    # loose (4 rounds); one reach everywhere, so the rounds do not hang on the reach rule
    refitter = GarmentRefitter(g, BODY, RefitOptions(gap_reach=0),
                               tightness=np.full(g.n_vertices, 0.01))
    rotations = vertex_rotations(BODY, target)
    z, d = refitter.warp(target, rotations)
    tol = refitter.options.tolerance * refitter.bbox_diagonal
    rebinder = _Rebinder(refitter, target, rotations, z, d)
    loop = _RelaxRebindLoop(refitter, rebinder, z, tol)
    assert loop.round()
    held = np.arange(0, g.n_vertices, 7)
    loop.gain[held] = 0.25  # as if they had reversed: the next round takes them part way
    assert loop.round()
    rebinder.locked[held] = True  # ...and then they lock, short of their binding's target
    kept, before = loop.z[held].copy(), loop.z.copy()
    while loop.round():
        pass
    assert len(loop.steps) >= 4  # rounds after the lock
    np.testing.assert_array_equal(loop.z[held], kept)
    free = np.setdiff1d(np.arange(g.n_vertices), held)
    assert np.abs(loop.z[free] - before[free]).max() > 0.1 * tol  # the others did rebind
    assert loop.residual < tol and np.all(np.isfinite(loop.x))


def test_looseness_makes_the_reach_a_smooth_max_of_the_length_and_the_gap():
    from refit_pipeline.geometry.refitter import LOOSENESS_SHARPNESS, looseness

    ell, gaps = 0.2, np.array([0.0, 0.1, 0.2, 0.6, 2.0])
    for gap_reach in (1.0, 1.5):
        reach = ell * looseness(gaps, ell, gap_reach) ** -0.25  # at tightness 1
        p = LOOSENESS_SHARPNESS
        np.testing.assert_allclose(reach ** p, ell ** p + (gap_reach * gaps) ** p, rtol=1e-12)
        assert reach[0] == ell and np.all(reach >= np.maximum(ell, gap_reach * gaps))
    assert np.array_equal(looseness(gaps, ell, gap_reach=0), np.ones(5))


def test_looseness_scales_the_layout_and_the_gap_tightness_alike():
    ell = RefitOptions().relax_length * BODY.bbox_diagonal()
    for gap, scale in ((0.1 * ell, (1 - 1e-4, 1.0)), (3 * ell, (0.0, 0.2))):  # hugging the body; standing off it
        g = band_garment(gap=gap)
        off = GarmentRefitter(g, BODY, RefitOptions(gap_reach=0))
        on = GarmentRefitter(g, BODY, RefitOptions())
        ratio = on.mass / off.mass
        assert scale[0] <= ratio.min() and ratio.max() <= scale[1], (gap / ell, ratio.min(), ratio.max())
        np.testing.assert_allclose(on.normal_mass, on.options.normal_tightness * on.mass, rtol=1e-15)


def _patch(x: float, n: int = 4, half: float = 0.3) -> Mesh:
    """An n×n quad grid in the plane at ``x``, facing along x."""
    ys, zs = np.meshgrid(np.linspace(-half, half, n), np.linspace(-half, half, n), indexing="ij")
    pts = np.stack([np.full(n * n, x), ys.ravel(), zs.ravel()], axis=1)
    faces = [k for i in range(n - 1) for j in range(n - 1)
             for k in (i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j)]
    return Mesh(pts, [4] * (n - 1) ** 2, faces, name="patch")


def test_a_kept_binding_holds_each_vertex_to_the_body_part_of_the_first_pose():
    """Between two body parts the closest one changes with a small move of the garment: bound
    per pose the warp jumps with the part; bound where the first pose binds it moves as the
    garment does."""
    left, right = body_sphere(16, 8, center=(-1.2, 0, 0)), body_sphere(16, 8, center=(1.2, 0, 0))
    body = Mesh.concatenate([left, right])
    lift = np.where(np.arange(body.n_vertices)[:, None] < left.n_vertices, [0.0, 0.2, 0.0], 0.0)
    target = body.with_points(body.points + lift)  # the left part rises, the right stays
    poses = [_patch(-0.01), _patch(0.01)]  # nearer the left part, then nearer the right
    warp = RefitOptions(mode="warp")
    fresh = [GarmentRefitter(p, body, warp).refit(target).points for p in poses]
    np.testing.assert_allclose(fresh[1] - fresh[0], np.tile([0.02, -0.2, 0.0], (16, 1)), atol=1e-9)
    first = GarmentRefitter(poses[0], body, warp)
    second = GarmentRefitter(poses[1], body, warp, binding=first.binding)
    assert np.array_equal(second.binding.triangle, first.binding.triangle)
    kept = second.refit(target).points
    np.testing.assert_allclose(kept - fresh[0], np.tile([0.02, 0.0, 0.0], (16, 1)), atol=1e-9)


def test_a_kept_binding_is_the_closest_point_binding_when_body_and_garment_move_rigidly():
    g = band_garment()
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved_body, moved_g = BODY.with_points(BODY.points @ rot.T + 0.3), g.with_points(g.points @ rot.T + 0.3)
    target = BODY.with_points(BODY.points * [1.2, 1.0, 0.9])
    first = GarmentRefitter(g, BODY)
    kept = GarmentRefitter(moved_g, moved_body, binding=first.binding)
    fresh = GarmentRefitter(moved_g, moved_body)
    np.testing.assert_array_equal(kept.binding.triangle, fresh.binding.triangle)
    np.testing.assert_allclose(kept.binding.distance, fresh.binding.distance, atol=1e-12)
    moved_target = target.with_points(target.points @ rot.T + 0.3)
    np.testing.assert_allclose(kept.refit(moved_target).points, fresh.refit(moved_target).points, atol=1e-9)
    with pytest.raises(InputError, match="a binding of"):
        GarmentRefitter(band_garment(n_around=20), BODY, binding=first.binding)
