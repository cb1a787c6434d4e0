"""validate CONFIG: cross-asset input checks, refit outputs and quality gates, reports, CLI.

One synthetic project (three characters, a shirt + jacket layer group) is refit once
per module; each test copies it and breaks one thing (an output file or a config key,
never a source asset of the repository) and checks that exactly the expected check fires.
"""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Vt

from conftest import SYNTHETIC_CONFIG
from refit_pipeline.cli import main
from refit_pipeline.validate.runner import validate_config
from synthetic_stages import write_baked_character, write_garment, write_sample_like_set


@pytest.fixture(scope="module")
def refit_project(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("project")
    write_sample_like_set(root)
    (root / "config.yaml").write_text(SYNTHETIC_CONFIG)
    assert main(["-q", "run", str(root / "config.yaml"), "--progress", "none"]) == 0
    return root


@pytest.fixture
def project(refit_project, tmp_path) -> Path:
    dst = tmp_path / "p"
    shutil.copytree(refit_project, dst)
    return dst


def problems(report) -> set[tuple[str, str, str, str]]:
    """{(subject, check, status, frame)} of every result that is not a pass."""
    return {(r.subject, r.check, r.status, r.frame) for r in report.merged() if r.status != "pass"}


def validate(root: Path, **kw):
    return validate_config(str(root / "config.yaml"), isolate=False, **kw)


def set_config(root: Path, text: str) -> None:
    (root / "config.yaml").write_text(text)


def edit_task_points(task: Path, prim: str, frame: float, fn) -> None:
    """Rewrite one frame of a task file's points (an output of the run, not a source)."""
    layer = Sdf.Layer.FindOrOpen(str(task))
    attr = layer.GetAttributeAtPath(f"{prim}.points")
    pts = np.asarray(layer.QueryTimeSample(attr.path, frame), dtype=np.float64)
    layer.SetTimeSample(attr.path, frame, Vt.Vec3fArray.FromNumpy(fn(pts).astype(np.float32)))
    layer.Save()


def test_clean_project_passes_inputs_and_outputs(project):
    report = validate(project)
    assert problems(report) == set()
    assert report.exit_code == 0
    checks = {r.check for r in report.results}
    for name in ("refitPipeline:Connectivity", "refitPipeline:Units", "refitPipeline:DistanceToBody",
                 "refitPipeline:OutputVariant", "refitPipeline:OutputFrame", "refitPipeline:EdgeDistortion",
                 "refitPipeline:InsideBody", "refitPipeline:TightnessDeviation", "refitPipeline:MeshTopology"):
        assert name in checks
    # outputs are checked per garment x target x frame
    gates = {(r.subject, r.frame) for r in report.results if r.check == "refitPipeline:InsideBody"}
    assert gates == {(f"outputs.{g}.{t}", f) for g in ("shirt", "jacket") for t in ("wide", "tall")
                     for f in ("1", "2", "3")}


def test_inputs_only_when_there_are_no_outputs(project):
    shutil.rmtree(project / "out")
    report = validate(project)
    assert problems(report) == set()
    assert not any(r.subject.startswith("outputs.") for r in report.results)
    report = validate(project, outputs=True)
    found = problems(report)
    assert {c for _, c, _, _ in found} == {"refitPipeline:OpenStage"}  # the assemblies are missing
    assert {s for s, *_ in found} == {"outputs.shirt.wide", "outputs.shirt.tall",
                                      "outputs.jacket.wide", "outputs.jacket.tall"}


def test_target_with_other_connectivity_fires_connectivity(project):
    write_baked_character(project / "characters/odd.usda", break_topology=True)
    set_config(project, SYNTHETIC_CONFIG.replace(
        "characters:\n", "characters:\n  odd: {stage: characters/odd.usda}\n"))
    found = problems(validate(project, outputs=False))
    assert found == {(f"inputs.garment.{g}", "refitPipeline:Connectivity", "fail", "") for g in ("shirt", "jacket")} | {
        # the flipped quad also repeats edge directions: a body must be a manifold, oriented surface
        ("inputs.character.odd", "refitPipeline:NonManifoldEdges", "fail", "")}


@pytest.mark.parametrize("policy, status", [("convert", "warn"), ("error", "fail")])
def test_body_in_other_units_fires_units(project, policy, status):
    write_baked_character(project / "characters/metres.usda", scale=(0.01, 0.01, 0.01), meters_per_unit=1.0)
    set_config(project, SYNTHETIC_CONFIG.replace(
        "characters:\n", "characters:\n  metres: {stage: characters/metres.usda}\n") + f"units: {policy}\n")
    found = problems(validate(project, outputs=False))
    assert found == {(f"inputs.garment.{g}", "refitPipeline:Units", status, "") for g in ("shirt", "jacket")}


def test_garment_far_from_its_body_fires_distance_to_body(project):
    write_garment(project / "garments/shirt.usdc", name="Shirt", radius=(40.0, 40.0))  # a copy, not a source
    found = problems(validate(project, outputs=False))
    assert found == {("inputs.garment.shirt", "refitPipeline:DistanceToBody", "fail", f) for f in ("1", "2", "3")}


def test_missing_target_variant_fires_output_variant(project):
    shutil.rmtree(project / "out")
    assert main(["-q", "run", str(project / "config.yaml"), "--target", "wide", "--progress", "none"]) == 0
    found = problems(validate(project))
    assert found == {(f"outputs.{g}.tall", "refitPipeline:OutputVariant", "fail", "") for g in ("shirt", "jacket")}


def test_nan_in_a_task_file_fires_output_frame(project):
    def nan(p):
        p[3] = np.nan
        return p

    edit_task_points(project / "out/tasks/shirt/wide.usdc", "/Garment/Shirt", 2.0, nan)
    found = problems(validate(project))
    assert found == {("outputs.shirt.wide", "refitPipeline:OutputFrame", "fail", "2")}


def test_garment_pushed_into_the_body_fires_inside_and_tightness(project):
    def shrink(p):  # a uniform scale (no edge distortion) that puts it inside the body
        centre = p.mean(0)
        return centre + 0.3 * (p - centre)

    edit_task_points(project / "out/tasks/jacket/tall.usdc", "/Garment/Jacket", 3.0, shrink)
    found = problems(validate(project))
    assert found == {("outputs.jacket.tall", "refitPipeline:InsideBody", "fail", "3"),
                     ("outputs.jacket.tall", "refitPipeline:TightnessDeviation", "fail", "3")}


@pytest.mark.parametrize("gate, check", [("edge_distortion_p95", "refitPipeline:EdgeDistortion"),
                                         ("tightness_deviation_p95", "refitPipeline:TightnessDeviation")])
def test_quality_gates_come_from_the_config(project, gate, check):
    text = SYNTHETIC_CONFIG.replace("    layer_group: upper\n    tightness:",
                                    f"    layer_group: upper\n    quality: {{{gate}: 1.0e-6}}\n    tightness:")
    set_config(project, text)
    report = validate(project)
    found = problems(report)
    assert found == {("outputs.shirt." + t, check, "fail", f) for t in ("wide", "tall") for f in ("1", "2", "3")}
    r = next(r for r in report.merged() if r.status == "fail")
    assert r.limit == 1e-6 and r.value > r.limit


def test_unknown_quality_key_is_a_config_error(project, capsys):
    set_config(project, SYNTHETIC_CONFIG.replace("    layer_group: upper\n    tightness:",
                                                 "    layer_group: upper\n    quality: {inside: 1}\n    tightness:"))
    assert main(["validate", str(project / "config.yaml")]) == 2
    err = capsys.readouterr().err
    assert "garments.shirt.quality.inside: unknown key" in err and "Traceback" not in err


def test_junit_and_json_reports(project):
    edit_task_points(project / "out/tasks/shirt/wide.usdc", "/Garment/Shirt", 1.0, lambda p: p * np.nan)
    report = validate(project)
    junit, js = project / "r/junit.xml", project / "r/report.json"
    report.write_junit(junit)
    report.write_json(js)
    summary = report.summary()
    assert "FAIL [outputs.shirt.wide] refitPipeline:OutputFrame" in summary
    assert summary.splitlines()[-1].startswith("validate ") and "1 failed" in summary
    tree = ET.parse(junit).getroot()
    cases = tree.findall("./testsuite/testcase")
    assert int(tree.get("tests")) == len(cases) > 100
    assert int(tree.get("failures")) == 1
    for suite in tree.findall("testsuite"):  # unique names per suite, as CI servers need
        names = [c.get("name") for c in suite.findall("testcase")]
        assert len(names) == len(set(names))
    failed = [c for c in cases if c.find("failure") is not None]
    assert [c.get("name") for c in failed] == ["refitPipeline:OutputFrame /Garment/Shirt @ frame 1"]
    assert failed[0].get("classname") == "outputs.shirt.wide"
    data = json.loads(js.read_text())
    assert data["exit_code"] == 1 and data["counts"]["fail"] == 1
    assert len(data["results"]) == len(cases)


def test_cli_exit_codes_on_a_stage(tmp_path, capsys):
    good = write_garment(tmp_path / "g.usda", frames=(1, 2))
    junit = tmp_path / "junit.xml"
    assert main(["validate", str(good), "--junit", str(junit)]) == 0
    assert ET.parse(junit).getroot().get("failures") == "0"
    assert main(["validate", str(good), "--frames", "1-3"]) == 1  # frame 3 has no sample
    assert "FAIL [stage.g] refitPipeline:TimeSamples" in capsys.readouterr().out
    assert main(["validate", str(good), "--frames", "x"]) == 2
    assert main(["validate", str(tmp_path / "missing.usda")]) == 2
    assert main(["validate", str(good), "--outputs"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "--outputs/--output-dir: only for a config" in err


@pytest.mark.slow
def test_cli_on_a_config_with_worker_processes(project, capsys):
    junit = project / "junit.xml"
    assert main(["validate", str(project / "config.yaml"), "--junit", str(junit), "--jobs", "2"]) == 0
    assert "ok:" in capsys.readouterr().out
    assert ET.parse(junit).getroot().get("failures") == "0"


def test_broken_source_garment_is_reported_without_internal_errors(project):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(project / "garments/shirt.usdc"))  # the test's copy
    attr = UsdGeom.Mesh(stage.GetPrimAtPath("/Garment/Shirt")).GetPointsAttr()
    pts = np.asarray(attr.Get(2.0)).copy()
    pts[0] = np.nan
    attr.Set(Vt.Vec3fArray.FromNumpy(pts), 2.0)
    stage.GetRootLayer().Save()
    report = validate(project)
    found = {(s, c) for s, c, _, _ in problems(report)}
    assert ("inputs.garment.shirt", "refitPipeline:PointsFinite") in found
    assert ("outputs.shirt.source", "refitPipeline:Prims") in found
    assert "refitPipeline:Worker" not in {c for _, c in found}  # no internal error
    assert report.exit_code == 1


def test_a_waived_input_check_is_reported_with_its_reason_and_outputs_stay_strict(project, capsys):
    """Studio stages often have no defaultPrim although the config names every prim: one
    documented waiver (config or --waive) lets validate pass, with the reason in every report;
    the same check name does not waive anything on outputs."""
    layer = Sdf.Layer.FindOrOpen(str(project / "garments/shirt.usdc"))
    layer.defaultPrim = ""
    layer.Save()
    named = SYNTHETIC_CONFIG.replace("    stage: garments/shirt.usdc\n", "    stage: garments/shirt.usdc\n"
                                     "    prim: /Garment/Shirt\n")
    set_config(project, named)
    found = problems(validate(project))
    assert found == {("inputs.garment.shirt", "usdValidation:StageMetadataChecker", "fail", "")}
    reason = "studio stages have no defaultPrim; the config names every prim"
    set_config(project, named + f'validate:\n  waive:\n    "usdValidation:StageMetadataChecker": "{reason}"\n'
               '    "refitPipeline:InsideBody": "not an input check: outputs stay strict"\n')
    task = project / "out/tasks/jacket/tall.usdc"
    saved = task.read_bytes()
    edit_task_points(task, "/Garment/Jacket", 3.0, lambda p: p.mean(0) + 0.3 * (p - p.mean(0)))  # into the body
    report = validate(project)
    waived = [r for r in report.merged() if r.status == "waived"]
    assert [(r.subject, r.check) for r in waived] == [("inputs.garment.shirt", "usdValidation:StageMetadataChecker")]
    assert waived[0].message.startswith(f"waived ({reason}): ")
    assert problems(report) - {("inputs.garment.shirt", "usdValidation:StageMetadataChecker", "waived", "")} == {
        ("outputs.jacket.tall", "refitPipeline:InsideBody", "fail", "3"),
        ("outputs.jacket.tall", "refitPipeline:TightnessDeviation", "fail", "3")}
    assert report.counts()["waived"] == 1 and "1 waived" in report.summary()
    junit = project / "junit.xml"
    report.write_junit(junit)
    case = next(c for c in ET.parse(junit).getroot().iter("testcase")
                if c.get("name").startswith("usdValidation:StageMetadataChecker") and c.find("skipped") is not None)
    assert reason in case.find("skipped").get("message")
    # the CLI's --waive adds to the config's waivers
    task.write_bytes(saved)
    Sdf.Layer.FindOrOpen(str(task)).Reload()
    set_config(project, named)
    config = str(project / "config.yaml")
    assert main(["validate", config]) == 1
    assert main(["validate", config, "--waive", f"usdValidation:StageMetadataChecker={reason}"]) == 0
    assert main(["validate", config, "--waive", "no-reason"]) == 2
    assert "--waive: expected CHECK=REASON" in capsys.readouterr().err
