"""Weight transfer, harmonic inpainting and LBS of the geometry core (no pxr)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_fixtures import band_garment, body_sphere
from scipy.spatial import Delaunay

from refit_pipeline import Mesh
from refit_pipeline.errors import InputError
from refit_pipeline.geometry.skinning import (
    BodySkin,
    SkinWeights,
    TransferOptions,
    cotan_laplacian,
    harmonic_fill,
    limit_influences,
    linear_blend_skinning,
    screened_smoothing,
    transfer_weights,
    unpose,
)


def _irregular_disc(rng, n=300):
    """A planar, irregular Delaunay triangulation of the unit square (boundary = hull)."""
    inner = rng.uniform(0.05, 0.95, size=(n, 2))
    edge = np.linspace(0, 1, 12, endpoint=False)
    ring = np.concatenate([np.stack([edge, 0 * edge], 1), np.stack([1 + 0 * edge, edge], 1),
                           np.stack([1 - edge, 1 + 0 * edge], 1), np.stack([0 * edge, 1 - edge], 1)])
    xy = np.concatenate([ring, inner])
    tri = Delaunay(xy).simplices
    pts = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
    return Mesh(pts, np.full(len(tri), 3), tri.reshape(-1), name="disc"), len(ring)


def test_harmonic_fill_reproduces_linear_functions_on_an_irregular_planar_mesh():
    # the cotan Laplacian has linear precision: boundary values of a linear function
    # must be filled in exactly, however irregular the triangles
    rng = np.random.default_rng(3)
    mesh, n_ring = _irregular_disc(rng)
    xy = mesh.points[:, :2]
    exact = np.stack([0.2 + 0.5 * xy[:, 0] - 0.3 * xy[:, 1], 1.0 - xy[:, 0]], axis=1)
    known = np.zeros(mesh.n_vertices, dtype=bool)
    known[:n_ring] = True
    values = np.where(known[:, None], exact, 7.0)  # garbage in the unknown rows
    filled = harmonic_fill(cotan_laplacian(mesh), values, known)
    assert np.abs(filled - exact).max() < 1e-10
    assert np.array_equal(filled[known], exact[known])


def test_harmonic_fill_of_a_strip_is_the_linear_ramp_between_its_fixed_ends():
    # a 1-D ramp on a quad strip (fan-triangulated): ends fixed to 0 and 1
    n = 11
    x = np.linspace(0, 1, n)
    pts = np.concatenate([np.stack([x, 0 * x, 0 * x], 1), np.stack([x, 0 * x + 0.1, 0 * x], 1)])
    faces = [[i, i + 1, n + i + 1, n + i] for i in range(n - 1)]
    mesh = Mesh(pts, [4] * len(faces), np.ravel(faces), name="strip")
    known = np.isin(np.arange(2 * n), [0, n, n - 1, 2 * n - 1])
    values = np.zeros((2 * n, 1))
    values[[n - 1, 2 * n - 1]] = 1.0
    filled = harmonic_fill(cotan_laplacian(mesh), values, known)
    assert np.allclose(filled[:, 0], np.concatenate([x, x]), atol=1e-12)


def test_cotan_laplacian_is_symmetric_semidefinite_with_constants_in_its_kernel():
    mesh = band_garment()
    k = cotan_laplacian(mesh)
    assert abs(k - k.T).max() < 1e-12
    assert np.abs(k @ np.ones(mesh.n_vertices)).max() < 1e-10
    x = np.random.default_rng(0).normal(size=mesh.n_vertices)
    assert x @ (k @ x) > 0


def test_limit_influences_clamps_cuts_and_normalises():
    w = np.array([[0.5, -0.2, 0.3, 0.1, 0.1], [0.0, 0.0, 2.0, 0.0, 0.0]])
    s = limit_influences(w, 2)
    assert s.indices.tolist() == [[0, 2], [2, 0]]
    assert np.allclose(s.weights, [[0.625, 0.375], [1.0, 0.0]])
    assert (s.weights >= 0).all() and np.allclose(s.weights.sum(1), 1)


def test_limit_influences_drops_round_off_tails_but_keeps_each_rows_largest():
    from refit_pipeline.geometry.skinning import MIN_INFLUENCE

    w = np.array([[0.7, 0.3, 1e-39, 2e-39], [0.5, 0.5 - 1e-9, 1e-9, 0.0], [1e-8, 3e-9, 0.0, 0.0]])
    s = limit_influences(w, 4)
    assert s.indices[0].tolist() == [0, 1, 0, 0] and np.allclose(s.weights[0], [0.7, 0.3, 0, 0])
    assert s.weights[1, 2] == 0 and s.indices[1, 2] == 0  # a 1e-9 influence is none
    assert s.indices[2, 0] == 0 and s.weights[2].tolist() == [1.0, 0, 0, 0]  # a row of tails keeps its largest
    assert ((s.weights == 0) | (s.weights >= MIN_INFLUENCE)).all()


def test_limit_influences_on_the_used_joints_columns_only_selects_the_same():
    rng = np.random.default_rng(3)
    full = np.zeros((400, 40))
    used = np.sort(rng.choice(40, 9, replace=False))
    full[:, used] = rng.random((400, 9)) ** 6 * (rng.random((400, 9)) < 0.6)  # rows with 1 to 9 influences
    full[np.arange(400), used[rng.integers(0, 9, 400)]] += 0.01
    for k in (1, 4, 12):  # fewer, and more, slots than used joints
        a, b = limit_influences(full, k), limit_influences(full[:, used], k, joints=used)
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_array_equal(a.weights, b.weights)


def _random_transforms(rng, n_joints):
    out = np.tile(np.eye(4), (n_joints, 1, 1))
    for j in range(n_joints):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        out[j, :3, :3] = q
        out[j, 3, :3] = rng.normal(size=3)
    return out


def test_unpose_inverts_linear_blend_skinning():
    rng = np.random.default_rng(1)
    n, n_joints = 500, 6
    pts = rng.normal(size=(n, 3))
    idx = np.stack([rng.choice(n_joints, 3, replace=False) for _ in range(n)])
    w = rng.uniform(0.1, 1, size=(n, 3))
    skin = SkinWeights(idx, w / w.sum(1, keepdims=True))
    xf = _random_transforms(rng, n_joints)
    posed = linear_blend_skinning(pts, skin, xf)
    assert np.abs(posed - pts).max() > 0.5  # the pose really moves the points
    assert np.abs(unpose(posed, skin, xf) - pts).max() < 1e-9


def test_lbs_with_one_influence_is_the_rigid_transform_row_vector_convention():
    rng = np.random.default_rng(2)
    xf = _random_transforms(rng, 1)
    pts = rng.normal(size=(10, 3))
    skin = SkinWeights(np.zeros((10, 1), dtype=int), np.ones((10, 1)))
    homog = np.concatenate([pts, np.ones((10, 1))], axis=1) @ xf[0]
    assert np.allclose(linear_blend_skinning(pts, skin, xf), homog[:, :3])


def _side_skin(body: Mesh, blend: float = 0.4) -> BodySkin:
    """Two joints: 0 on the body's -x side, 1 on +x, blended across |x| < blend / 2."""
    x = body.points[:, 0]
    right = np.clip(0.5 + x / blend, 0, 1)
    return BodySkin(np.tile([0, 1], (body.n_vertices, 1)), np.stack([1 - right, right], 1), 2, name="sphere")


