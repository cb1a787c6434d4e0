"""Weight transfer against garments weighted by hand: MakeHuman's helper skirt and tights.

``sample_assets/references/<character>.usdc`` binds them to the character's skeleton with
their authors' weights. The figures over all characters are bench/bench_skin_reference.py's
(docs/BENCHMARKS.md, "Skin weights against the authors'"); here the child, in its walk.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel

from refit_pipeline.geometry.skinning import TransferOptions, linear_blend_skinning, transfer_weights
from refit_pipeline.usd.mesh import load_mesh
from refit_pipeline.usd.skinning import skinned_body
from refit_pipeline.usd.stage import open_stage

from conftest import SAMPLE_ASSETS  # noqa: E402

REFERENCE = SAMPLE_ASSETS / "references" / "child.usdc"
WALK, SEATED = 2.0, 4.0
CLOSEST_POINT = TransferOptions(max_distance=float("inf"), max_angle_deg=90.0, smoothing_ratio=0.0)


@pytest.fixture(scope="module")
def child():
    stage = open_stage(str(REFERENCE))
    body = skinned_body(stage.GetPrimAtPath("/Character/Body"))
    mesh = load_mesh(str(REFERENCE), "/Character/Body", time=1)[0].with_points(body.bind_points_world())
    garments = {}
    for name in ("HelperSkirt", "HelperTights"):
        sb = skinned_body(stage.GetPrimAtPath(f"/Character/{name}"))
        garments[name] = (load_mesh(str(REFERENCE), f"/Character/{name}")[0].with_points(sb.bind_points_world()),
                          sb.skin)
    return {"stage": stage, "body": body, "mesh": mesh, "height": float(np.ptp(mesh.points[:, 1])),
            "garments": garments}


def _posed_distance(child, garment: str, options: TransferOptions, time: float) -> np.ndarray:
    """(n,) distance in % of the height between the garment posed with transferred and authors' weights."""
    mesh, authors = child["garments"][garment]
    ours = transfer_weights(mesh, child["mesh"], child["body"].skin, options).skin
    xf = child["body"].skinning_transforms(Usd.TimeCode(time))
    posed = [linear_blend_skinning(mesh.points, w, xf) for w in (ours, authors)]
    return np.linalg.norm(posed[0] - posed[1], axis=1) / child["height"] * 100


def test_the_authors_skirt_poses_in_usdskel_as_its_weights_say(child):
    prim = child["stage"].GetPrimAtPath("/Character/HelperSkirt")
    query = UsdSkel.Cache()
    root = UsdSkel.Root.Find(prim)
    query.Populate(root, Usd.PrimDefaultPredicate)
    skinning = query.GetSkinningQuery(prim)
    skel = query.GetSkelQuery(UsdSkel.BindingAPI(prim).GetInheritedSkeleton())
    points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
    assert skinning.ComputeSkinnedPoints(skel.ComputeSkinningTransforms(WALK), points, Usd.TimeCode(WALK))
    mesh, authors = child["garments"]["HelperSkirt"]
    ours = linear_blend_skinning(mesh.points, authors, child["body"].skinning_transforms(Usd.TimeCode(WALK)))
    assert np.abs(np.asarray(points, dtype=np.float64) - ours).max() < 1e-3 * child["height"] / 100
    # the skirt is loose: most of it is more than 2 cm off the legs, far from a tight garment
    assert np.mean(transfer_weights(mesh, child["mesh"], child["body"].skin).distance > 2.0) > 0.3


def test_smoothing_by_distance_brings_the_skirt_between_the_legs_closer_to_its_authors(child):
    default = _posed_distance(child, "HelperSkirt", TransferOptions(), WALK)
    unsmoothed = _posed_distance(child, "HelperSkirt", TransferOptions(smoothing_ratio=0.0), WALK)
    closest = _posed_distance(child, "HelperSkirt", CLOSEST_POINT, WALK)
    assert np.percentile(default, 95) < 0.85 * np.percentile(unsmoothed, 95)
    assert default.max() < 0.7 * unsmoothed.max()
    assert np.percentile(default, 95) < 0.3 * np.percentile(closest, 95)


@pytest.mark.parametrize("time", [WALK, SEATED])
def test_tights_stay_as_close_to_their_authors_as_a_plain_closest_point_transfer(child, time):
    default = _posed_distance(child, "HelperTights", TransferOptions(), time)
    closest = _posed_distance(child, "HelperTights", CLOSEST_POINT, time)
    assert np.percentile(default, 95) < 1.15 * np.percentile(closest, 95)
    assert default.max() < 1.05 * closest.max()
