"""validate: every project check fires on a broken asset and passes on a clean one.

Real stages written with pxr into tmp_path; the checks run through pxr.UsdValidation
(the project's validators registered from Python, next to the built-in ones). Most
tests run the worker's job in this process (``isolate=False``) to stay fast; the
crash and parse-failure tests use real worker processes.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdValidation, Vt

from refit_pipeline.validate import checks
from refit_pipeline.validate import usd_validators as uv
from refit_pipeline.validate.runner import validate_stage
from synthetic_stages import write_baked_character, write_garment
from usd_diagnostics import no_diagnostics


def problems(report) -> set[tuple[str, str, str]]:
    """{(check, status, frame)} of every result that is not a pass."""
    return {(r.check, r.status, r.frame) for r in report.merged() if r.status != "pass"}


def check(path, **kw):
    return validate_stage(str(path), isolate=False, **kw)


def edit(path, fn):
    """Apply ``fn(stage)`` to a test asset written by this test (never a source asset)."""
    stage = Usd.Stage.Open(str(path))
    fn(stage)
    stage.GetRootLayer().Save()
    return path


MESH = "/Garment/Tshirt"


# -- pure numpy checks -----------------------------------------------------------------------------

def test_numpy_checks_on_a_quad_strip():
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]], float)
    counts = np.array([4, 4])
    idx = np.array([0, 1, 4, 3, 1, 2, 5, 4])
    assert checks.topology_problems(counts, idx, 6) == []
    assert "out of range" in checks.topology_problems(counts, np.r_[idx[:-1], 9], 6)[0]
    assert "sum to" in checks.topology_problems(np.array([4, 3]), idx, 6)[0]
    np.testing.assert_allclose(checks.face_areas(pts, counts, idx), [1.0, 1.0])
    assert checks.degenerate_faces(pts, counts, idx).size == 0
    flat = pts.copy()
    flat[[4, 5]] = flat[[1, 2]]  # second quad collapses onto a line
    assert checks.degenerate_faces(flat, counts, idx).tolist() == [1]
    assert checks.nonmanifold_edges(counts, idx).size == 0
    # a triangle on edge 1-4 (a third face there) that also repeats the direction 0->1
    assert checks.nonmanifold_edges(np.r_[counts, 3], np.r_[idx, 1, 4, 0]).tolist() == [[0, 1], [1, 4]]
    assert checks.nonfinite_points(np.r_[pts, [[np.nan, 0, 0]]]).tolist() == [6]
    edges = checks.unique_edges(counts, idx)
    assert len(edges) == 7
    assert checks.edge_distortion(pts, 3 * pts, edges).max() == pytest.approx(0)  # scale is not distortion
    stretched = pts.copy()
    stretched[:, 0] *= 2
    assert checks.edge_distortion(pts, stretched, edges).max() > 0.4


# -- the validators through pxr --------------------------------------------------------------------

def test_project_validators_are_registered_with_pxr():
    reg = UsdValidation.ValidationRegistry()
    names = {m.name for m in reg.GetValidatorMetadataForKeyword(uv.KEYWORD)}
    assert names == set(uv.VALIDATORS)
    # they compose with the built-in ones in one context
    ctx = UsdValidation.ValidationContext(keywords=[uv.KEYWORD, "UsdGeomValidators"])
    stage = Usd.Stage.CreateInMemory()
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr(Vt.Vec3fArray([(0, 0, 0), (1, 0, 0), (0, 1, 0)]))
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 5])
    ids = {e.GetIdentifier() for e in ctx.Validate(stage)}
    assert "refitPipeline:MeshTopology.InvalidTopology" in ids
    assert any(i.startswith("usdGeomValidators:StageMetadataChecker") for i in ids)  # no upAxis/units


def test_clean_garment_passes_every_check(tmp_path):
    path = write_garment(tmp_path / "g.usda")
    with no_diagnostics():
        report = check(path, role="garment")
    assert problems(report) == set()
    assert report.exit_code == 0
    ran = {r.check for r in report.results}
    assert set(uv.VALIDATORS) <= ran
    assert "usdGeomValidators:StageMetadataChecker" in ran  # built-ins ran too
    # time-dependent checks report per frame, the others once per prim
    frames = {r.frame for r in report.results if r.check == uv.FINITE}
    assert frames == {"1", "2", "3"}
    assert {r.frame for r in report.results if r.check == uv.TOPOLOGY} == {""}


def test_clean_body_passes(tmp_path):
    path = write_baked_character(tmp_path / "c.usda")
    assert problems(check(path, role="body", prim="/Character/Body")) == set()


def test_bad_topology_fires_mesh_topology(tmp_path):
    path = write_garment(tmp_path / "g.usda")

    def breaks(stage):
        attr = UsdGeom.Mesh(stage.GetPrimAtPath(MESH)).GetFaceVertexIndicesAttr()
        idx = list(attr.Get())
        idx[0] = 999
        attr.Set(idx)

    edit(path, breaks)
    assert problems(check(path)) == {(uv.TOPOLOGY, "fail", "")}


def test_nan_point_fires_points_finite_at_that_frame(tmp_path):
    path = write_garment(tmp_path / "g.usda")

    def nan(stage):
        attr = UsdGeom.Mesh(stage.GetPrimAtPath(MESH)).GetPointsAttr()
        pts = np.asarray(attr.Get(2.0)).copy()
        pts[5, 1] = np.nan
        attr.Set(Vt.Vec3fArray.FromNumpy(pts), 2.0)

    edit(path, nan)
    report = check(path)
    assert problems(report) == {(uv.FINITE, "fail", "2")}
    assert "1 points are NaN" in next(r.message for r in report.results if r.status == "fail")


def test_collapsed_face_fires_degenerate_faces(tmp_path):
    path = write_garment(tmp_path / "g.usda")

    def collapse(stage):
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(MESH))
        face = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())[:4]
        attr = mesh.GetPointsAttr()
        pts = np.asarray(attr.Get(3.0)).copy()
        pts[face] = pts[face[0]]
        attr.Set(Vt.Vec3fArray.FromNumpy(pts), 3.0)

    edit(path, collapse)
    assert problems(check(path, role="garment")) == {(uv.DEGENERATE, "warn", "3")}


def _fin_stage(path):
    """Three triangles on one edge (a fin): non-manifold, otherwise valid."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    root = UsdGeom.Xform.Define(stage, "/Garment")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, MESH)
    mesh.CreatePointsAttr(Vt.Vec3fArray([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)]))
    mesh.CreateFaceVertexCountsAttr([3, 3, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 1, 0, 3, 0, 1, 4])
    stage.GetRootLayer().Save()
    return path


