"""Skinned refits end to end: task layers UsdSkel reads back, posed agreement, no bleed.

Synthetic projects (a 1-joint skeleton placed 3 cm up, so skeleton space is not world
space) run in about a second; the sample jeans on the child (163 joints, 8 influences)
take a few seconds per run.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

from refit_pipeline.geometry.skinning import linear_blend_skinning, opposite_side_weight, posed_agreement
from refit_pipeline.usd.mesh import local_to_world, subset_vertices
from refit_pipeline.usd.skinning import (
    POSED_POINTS,
    SKELETON_NAME,
    joint_sides,
    posed_points_attr,
    skinned_body,
    skinned_world_points,
    validate_joint_influences,
)

sys.path.insert(0, str(Path(__file__).parent))
from bad_inputs.cases import _skinned_target, make_project  # noqa: E402
from conftest import SAMPLE_ASSETS  # noqa: E402

CLI = [sys.executable, "-m", "refit_pipeline"]


def _run(*argv, check=True) -> subprocess.CompletedProcess:
    proc = subprocess.run([*CLI, *map(str, argv)], capture_output=True, text=True)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def _variant_stage(assembly: Path, variant: str) -> Usd.Stage:
    stage = Usd.Stage.Open(str(assembly))
    stage.GetDefaultPrim().GetVariantSets().GetVariantSet("fit").SetVariantSelection(variant)
    return stage


def _posed_world(prim, t) -> np.ndarray:
    m = local_to_world(prim, Usd.TimeCode(t))
    return np.asarray(posed_points_attr(prim).Get(t), dtype=np.float64) @ m[:3, :3] + m[3, :3]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    project = make_project(tmp_path_factory.mktemp("skin") / "project")
    _skinned_target(project)
    proc = _run(*project.argv)
    return project, proc


def test_task_layer_is_bound_to_the_targets_skeleton(synthetic):
    project, _ = synthetic
    layer = Sdf.Layer.FindOrOpen(str(project.out / "tasks/shirt/wide.usdc"))
    root = layer.GetPrimAtPath("/Garment")
    assert root.typeName == "SkelRoot" and root.specifier == Sdf.SpecifierOver
    skel = layer.GetPrimAtPath(f"/Garment/{SKELETON_NAME}")
    ref = skel.referenceList.prependedItems[0]
    assert ref.primPath == "/Character/Skeleton" and ref.assetPath.endswith("characters/wide.usdc")
    mesh = layer.GetPrimAtPath("/Garment/Shirt")
    assert "SkelBindingAPI" in mesh.GetInfo("apiSchemas").prependedItems
    assert list(mesh.relationships["skel:skeleton"].targetPathList.prependedItems) == [skel.path]
    for name in ("primvars:skel:jointIndices", "primvars:skel:jointWeights"):
        attr = mesh.attributes[name]
        assert attr.GetInfo("interpolation") == "vertex" and attr.GetInfo("elementSize") == 1
    assert "primvars:skel:geomBindTransform" in mesh.attributes
    assert list(mesh.attributes["skel:joints"].default) == ["root"]
    # rest shape as a default only; the per-pose refits as refit:posedPoints samples
    assert layer.ListTimeSamplesForPath(mesh.attributes["points"].path) == []
    assert list(layer.ListTimeSamplesForPath(mesh.attributes[POSED_POINTS].path)) == [1.0, 2.0, 3.0]


def test_usdskel_skins_the_rest_shape_onto_every_per_pose_refit(synthetic):
    # the synthetic skeleton only translates, so LBS is exact: UsdSkel's skinned garment
    # must equal each pose's refit to float32 round-off
    project, _ = synthetic
    stage = _variant_stage(project.out / "garments/shirt.usda", "wide")
    prim = stage.GetPrimAtPath("/Garment/Shirt")
    assert validate_joint_influences(prim) == []
    rest = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(2.0))
    assert np.array_equal(rest, np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode.Default())))
    skinned = skinned_world_points(stage, "/Garment/Shirt", [1.0, 2.0, 3.0])
    for t, pts in skinned.items():
        assert np.abs(pts - _posed_world(prim, t)).max() < 1e-4
    # the assembly's other variant (the source) is untouched
    src_stage = _variant_stage(project.out / "garments/shirt.usda", "base")
    src = src_stage.GetPrimAtPath("/Garment/Shirt")
    assert not src.GetAttribute(POSED_POINTS) and not UsdSkel.BindingAPI(src).GetSkeletonRel().GetTargets()


def test_a_plain_body_keeps_point_caches_and_says_so_once(tmp_path):
    project = make_project(tmp_path / "project")
    text = project.config.read_text().replace("output: {directory: out}", "output: {directory: out, skinning: transfer}")
    project.config.write_text(text)
    proc = _run(*project.argv)
    notes = [ln for ln in proc.stderr.splitlines() if "not UsdSkel-skinned" in ln]
    assert len(notes) == 1 and "wide" in notes[0]
    layer = Sdf.Layer.FindOrOpen(str(project.out / "tasks/shirt/wide.usdc"))
    assert layer.GetPrimAtPath("/Garment/Shirt").attributes.get(POSED_POINTS) is None
    assert len(layer.ListTimeSamplesForPath("/Garment/Shirt.points")) == 3


def test_one_off_refit_with_skinning_flag(synthetic, tmp_path):
    project, _ = synthetic
    out = tmp_path / "one.usda"
    _run("refit", "--source", project.path("characters/base.usdc:/Character/Body"),
         "--target", project.path("characters/wide.usdc:/Character/Body"),
         "--garment", project.path("garments/shirt.usdc:/Garment/Shirt"), "-o", out, "--skinning", "transfer",
         "--progress", "none")
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/Garment/Shirt")
    assert validate_joint_influences(prim) == []
    for t, pts in skinned_world_points(stage, "/Garment/Shirt", [1.0, 3.0]).items():
        assert np.abs(pts - _posed_world(prim, t)).max() < 1e-4


def test_numpy_lbs_matches_usdskel_on_the_sample_body(sample_assets):
    stage = Usd.Stage.Open(str(sample_assets / "characters/child.usdc"))
    body = stage.GetPrimAtPath("/Character/Body")
    sb = skinned_body(body)
    rest = np.asarray(UsdGeom.Mesh(body).GetPointsAttr().Get(), dtype=np.float64)
    from refit_pipeline.geometry.skinning import SkinWeights

    skin = SkinWeights(sb.skin.indices, sb.skin.weights)
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/Character")), Usd.PrimDefaultPredicate)
    query = cache.GetSkinningQuery(body)
    skel_query = cache.GetSkelQuery(UsdSkel.BindingAPI(body).GetInheritedSkeleton())
    for t in (2.0, 4.0):
        ours = linear_blend_skinning(rest, skin, sb.skinning_transforms(Usd.TimeCode(t)))
        pts = Vt.Vec3fArray(UsdGeom.Mesh(body).GetPointsAttr().Get())
        assert query.ComputeSkinnedPoints(skel_query.ComputeSkinningTransforms(t), pts, t)
        assert np.abs(np.asarray(pts) - ours).max() < 1e-3  # cm, float32 in UsdSkel
        assert np.abs(ours - rest).max() > 10  # the pose moves the body


def _sample_config(tmp: Path, sample_assets: Path, frames: str) -> Path:
    cfg = tmp / "skin.yaml"
    cfg.write_text(f"""version: 1
