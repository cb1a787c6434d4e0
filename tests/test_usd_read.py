"""Reading USD: locked stages, units, world-space points, primvars, subsets, skinning."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from refit_pipeline.errors import InputError, TopologyError
from refit_pipeline.usd.garment import GarmentPiece, garment_mesh_prims
from refit_pipeline.usd.mesh import (
    connectivity_fingerprint,
    points_time_samples,
    read_topology,
    read_uv,
    read_vertex_float_primvar,
    subset_vertices,
    world_points,
)
from refit_pipeline.usd.skel import BodyEvaluator, resolve_body_prim
from refit_pipeline.usd.stage import StageUnits, conversion_matrix, open_stage, stage_units
from synthetic_stages import (
    body_points,
    garment_points,
    tube,
    write_baked_character,
    write_garment,
    write_skel_character,
)
from usd_diagnostics import expect_diagnostics, no_diagnostics

_STAGES = []  # a Usd.Prim does not keep its stage alive


def prim_at(path, prim_path):
    stage = open_stage(path)
    _STAGES.append(stage)
    return stage.GetPrimAtPath(prim_path)


def test_open_stage_locks_every_layer(tmp_path):
    sub = write_garment(tmp_path / "sub.usda")
    root = Usd.Stage.CreateNew(str(tmp_path / "root.usda"))
    root.GetRootLayer().subLayerPaths.append("./sub.usda")
    root.GetRootLayer().Save()
    stage = open_stage(tmp_path / "root.usda")
    layers = stage.GetUsedLayers()
    assert len(layers) >= 2
    for layer in layers:
        assert not layer.permissionToEdit and not layer.permissionToSave
    with pytest.raises(Exception):
        stage.GetPrimAtPath("/Garment/Tshirt").GetAttribute("points").Set(Vt.Vec3fArray(1))
    assert sub.is_file()


def test_open_stage_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match=r"missing\.usda: file not found"):
        open_stage(tmp_path / "missing.usda")
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\ndef Mesh \"A\" { point3f[] points = [(1,2 }\n")
    with pytest.raises(InputError, match=r"bad\.usda: cannot open USD stage"):
        open_stage(bad)


def test_diagnostics_helper_catches_missing_reference(tmp_path):
    stage = Usd.Stage.CreateInMemory()
    prim = stage.DefinePrim("/A")
    with expect_diagnostics([("warning", r"Could not open asset @.*nothere\.usda@")]):
        prim.GetReferences().AddReference(str(tmp_path / "nothere.usda"))
    with pytest.raises(AssertionError, match="unexpected warning"):
        with no_diagnostics():
            stage.DefinePrim("/B").GetReferences().AddReference(str(tmp_path / "nothere2.usda"))
    with pytest.raises(AssertionError, match="expected but not seen"):
        with expect_diagnostics([("warning", "never")]):
            pass


def test_units_conversion_matrix():
    cm, m, zup = StageUnits(0.01, "Y"), StageUnits(1.0, "Y"), StageUnits(0.01, "Z")
    p = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(p @ conversion_matrix(m, cm), [[100, 200, 300]])
    np.testing.assert_allclose(p @ conversion_matrix(cm, cm), p)
    # Z-up "up" (0,0,1) becomes Y-up "up" (0,1,0), and back
    np.testing.assert_allclose(np.array([[0, 0, 1.0]]) @ conversion_matrix(zup, cm), [[0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(p @ conversion_matrix(zup, cm) @ conversion_matrix(cm, zup), p, atol=1e-12)


def test_stage_units_fallbacks(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "bare.usda"))
    stage.GetRootLayer().Save()
    assert stage_units(open_stage(tmp_path / "bare.usda")) == StageUnits(0.01, "Y")


def test_world_points_apply_ancestor_transforms(tmp_path):
    path = write_garment(tmp_path / "g.usda", frames=(1, 2), root_translate=(5.0, 0.0, -2.0))
    prim = prim_at(path, "/Garment/Tshirt")
    with no_diagnostics():
        for f in (1, 2):
            np.testing.assert_allclose(world_points(prim, Usd.TimeCode(f)), garment_points(f), atol=1e-5)
    assert points_time_samples(prim) == [1.0, 2.0]


def test_topology_and_fingerprint(tmp_path):
    a = read_topology(prim_at(write_baked_character(tmp_path / "a.usdc"), "/Character/Body"))
    b = read_topology(prim_at(write_baked_character(tmp_path / "b.usdc", scale=(2, 1, 1)), "/Character/Body"))
    c = read_topology(prim_at(write_baked_character(tmp_path / "c.usdc", break_topology=True), "/Character/Body"))
    assert a.fingerprint == b.fingerprint != c.fingerprint
    assert a.fingerprint == connectivity_fingerprint(a.counts.astype(np.int64), a.indices.astype(np.int64))
    assert a.num_points == len(body_points())


def test_bad_topology_is_refused(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0)] * 3))
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 7])
    stage.GetRootLayer().Save()
    with pytest.raises(TopologyError, match=r"bad\.usda:/M: invalid topology"):
        read_topology(prim_at(tmp_path / "bad.usda", "/M"))


def test_primvars_and_subsets(tmp_path):
    prim = prim_at(write_garment(tmp_path / "g.usdc"), "/Garment/Tshirt")
    pts, counts, indices, uv, uvi = tube()
    values, idx = read_uv(prim, "st")
    np.testing.assert_allclose(values, uv)
    np.testing.assert_array_equal(idx, uvi)
    assert read_uv(prim, "nope") is None
    w = read_vertex_float_primvar(prim, "refit:tightness", len(pts))
    np.testing.assert_allclose(w, np.linspace(0.5, 1.5, len(pts)), rtol=1e-6)
    subsets = subset_vertices(prim, "region")
    assert set(subsets) == {"collar", "body"}
    # the collar is the last row of 12 faces: its vertices are the top two rings
    np.testing.assert_array_equal(subsets["collar"], np.arange(24, 48))


def test_vertex_uv_expands_to_face_varying(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "v.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0), Gf.Vec3f(1, 1, 0), Gf.Vec3f(0, 1, 0)]))
    mesh.CreateFaceVertexCountsAttr([3, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 0, 2, 3])
    pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
    pv.Set(Vt.Vec2fArray([(0, 0), (1, 0), (1, 1), (0, 1)]))
    values, idx = read_uv(mesh.GetPrim(), "st")
    np.testing.assert_array_equal(idx, [0, 1, 2, 0, 2, 3])


def test_garment_piece_tightness_combines_primvar_and_subsets(tmp_path):
    prim = prim_at(write_garment(tmp_path / "g.usdc"), "/Garment/Tshirt")
    piece = GarmentPiece(prim, seams=True, uv_name="st", tightness_default=1.0,
                         tightness_primvar="refit:tightness", tightness_family="region",
                         tightness_subsets={"collar": 3.0, "body": 2.0})
    base = np.linspace(0.5, 1.5, 48)
    # ring 2 (24..35) is in both subsets: the larger multiplier wins
    expected = base * np.r_[np.full(24, 2.0), np.full(24, 3.0)]
    np.testing.assert_allclose(piece.tightness, expected, rtol=1e-6)
    assert piece.uv is not None and piece.times == [1.0, 2.0, 3.0]


def test_garment_without_uv_refuses_seams_unless_auto(tmp_path):
    path = write_garment(tmp_path / "g.usda")
    layer = Sdf.Layer.FindOrOpen(str(path))
    layer.GetPrimAtPath("/Garment/Tshirt").RemoveProperty(layer.GetPropertyAtPath("/Garment/Tshirt.primvars:st"))
    layer.Save()
    prim = prim_at(path, "/Garment/Tshirt")
    kw = dict(uv_name="st", tightness_default=1.0, tightness_primvar=None, tightness_family=None,
              tightness_subsets={})
    with pytest.raises(InputError, match=r"g\.usda:/Garment/Tshirt: seams are on but primvar 'st' is missing"):
        GarmentPiece(prim, seams=True, **kw)
    assert GarmentPiece(prim, seams="auto", **kw).uv is None


def test_garment_prims_resolution(tmp_path):
    stage = open_stage(write_garment(tmp_path / "g.usda"))
    root, prims = garment_mesh_prims(stage, None)
    assert root == "/Garment" and [str(p.GetPath()) for p in prims] == ["/Garment/Tshirt"]
    with pytest.raises(InputError, match=r"no prim at /Nope"):
        garment_mesh_prims(stage, ["/Nope"])


@pytest.mark.parametrize("with_blendshape, rigid", [(False, False), (True, False), (False, True)])
def test_skinned_body_world_points(tmp_path, with_blendshape, rigid):
    path = write_skel_character(tmp_path / "c.usda", scale=(1.0, 1.2, 1.0), with_blendshape=with_blendshape,
                                rigid=rigid)
    stage = open_stage(path)
    prim = resolve_body_prim(stage.GetPrimAtPath("/Character"))
    assert prim.GetPath() == "/Character/Body"
    body = BodyEvaluator(prim)
    assert body.skinned and body.time_samples() == [1.0, 2.0, 3.0]
    for f in (1, 2, 3):
        expected = body_points((1.0, 1.2, 1.0), f)
        if with_blendshape:
            expected[:3, 2] += 1.0  # the belly blend shape at full weight
        np.testing.assert_allclose(body.points(Usd.TimeCode(f)), expected, atol=1e-4)


def test_baked_body_world_points(tmp_path):
    body = BodyEvaluator(prim_at(write_baked_character(tmp_path / "c.usdc"), "/Character/Body"))
    assert not body.skinned
    np.testing.assert_allclose(body.points(Usd.TimeCode(2)), body_points(frame=2), atol=1e-5)


def test_body_prim_with_several_meshes_is_refused(tmp_path):
    path = write_baked_character(tmp_path / "c.usda")
    layer = Sdf.Layer.FindOrOpen(str(path))
    Sdf.CopySpec(layer, "/Character/Body", layer, "/Character/Body2")
    layer.Save()
    with pytest.raises(InputError, match="2 meshes under this prim"):
        resolve_body_prim(prim_at(path, "/Character"))


def test_open_stage_turns_usd_warnings_into_log_lines(tmp_path, caplog, monkeypatch):
    stage = Usd.Stage.CreateNew(str(tmp_path / "broken.usda"))
    stage.DefinePrim("/A").GetReferences().AddReference("./nothere.usda")
    stage.GetRootLayer().Save()
    del stage
    import logging

    logger = logging.getLogger("refit_pipeline")
    monkeypatch.setattr(logger, "propagate", True)  # the CLI turns it off; caplog listens at the root
    with caplog.at_level(logging.WARNING, logger="refit_pipeline"), no_diagnostics():
        opened = open_stage(tmp_path / "broken.usda")
    assert opened.GetPrimAtPath("/A")
    msgs = [r.getMessage() for r in caplog.records]
    # one line per USD warning (USD may report the same problem once per composition pass)
    assert msgs and all(m.startswith(f"{tmp_path / 'broken.usda'}: USD: ") and "\n" not in m for m in msgs)
    assert any("nothere.usda" in m for m in msgs)