def test_fin_warns_for_a_garment_and_fails_for_a_body(tmp_path):
    path = _fin_stage(tmp_path / "fin.usda")
    assert problems(check(path, role="garment")) == {(uv.NONMANIFOLD, "warn", "")}
    report = check(path, role="body", prim=MESH)
    assert problems(report) == {(uv.NONMANIFOLD, "fail", "")}
    assert report.exit_code == 1
    assert check(path, role="garment").exit_code == 0
    assert check(path, role="garment", strict=True).exit_code == 1


def test_uv_with_wrong_size_or_interpolation_fires_primvar_sizes(tmp_path):
    short = write_garment(tmp_path / "short.usda")

    def truncate(stage):
        pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(MESH)).GetPrimvar("st")
        pv.BlockIndices()
        pv.Set(Vt.Vec2fArray([(0, 0)] * 5))

    edit(short, truncate)
    report = check(short)
    assert problems(report) == {(uv.PRIMVARS, "fail", "")}
    assert "has 5 elements, the mesh needs 144" in next(r.message for r in report.results if r.status == "fail")

    uniform = write_garment(tmp_path / "uniform.usda")

    def make_uniform(stage):
        pv = UsdGeom.PrimvarsAPI(stage.GetPrimAtPath(MESH)).GetPrimvar("st")
        pv.SetInterpolation(UsdGeom.Tokens.uniform)

    edit(uniform, make_uniform)
    report = check(uniform)
    assert problems(report) == {(uv.PRIMVARS, "fail", "")}
    assert "uniform interpolation" in next(r.message for r in report.results if r.status == "fail")


def test_requested_frame_without_a_sample_fires_time_samples(tmp_path):
    path = write_garment(tmp_path / "g.usda", frames=(1, 2, 3))
    assert problems(check(path, frames=(1, 2, 3))) == set()
    assert problems(check(path, frames=(2, 4))) == {(uv.TIME_SAMPLES, "fail", "4")}


def test_missing_stage_metadata_fires_the_builtin_validator(tmp_path):
    path = write_garment(tmp_path / "g.usda")
    edit(path, lambda stage: stage.GetRootLayer().pseudoRoot.ClearInfo("upAxis"))
    assert problems(check(path)) == {("usdGeomValidators:StageMetadataChecker", "fail", "")}


def test_missing_reference_is_reported(tmp_path):
    path = write_garment(tmp_path / "g.usda")
    layer = Sdf.Layer.FindOrOpen(str(path))
    Sdf.CreatePrimInLayer(layer, "/Extra").referenceList.Prepend(Sdf.Reference("./missing.usda"))
    layer.Save()
    with no_diagnostics():  # reported as results, nothing on stderr
        found = problems(check(path))
    assert found == {("refitPipeline:OpenStage", "warn", ""),  # USD's warning on open
                     ("usdValidation:CompositionErrorTest", "fail", ""),
                     ("usdUtilsValidators:MissingReferenceValidator", "fail", "")}


def test_missing_or_meshless_prim_fires_prims(tmp_path):
    path = write_garment(tmp_path / "g.usda")
    assert problems(check(path, role="body", prim="/Nope")) == {("refitPipeline:Prims", "fail", "")}
    edit(path, lambda stage: UsdGeom.Xform.Define(stage, "/Garment/Empty"))
    report = check(path, role="garment", prim="/Garment/Empty")
    assert problems(report) == {("refitPipeline:Prims", "fail", "")}
    assert any("no Mesh at or under this prim" in r.message for r in report.results)


# -- worker processes ------------------------------------------------------------------------------

def test_unparsable_file_is_a_reported_failure(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text("#usda 1.0\ndef Mesh \"M\" (\n")
    report = validate_stage(str(bad))  # in a worker process
    assert problems(report) == {("refitPipeline:OpenStage", "fail", "")}
    assert "cannot open USD stage" in report.merged()[0].message


def test_worker_crash_is_a_reported_failure(tmp_path, monkeypatch):
    path = write_garment(tmp_path / "crashes_parser.usda")
    monkeypatch.setenv("REFIT_PIPELINE_VALIDATE_FAULT", "crashes_parser")  # the worker segfaults
    report = validate_stage(str(path))
    assert problems(report) == {("refitPipeline:Worker", "fail", "")}
    assert "crashed (SIGSEGV)" in report.merged()[0].message
    assert report.exit_code == 1


def test_worker_that_hangs_is_killed_and_reported(tmp_path, monkeypatch):
    path = write_garment(tmp_path / "hangs_parser.usda")
    monkeypatch.setenv("REFIT_PIPELINE_VALIDATE_FAULT", "hang:hangs_parser")
    report = validate_stage(str(path), timeout=2)
    assert problems(report) == {("refitPipeline:Worker", "fail", "")}
    assert "timed out after 2 s" in report.merged()[0].message