characters:
  adult_male: {{stage: {sample_assets}/characters/adult_male.usdc, prim: /Character/Body}}
  child: {{stage: {sample_assets}/characters/child.usdc, prim: /Character/Body}}
garments:
  jeans:
    stage: {sample_assets}/garments/jeans.usdc
    prim: /Garment/Jeans
    source: adult_male
    tightness: {{primvar: "refit:tightness"}}
    quality: {{inside_percent: 3.0}}
frames: {frames}
output: {{directory: {tmp}/out, skinning: transfer}}
""")
    return cfg


@pytest.fixture(scope="module")
def sample_jeans(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("jeans")
    cfg = _sample_config(tmp, SAMPLE_ASSETS, "all")
    _run("run", cfg, "--progress", "none")
    return tmp, cfg


def _child_height(sample_assets, t) -> float:
    stage = Usd.Stage.Open(str(sample_assets / "characters/child_baked.usdc"))
    return float(np.ptp(np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath("/Character/Body")).GetPointsAttr().Get(t))[:, 1]))


def test_sample_jeans_skinned_in_each_pose_land_on_that_poses_refit(sample_jeans, sample_assets):
    tmp, _ = sample_jeans
    stage = _variant_stage(tmp / "out/garments/jeans.usda", "child")
    prim = stage.GetPrimAtPath("/Garment/Jeans")
    assert validate_joint_influences(prim) == []
    w = np.asarray(prim.GetAttribute("primvars:skel:jointWeights").Get()).reshape(-1, 8)
    assert (w >= 0).all() and np.abs(w.sum(1) - 1).max() < 1e-5
    info = prim.GetCustomDataByKey("refit:skinning")
    assert info["restFrame"] == 1.0 and info["matchedPercent"] > 90
    for t, pts in skinned_world_points(stage, "/Garment/Jeans", [1.0, 2.0, 3.0, 4.0]).items():
        a = posed_agreement(pts, _posed_world(prim, t), _child_height(sample_assets, t))
        # measured: p95 0.00 / 0.11 / 0.01 / 0.48 % of the height (bind, walk, arms, seated)
        assert a["p95_percent"] < 1.0 and a["mean_percent"] < 0.3, (t, a)


def test_sample_jeans_left_leg_carries_under_one_percent_right_side_weight(sample_jeans, sample_assets):
    tmp, _ = sample_jeans
    stage = _variant_stage(tmp / "out/garments/jeans.usda", "child")
    prim = stage.GetPrimAtPath("/Garment/Jeans")
    from refit_pipeline.geometry.skinning import SkinWeights

    skin = SkinWeights(np.asarray(prim.GetAttribute("primvars:skel:jointIndices").Get()).reshape(-1, 8),
                       np.asarray(prim.GetAttribute("primvars:skel:jointWeights").Get()).reshape(-1, 8))
    joints = list(prim.GetAttribute("skel:joints").Get())
    sides = joint_sides(joints)
    assert (sides == 1).sum() > 40 and (sides == -1).sum() == (sides == 1).sum()
    source = Usd.Stage.Open(str(sample_assets / "garments/jeans.usdc"))
    legs = subset_vertices(source.GetPrimAtPath("/Garment/Jeans"), "region")
    left = np.unique(np.concatenate([legs[n] for n in ("front_L", "back_L", "cuff_L")]))
    right = np.unique(np.concatenate([legs[n] for n in ("front_R", "back_R", "cuff_R")]))
    bleed_left = opposite_side_weight(skin, sides, left, +1)
    bleed_right = opposite_side_weight(skin, sides, right, -1)
    assert bleed_left < 0.01 and bleed_right < 0.01, (bleed_left, bleed_right)
    # and the measure can see bleed: the left leg on the right side's joints is ~all of it
    assert opposite_side_weight(skin, -sides, left, +1) > 0.5


def _validate(cfg: Path, report: Path) -> tuple[int, list[dict]]:
    import json

    proc = _run("validate", cfg, "--json", report, check=False)
    return proc.returncode, [r for r in json.loads(report.read_text())["results"] if "Skin" in r["check"]]


def test_validate_gates_posed_agreement_and_fails_a_broken_skin(sample_jeans, tmp_path):
    tmp, cfg = sample_jeans
    code, rows = _validate(cfg, tmp_path / "ok.json")
    agreement = [r for r in rows if r["check"] == "refitPipeline:SkinPosedAgreement"]
    assert code == 0 and len(agreement) == 4 and all(r["status"] == "pass" for r in rows), rows
    assert [r["check"] for r in rows].count("refitPipeline:SkinWeights") == 1
    # a skin with every weight on the root joint does not follow the legs: the gate must fail
    with _root_only_skin(tmp / "out/tasks/jeans/child.usdc"):
        code, rows = _validate(cfg, tmp_path / "broken.json")
        fails = [r for r in rows if r["status"] == "fail" and r["check"] == "refitPipeline:SkinPosedAgreement"]
        assert code == 1 and len(fails) >= 2, rows


@contextlib.contextmanager
def _root_only_skin(task: Path):
    """The jeans' task file with every joint index on the root (a skin that does not follow the
    legs), put back afterwards."""
    saved = task.read_bytes()
    try:
        layer = Sdf.Layer.FindOrOpen(str(task))
        spec = layer.GetAttributeAtPath("/Garment/Jeans.primvars:skel:jointIndices")
        spec.default = Vt.IntArray([0] * len(spec.default))
        layer.Save()
        yield
    finally:
        task.write_bytes(saved)
        Sdf.Layer.FindOrOpen(str(task)).Reload()


def test_range_of_motion_poses_the_skinned_garment_through_the_animation_and_gates_its_worst_frame(
        sample_jeans, tmp_path):
    """validate poses the skinned jeans through every sample of the child's own animation: the
    worst frame's new inside vertices, their depth and the edge stretch are gated (one row each).
    A skin with every weight on the root does not walk or sit with the legs: they go through the
    jeans (4.9 % of the height deep against 0.95 %), and the depth gate fails."""
    import json

    tmp, cfg = sample_jeans

    def rom(report):
        proc = _run("validate", cfg, "--json", report, check=False)
        rows = [r for r in json.loads(report.read_text())["results"] if "RangeOfMotion" in r["check"]]
        return proc.returncode, {r["check"].split(":")[1]: r for r in rows}

    code, rows = rom(tmp_path / "ok.json")
    assert code == 0 and sorted(rows) == ["RangeOfMotionDepth", "RangeOfMotionInside", "RangeOfMotionStretch"]
    assert all(r["status"] == "pass" and "worst of 4 animation frames" in r["message"] for r in rows.values())
    assert 0 < rows["RangeOfMotionStretch"]["value"] < rows["RangeOfMotionStretch"]["limit"]
    with _root_only_skin(tmp / "out/tasks/jeans/child.usdc"):
        code, broken = rom(tmp_path / "broken.json")
    assert code == 1 and broken["RangeOfMotionDepth"]["status"] == "fail", broken
    assert broken["RangeOfMotionDepth"]["value"] > 4 * rows["RangeOfMotionDepth"]["value"]
    assert broken["RangeOfMotionInside"]["value"] > 3 * rows["RangeOfMotionInside"]["value"]
    assert broken["RangeOfMotionStretch"]["value"] < 1e-3  # a rigid skin does not stretch


def test_rest_shape_unposed_from_a_walk_matches_the_bind_pose_refit(sample_jeans, sample_assets, tmp_path):
    """Without frame 1 (the bind pose) the rest shape comes from unposing the refit of the
    pose nearest the bind pose; skinned back it is that refit exactly, and it lies close to
    the rest shape made from the bind-pose refit."""
    full, _ = sample_jeans
    cfg = _sample_config(tmp_path, sample_assets, "2-4")
    _run("run", cfg, "--progress", "none")
    stage = _variant_stage(tmp_path / "out/garments/jeans.usda", "child")
    prim = stage.GetPrimAtPath("/Garment/Jeans")
    rest_frame = prim.GetCustomDataByKey("refit:skinning")["restFrame"]
    assert rest_frame in (2.0, 3.0, 4.0)
    skinned = skinned_world_points(stage, "/Garment/Jeans", [rest_frame])[rest_frame]
    height = _child_height(sample_assets, 1.0)
    assert posed_agreement(skinned, _posed_world(prim, rest_frame), height)["max_percent"] < 1e-3
    unposed = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=np.float64)
    full_stage = _variant_stage(full / "out/garments/jeans.usda", "child")
    bind_rest = np.asarray(UsdGeom.Mesh(full_stage.GetPrimAtPath("/Garment/Jeans")).GetPointsAttr().Get(),
                           dtype=np.float64)
    a = posed_agreement(unposed, bind_rest, height)
    print("unposed vs bind-pose rest shape:", rest_frame, a)
    assert a["mean_percent"] < 0.5 and a["p95_percent"] < 1.5, a


def test_transfer_on_a_perturbed_sample_garment_is_stable_and_keeps_the_legs_apart():
    """The sample jeans on adult_male's bind pose, points jittered by 2 mm (normals shaken):
    the weights barely move and the left leg stays off the right leg's joints."""
    from refit_pipeline.geometry.skinning import transfer_weights
    from refit_pipeline.usd.mesh import load_mesh
    from refit_pipeline.usd.skinning import read_body_skin

    body, _ = load_mesh(str(SAMPLE_ASSETS / "characters/adult_male_baked.usdc"), "/Character/Body", time=1)
    skin, joints = read_body_skin(str(SAMPLE_ASSETS / "characters/adult_male.usdc"), "/Character/Body")
    jeans, _ = load_mesh(str(SAMPLE_ASSETS / "garments/jeans.usdc"), "/Garment/Jeans", time=1)
    clean = transfer_weights(jeans, body, skin)
    rng = np.random.default_rng(0)
    shaken = transfer_weights(jeans.with_points(jeans.points + rng.normal(scale=0.2, size=jeans.points.shape)),
                              body, skin)
    n_joints = len(joints)
    diff = np.abs(shaken.skin.matrix(n_joints) - clean.skin.matrix(n_joints)).sum(axis=1).A1  # L1 per vertex
    assert np.median(diff) < 0.05 and np.percentile(diff, 95) < 0.3, (np.median(diff), np.percentile(diff, 95))
    source = Usd.Stage.Open(str(SAMPLE_ASSETS / "garments/jeans.usdc"))
    regions = subset_vertices(source.GetPrimAtPath("/Garment/Jeans"), "region")
    left = np.unique(np.concatenate([regions[n] for n in ("front_L", "back_L", "cuff_L")]))
    assert opposite_side_weight(shaken.skin, joint_sides(joints), left, +1) < 0.01
    assert shaken.matched.mean() > 0.9 and shaken.skin.element_size == 8


