"""The Embree preview renderer: hand-built scenes with known pictures, then a sample character."""

from __future__ import annotations

import numpy as np
import pytest

from refit_pipeline.render import HEAT_STOPS, RayScene, heat_colors, render_meshes
from synthetic_stages import cube_sphere

WHITE = np.array([255, 255, 255])


def _quad(z=0.0, half=0.5):
    p = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return p, np.array([[0, 1, 2], [0, 2, 3]])


def _covered(img) -> np.ndarray:
    return np.any(img != 255, axis=-1)


def test_silhouette_of_a_square_has_its_exact_area():
    p, t = _quad()
    box = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])  # the square covers 1/4 of the framed area
    img = render_meshes([(p, t, (0.5, 0.5, 0.5))], "front", width=200, height=200, bounds=box, margin=0.0)
    cov = _covered(img)
    assert cov.mean() == pytest.approx(0.25, abs=0.01)
    rows, cols = np.nonzero(cov)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (50, 149, 50, 149)  # centred
    # seen edge-on from the side, a flat square has no area
    assert _covered(render_meshes([(p, t, (0.5, 0.5, 0.5))], "side", 200, 200, bounds=box, margin=0.0)).mean() < 0.01


def test_views_see_the_matching_extent():
    """A box 1 wide (x), 2 high (y), 4 deep (z): front sees 1x2, side sees 4x2."""
    pts, counts, idx = cube_sphere(n=2, radii=(0.5, 1.0, 2.0))
    tris = np.concatenate([[idx[s], idx[s + k], idx[s + k + 1]] for s, c in zip(np.cumsum([0, *counts[:-1]]), counts)
                           for k in range(1, c - 1)]).reshape(-1, 3)
    scene = RayScene([(pts, tris, (0.6, 0.6, 0.6))])
    box = np.array([[-2.0, -2.0, -2.0], [2.0, 2.0, 2.0]])
    front, side = (_covered(scene.render(v, 200, 200, bounds=box, margin=0.0)) for v in ("front", "side"))
    width = lambda cov: np.ptp(np.nonzero(cov.any(0))[0]) + 1  # noqa: E731
    height = lambda cov: np.ptp(np.nonzero(cov.any(1))[0]) + 1  # noqa: E731
    assert width(front) == pytest.approx(25 * 2 * 0.5 * 2, abs=3)  # 50 px per unit
    assert width(side) == pytest.approx(200 * 4 / 4, abs=3)
    assert height(front) == height(side) == pytest.approx(100, abs=3)


def test_garment_in_front_of_the_body_is_what_the_camera_sees():
    body_p, t = _quad(z=0.0)
    cloth_p, _ = _quad(z=0.1, half=0.3)  # nearer the front camera (+Z side)
    meshes = [(body_p, t, (1.0, 0.0, 0.0)), (cloth_p, t, (0.0, 0.0, 1.0))]
    img = render_meshes(meshes, "front", 100, 100, ambient=1.0, margin=0.0)
    assert tuple(img[50, 50]) == (0, 0, 255)  # centre: the garment
    assert tuple(img[2, 2]) == (255, 0, 0)  # corner: the body around it
    back = render_meshes(meshes, "back", 100, 100, ambient=1.0, margin=0.0)
    assert tuple(back[50, 50]) == (255, 0, 0)  # from behind the body hides the garment