def test_matched_vertices_take_the_barycentric_blend_of_the_body_weights():
    body = body_sphere(48, 24)
    skin = _side_skin(body)
    garment = band_garment(gap=0.02, n_around=64, n_down=8)
    res = transfer_weights(garment, body, skin, TransferOptions(smoothing_ratio=0))  # the match alone
    assert res.matched.all()
    from refit_pipeline.geometry.binding import BodyProximity

    hit = BodyProximity(body).query(garment.points)
    expect = np.einsum("nk,nkj->nj", hit.bary, skin.matrix().toarray()[body.triangles[hit.triangle]])
    got = res.skin.matrix(2).toarray()
    assert np.abs(got - expect).max() < 1e-9
    assert np.allclose(got.sum(1), 1)


def _strip(n_along: int, n_across: int = 3, length: float = 1.0, width: float = 0.1) -> Mesh:
    """A planar quad strip along x in [0, length]."""
    x, y = np.meshgrid(np.linspace(0, length, n_along + 1), np.linspace(0, width, n_across + 1), indexing="ij")
    pts = np.stack([x.ravel(), y.ravel(), 0 * x.ravel()], 1)
    idx = np.arange(pts.shape[0]).reshape(n_along + 1, n_across + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return Mesh(pts, np.full(len(quads), 4), quads.reshape(-1), name="strip")


def test_screened_smoothing_keeps_constants_and_vanishes_with_its_length():
    strip = _strip(40)
    k, a = cotan_laplacian(strip), strip.vertex_areas()
    const = np.tile([0.3, 0.7], (strip.n_vertices, 1))
    assert np.abs(screened_smoothing(k, a, const, np.full(strip.n_vertices, 0.2)) - const).max() < 1e-12
    step = (strip.points[:, :1] > 0.5).astype(float)
    short = screened_smoothing(k, a, step, np.full(strip.n_vertices, 1e-6))
    assert np.abs(short - step).max() < 1e-6


def test_screened_smoothing_length_does_not_depend_on_mesh_density():
    # a step smoothed over length 0.05 on a strip: the profile along x is exp(-|x - 0.5| / 0.05) / 2
    # from the step either side, whatever the number of vertices along it
    profiles = []
    for n in (200, 800):
        strip = _strip(n)
        x = strip.points[:, 0]
        step = (x > 0.5).astype(float)[:, None]
        out = screened_smoothing(cotan_laplacian(strip), strip.vertex_areas(), step, np.full(strip.n_vertices, 0.05))
        probe = np.array([0.4, 0.45, 0.55, 0.6])
        profiles.append(np.interp(probe, x[strip.points[:, 1] == 0], out[strip.points[:, 1] == 0, 0]))
    exact = np.array([0.5 * np.exp(-0.1 / 0.05), 0.5 * np.exp(-0.05 / 0.05),
                      1 - 0.5 * np.exp(-0.05 / 0.05), 1 - 0.5 * np.exp(-0.1 / 0.05)])
    assert np.abs(profiles[0] - profiles[1]).max() < 0.01
    assert np.abs(profiles[1] - exact).max() < 0.01


def _blend_width(garment: Mesh, weights: np.ndarray) -> float:
    """Span in x, on the band's front, of the vertices whose joint-1 weight is between 0.1 and 0.9."""
    front = garment.points[:, 2] > 0
    mixed = (weights[front] > 0.1) & (weights[front] < 0.9)
    return float(np.ptp(garment.points[front, 0][mixed])) if mixed.any() else 0.0


def test_weights_blend_over_a_width_that_grows_with_the_distance_to_the_body():
    # a sharp -x / +x split on the body: a band on the skin keeps it sharp; the same band
    # standing further off blends the two sides over a wider span around x = 0
    body = body_sphere(96, 48)
    skin = _side_skin(body, blend=0.02)

    def blend_width(gap, smoothing=TransferOptions.smoothing_ratio):
        g = band_garment(gap=gap, n_around=256, n_down=4)
        opts = TransferOptions(max_distance=1.0, smoothing_ratio=smoothing)
        return _blend_width(g, transfer_weights(g, body, skin, opts).skin.matrix(2).toarray()[:, 1])

    tight, loose = blend_width(0.005), blend_width(0.2)
    assert tight < 0.1  # the body's own blend across one of its triangles
    assert loose > 3 * tight
    assert loose > 2 * blend_width(0.2, smoothing=0.0)  # the smoothing, not the closest points, widens it


def test_an_outer_layer_is_smoothed_no_more_than_the_layer_carrying_it():
    # a jacket 12 cm-equivalent off the body over a tight shirt: alone it would blend the sides
    # widely; in the group it is carried by the shirt, which follows the skin
    body = body_sphere(96, 48)
    skin = _side_skin(body, blend=0.02)
    inner = band_garment(gap=0.005, n_around=256, n_down=4, name="shirt")
    outer = band_garment(gap=0.12, n_around=200, n_down=4, name="jacket")
    opts = TransferOptions(max_distance=1.0)
    alone = _blend_width(outer, transfer_weights(outer, body, skin, opts).skin.matrix(2).toarray()[:, 1])
    group = transfer_weights([inner, outer], body, skin, opts)
    shirt = _blend_width(inner, group.per_garment[0].matrix(2).toarray()[:, 1])
    jacket = _blend_width(outer, group.per_garment[1].matrix(2).toarray()[:, 1])
    assert alone > 2 * shirt
    assert jacket < 1.5 * shirt


def test_flipped_garment_normals_still_match():
    body = body_sphere(48, 24)
    g = band_garment(gap=0.02)
    flipped = Mesh(g.points, g.face_vertex_counts, np.concatenate(
        [g.face_vertex_indices[o:o + c][::-1] for o, c in zip(g.topology.face_offsets, g.face_vertex_counts)]),
        name="flipped")
    assert np.einsum("ij,ij->i", flipped.vertex_normals(), g.vertex_normals()).max() < -0.9
    assert transfer_weights(flipped, body, _side_skin(body)).matched.all()


def test_unmatched_region_is_inpainted_smoothly_from_its_matched_border():
    # a band standing off the body by 0.3 along one side: those vertices are beyond the
    # match radius and get the harmonic fill of their matched neighbours
    body = body_sphere(48, 24)
    skin = _side_skin(body, blend=0.1)  # all joint 1 from x > 0.05 (the matched border is at x > 0.2)
    g = band_garment(gap=0.02, n_around=64, n_down=8)
    p = g.points.copy()
    bulge = np.clip((p[:, 0] - 0.3) / 0.4, 0, None)  # +x side lifted off
    p += bulge[:, None] * 0.5 * p / np.linalg.norm(p, axis=1, keepdims=True)
    res = transfer_weights(g.with_points(p), body, skin, TransferOptions(max_distance=0.1))
    off = ~res.matched
    assert 0 < off.sum() < len(p) // 2
    w_right = res.skin.matrix(2).toarray()[:, 1]
    assert w_right[off].min() > 0.99  # the unmatched part is all on the +x side: joint 1 only
    assert np.allclose(res.skin.matrix(2).toarray().sum(1), 1)


def test_a_piece_with_no_matched_vertex_copies_the_nearest_matched_piece():
    body = body_sphere(48, 24)
    skin = _side_skin(body)
    band = band_garment(gap=0.02, n_around=40, n_down=6)
    far = band.points[band.points[:, 0] > 0.8]
    # a small separate quad floating 0.5 off the +x side (a "hood" far from the body)
    c = np.array([1.6, 0.0, 0.0])
    quad = Mesh(np.array([c + [0, -.05, -.05], c + [0, -.05, .05], c + [0, .05, .05], c + [0, .05, -.05]]),
                [4], [0, 1, 2, 3], name="hood")
    garment = Mesh.concatenate([band, quad], name="band+hood")
    res = transfer_weights(garment, body, skin, TransferOptions(max_distance=0.1))
    assert len(res.filled_pieces) == 1 and res.filled_pieces[0]["vertices"] == 4
    src = res.filled_pieces[0]["from_vertex"]
    assert garment.points[src][0] >= far[:, 0].min() - 1e-9  # copied from the band's +x side
    w = res.skin.matrix(2).toarray()
    assert np.allclose(w[-4:], w[src])


def test_garment_far_from_the_body_is_an_input_error_naming_it():
    body = body_sphere()
    g = band_garment(gap=2.0, name="lost_hood")
    with pytest.raises(InputError, match="lost_hood: no garment vertex within"):
        transfer_weights(g, body, _side_skin(body))


@pytest.mark.parametrize("bad, message", [
    (lambda i, w: (i + 5, w), "joint index 6 is out of range 0..1"),
    (lambda i, w: (i, np.where(np.arange(w.size).reshape(w.shape) == 3, np.nan, w)), "not finite"),
    (lambda i, w: (i, w - 0.7), "is negative"),
])
def test_bad_body_weights_are_input_errors(bad, message):
    body = body_sphere()
    s = _side_skin(body)
    i, w = bad(s.indices, s.weights)
    with pytest.raises(InputError, match=message):
        BodySkin(i, w, 2, name="body.usdc:/Body")


def test_layer_group_layers_get_matching_weights_where_they_touch():
    # inner band tight, outer band beyond the match radius: alone it has no matched vertex
    # (an error); in a group it is inpainted through its links to the inner layer and gets
    # the weights the body has under it
    body = body_sphere(48, 24)
    skin = _side_skin(body)
    inner = band_garment(gap=0.02, n_around=60, n_down=8, name="shirt")
    outer = band_garment(gap=0.06, n_around=47, n_down=7, name="jacket")
    opts = TransferOptions(max_distance=0.04)
    with pytest.raises(InputError, match="jacket: no garment vertex"):
        transfer_weights(outer, body, skin, opts)
    res = transfer_weights([inner, outer], body, skin, opts)
    assert res.matched[:inner.n_vertices].all() and not res.matched[inner.n_vertices:].any()
    w_out = res.per_garment[1].matrix(2).toarray()[:, 1]
    direct = transfer_weights(outer, body, skin, TransferOptions(max_distance=0.1)).skin.matrix(2).toarray()[:, 1]
    assert np.abs(w_out - direct).max() < 0.05


def test_tie_owners_are_the_rows_tied_vertices():
    from refit_pipeline.geometry.skinning import _layer_links

    inner, outer = body_sphere(24, 12), body_sphere(17, 9, radii=(1.05, 1.05, 1.05))
    offsets = np.cumsum([0, inner.n_vertices, outer.n_vertices])
    ties, owners = _layer_links([inner, outer], offsets, 0.2)
    assert ties.shape[0] == offsets[-1]  # every vertex of each layer is within 0.2 of the other
    np.testing.assert_array_equal(owners, np.asarray(ties.argmax(axis=1)).ravel())
    np.testing.assert_array_equal(np.sort(owners), np.arange(offsets[-1]))