def test_report_shows_the_skinned_refit_next_to_the_per_pose_refit(synthetic, tmp_path):
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.report.collect import collect_unit, unit_tasks

    project, _ = synthetic
    plan = make_plan(load_config(project.config))
    unit, tasks = next(iter(unit_tasks(plan).items()))
    refits = collect_unit(plan, unit, tasks).refits
    assert len(refits) == 3 and all(r.skinned is not None for r in refits)
    for r in refits:  # a translating skeleton: the skinned rest shape is each pose's refit
        assert np.abs(r.skinned - r.points).max() < 1e-4
    _run("report", project.config, "-o", tmp_path / "report")
    page = (tmp_path / "report/index.html").read_text()
    for f in (1, 2, 3):
        assert (tmp_path / f"report/img/shirt/wide_f{f}_skinned.png").stat().st_size > 1000
        assert f'href="img/shirt/wide_f{f}_skinned.png"' in page
    # the range of motion: the skinned refit at the worst frame of the character's own animation
    import json

    motion = json.loads((tmp_path / "report/report.json").read_text())["garments"][0]["motion"]
    assert [m["target"] for m in motion] == ["wide"] and "over 3 animation frames, worst: " in motion[0]["text"]
    assert (tmp_path / "report" / motion[0]["image"]).stat().st_size > 1000 and motion[0]["image"] in page
    # the figures are validate's: a 1-joint walk moves the garment rigidly, nothing stretches
    assert "edge stretch p95 0.000" in motion[0]["text"]


