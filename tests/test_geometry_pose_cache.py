"""The per-pose cache: same pose, same data; an edited body is rebuilt; refits unchanged."""

import numpy as np

from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.geometry import refitter as refitter_module
from refit_pipeline.geometry.pose_cache import PoseCache, pose_key

from geometry_fixtures import band_garment, body_sphere


def test_pose_key_tells_poses_apart():
    body = body_sphere(16, 8)
    moved = body.with_points(body.points + [0.0, 1e-12, 0.0])
    assert pose_key(body) == pose_key(body.with_points(body.points.copy()))
    assert pose_key(body) != pose_key(moved)


def test_pose_cache_builds_once_and_evicts_the_oldest():
    cache, built = PoseCache(size=2), []

    def build(name):
        built.append(name)
        return name

    assert cache.get(("a",), lambda: build("a")) == "a"
    assert cache.get(("a",), lambda: build("again")) == "a"
    cache.get(("b",), lambda: build("b"))
    cache.get(("a",), lambda: build("again"))  # a is now the most recent
    cache.get(("c",), lambda: build("c"))  # evicts b
    cache.get(("b",), lambda: build("b2"))
    assert built == ["a", "b", "c", "b2"]


def test_refits_are_the_same_with_a_cold_or_warm_cache():
    garment, body = band_garment(), body_sphere(24, 12)
    target = body.with_points(body.points * [1.1, 1.0, 0.9])
    refitter_module._BODY_POSES.clear()
    cold = GarmentRefitter(garment, body, RefitOptions()).refit(target)
    warm = GarmentRefitter(garment, body, RefitOptions()).refit(target)
    np.testing.assert_array_equal(cold.points, warm.points)
    # the cached arrays are frozen: a consumer writing into them would corrupt later refits
    rotations = refitter_module._BODY_POSES.get(
        ("rotations", pose_key(body), pose_key(target), RefitOptions().rotation_rings), lambda: None)
    assert rotations is not None and not rotations.flags.writeable


def test_clear_caches_empties_every_pose_cache_and_the_sizes_follow_one_rule():
    from refit_pipeline.geometry import clear_caches, frames, pose_cache, rays

    garment, body = band_garment(), body_sphere(24, 12)
    GarmentRefitter(garment, body, RefitOptions()).refit(body.with_points(body.points * [1.1, 1.0, 0.9]))
    mine = PoseCache(size=2)
    mine.get(("a",), lambda: 1)
    assert len(refitter_module._BODY_POSES) > 0
    clear_caches()
    assert len(mine) == 0 and len(refitter_module._BODY_POSES) == len(frames._FIELDS) == len(rays._RAYS) == 0
    kept = pose_cache.POSES_KEPT
    assert (refitter_module._BODY_POSES.size, frames._FIELDS.size, rays._RAYS.size) == (5 * kept, 2 * kept, kept)