def test_per_vertex_colours_are_interpolated_and_can_be_swapped():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    t = np.array([[0, 1, 2]])
    rgb = np.eye(3)
    scene = RayScene([(p, t, rgb)])
    box = np.array([[0.0, 0.0, -1.0], [1.0, 1.0, 1.0]])
    img = scene.render("front", 300, 300, bounds=box, margin=0.0, ambient=1.0)
    # pixel at the centroid (1/3, 1/3): each corner weighs a third
    y, x = 300 - 100 - 1, 100
    assert img[y, x] == pytest.approx([85, 85, 85], abs=4)
    near_red = img[298, 2]  # next to vertex 0
    assert near_red[0] > 240 and near_red[1] < 15 and near_red[2] < 15
    # a colour override renders the same BVH like a scene built with those colours
    swapped = scene.render("front", 300, 300, bounds=box, margin=0.0, ambient=1.0, colors=[(0.2, 0.4, 0.6)])
    fresh = RayScene([(p, t, (0.2, 0.4, 0.6))]).render("front", 300, 300, bounds=box, margin=0.0, ambient=1.0)
    assert np.array_equal(swapped, fresh)
    with pytest.raises(ValueError, match="per-vertex colours have shape"):
        RayScene([(p, t, np.zeros((4, 3)))])


def test_heat_colours_span_the_stops_and_clamp():
    v = np.array([-1.0, 0.0, 0.5, 1.0, 2.0, np.nan])
    rgb = heat_colors(v, 0.0, 1.0)
    assert np.allclose(rgb[0], HEAT_STOPS[0]) and np.allclose(rgb[1], HEAT_STOPS[0])
    assert np.allclose(rgb[2], HEAT_STOPS[2])
    assert np.allclose(rgb[3], HEAT_STOPS[-1]) and np.allclose(rgb[4], HEAT_STOPS[-1])
    assert np.allclose(rgb[5], 0.6)  # NaN: grey
    ramp = heat_colors(np.linspace(0, 1, 50))
    assert np.all(np.linalg.norm(np.diff(ramp, axis=0), axis=1) > 1e-3)  # no flat stretch: values stay apart
    assert ramp[0, 2] > ramp[0, 0] and ramp[-1, 0] > ramp[-1, 2]  # blue low, red high


def test_empty_scene_is_background():
    img = render_meshes([], "front", 10, 20, background=(1, 2, 3))
    assert img.shape == (20, 10, 3) and np.all(img == (1, 2, 3))


def test_sample_outfit_covers_the_torso_and_leaves_the_head_bare(sample_assets):
    from refit_pipeline.usd.mesh import load_mesh

    body, _ = load_mesh(sample_assets / "characters/adult_male_baked.usdc", "/Character/Body", 1)
    shirt, _ = load_mesh(sample_assets / "garments/tshirt.usdc", "/Garment/Tshirt", 1)
    skin, cloth = (0.87, 0.72, 0.6), (0.1, 0.6, 0.2)
    img = render_meshes([(body.points, body.triangles, skin), (shirt.points, shirt.triangles, cloth)], "front",
                        200, 400, ambient=1.0, margin=0.0, bounds=np.stack([body.points.min(0), body.points.max(0)]))
    is_cloth = np.all(np.abs(img.astype(int) - np.array(cloth) * 255) <= 1, axis=-1)
    is_skin = np.all(np.abs(img.astype(int) - np.array(skin) * 255) <= 1, axis=-1)
    lo, hi = body.points.min(0), body.points.max(0)
    scale = max((hi[1] - lo[1]) / 400, (hi[0] - lo[0]) / 200)  # world units per pixel, as the camera frames it
    y_px = lambda y: int(200 - (y - 0.5 * (lo[1] + hi[1])) / scale)  # noqa: E731
    rows_cloth = np.nonzero(is_cloth.any(1))[0]
    shirt_top, shirt_bottom = y_px(shirt.points[:, 1].max()), y_px(shirt.points[:, 1].min())
    assert abs(rows_cloth.min() - shirt_top) <= 3 and abs(rows_cloth.max() - shirt_bottom) <= 3
    chest = img[(shirt_top + shirt_bottom) // 2, 95:105]
    assert np.all(np.abs(chest.astype(int) - np.array(cloth) * 255) <= 1)  # the shirt hides the chest
    assert is_skin[: max(shirt_top - 10, 1)].sum() > 500  # head and neck are skin
    assert not is_cloth[: max(shirt_top - 2, 1)].any()