def test_sample_tshirt_and_hoodie_share_one_transfer():
    """Where the hoodie lies within 2 cm of the t-shirt, its weights match the t-shirt's at
    the closest point better when both are one transfer (a layer group) than when each is
    transferred alone (measured: worst L1 difference 0.37 vs 0.90, mean 0.023 vs 0.024)."""
    from refit_pipeline.geometry.binding import BodyProximity
    from refit_pipeline.geometry.skinning import transfer_weights
    from refit_pipeline.usd.mesh import load_mesh
    from refit_pipeline.usd.skinning import read_body_skin

    body, _ = load_mesh(str(SAMPLE_ASSETS / "characters/adult_male_baked.usdc"), "/Character/Body", time=1)
    skin, joints = read_body_skin(str(SAMPLE_ASSETS / "characters/adult_male.usdc"), "/Character/Body")
    shirt, _ = load_mesh(str(SAMPLE_ASSETS / "garments/tshirt.usdc"), "/Garment/Tshirt", time=1)
    hoodie, _ = load_mesh(str(SAMPLE_ASSETS / "garments/hoodie.usdc"), "/Garment/Hoodie", time=1)
    hit = BodyProximity(shirt).query(hoodie.points)
    near = hit.distance < 2.0
    assert near.mean() > 0.3
    tri = shirt.triangles[hit.triangle]

    def mismatch(w_shirt, w_hoodie):
        under = np.einsum("nk,nkj->nj", hit.bary, w_shirt.matrix(len(joints)).toarray()[tri])
        return np.abs(w_hoodie.matrix(len(joints)).toarray() - under).sum(axis=1)[near]

    together = mismatch(*transfer_weights([shirt, hoodie], body, skin).per_garment)
    alone = mismatch(transfer_weights(shirt, body, skin).skin, transfer_weights(hoodie, body, skin).skin)
    assert together.max() < 0.5 < alone.max()
    assert together.mean() <= alone.mean()


def test_a_static_garment_on_a_rigged_body_is_refit_in_the_bind_pose_and_comes_out_skinned(tmp_path):
    """The common production case: a garment modelled once on the character's bind pose, no
    time samples. It is refit between the bind poses (not the animation's first frame: the
    synthetic walk starts 0.5 cm off the bind pose) and delivered skinned: its refit is the
    rest shape and the target's skeleton poses it through the animation."""
    from synthetic_stages import body_points, frame_offset, write_garment, write_skel_character

    from refit_pipeline import Mesh, refit
    from refit_pipeline.usd.mesh import load_mesh

    project = make_project(tmp_path / "project")
    _skinned_target(project)
    base = project.path("characters/base.usdc")
    base.unlink()
    write_skel_character(base)
    garment = project.path("garments/shirt.usdc")
    garment.unlink()
    write_garment(garment, frames=None, name="Shirt")
    proc = _run(*project.argv)
    assert "point caches" not in proc.stderr
    layer = Sdf.Layer.FindOrOpen(str(project.out / "tasks/shirt/wide.usdc"))
    mesh = layer.GetPrimAtPath("/Garment/Shirt")
    assert "SkelBindingAPI" in mesh.GetInfo("apiSchemas").prependedItems
    assert mesh.GetInfo("customData")["refit"]["skinning"]["restFrame"] == "bind pose"
    assert layer.ListTimeSamplesForPath(mesh.attributes["points"].path) == []
    stage = _variant_stage(project.out / "garments/shirt.usda", "wide")
    prim = stage.GetPrimAtPath("/Garment/Shirt")
    assert validate_joint_influences(prim) == []
    rest = _posed_world(prim, Usd.TimeCode.Default())
    # the refit is the one between the two bind poses (the engine on the bodies as bound)
    shirt, weights = load_mesh(garment, "/Garment/Shirt", None)
    topo = load_mesh(project.path("characters/wide.usdc"), "/Character/Body", None)[0]
    bodies = [Mesh(body_points(s), topo.face_vertex_counts, topo.face_vertex_indices)
              for s in ((1.0, 1.0, 1.0), (1.2, 1.0, 1.1))]
    expected = refit(shirt, *bodies, tightness=weights).points
    assert np.abs(rest - expected).max() < 1e-3
    # UsdSkel poses it with the skeleton: the 1-joint walk carries it by each frame's offset
    for t, pts in skinned_world_points(stage, "/Garment/Shirt", [1.0, 2.0, 3.0]).items():
        np.testing.assert_allclose(pts, rest + frame_offset(t), atol=1e-3)
    # and validate reads it back: skin valid, the output frame a refit
    code, rows = _validate(project.config, tmp_path / "validate.json")
    assert code == 0, [r for r in rows if r["status"] == "fail"]
    assert any(r["check"].endswith("SkinWeights") and r["status"] == "pass" for r in rows)
