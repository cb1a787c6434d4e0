"""Convergence that says what happened: the engine's record per refit, through every output.

Real runs on the synthetic stages (tests/synthetic_stages.py): the record in the task
layers' customData per frame, the manifest's and farm records' summaries, the WARNING
log lines, validate's ``refitPipeline:Convergence`` gate (warn, fail with --strict,
skip for outputs without a record), and byte-identical re-runs. No test depends on a
refit's exact figures: a refit is forced not to converge by one round at a tolerance
far below what any refit reaches in one round, and properties are checked between the
record, the manifest and the report.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd

from conftest import SYNTHETIC_CONFIG, tree_hashes
from refit_pipeline.cli import main
from refit_pipeline.validate.runner import validate_config

PRIMS = {"shirt": "/Garment/Shirt", "jacket": "/Garment/Jacket"}
TARGETS = ("wide", "tall")
FRAMES = ("1", "2", "3")
RECORD_KEYS = {"converged": bool, "rounds": int, "residual": float, "rebind_residual": float,
               "tolerance": float, "residual_ratio": float, "refused_rebindings": int, "locked_vertices": int,
               "transport_fallbacks": int}
SUMMARY_KEYS = {"frames", "not_converged", "worst_residual_ratio", "worst_frame", "refused_rebindings",
                "transport_fallbacks"}
# one round, and a tolerance (a fraction of the garment's size) that no refit meets after
# one round: 1e-9 is far below the float32 precision the points are written with
NOT_CONVERGING = SYNTHETIC_CONFIG.replace("solver: {max_iterations: 10}",
                                         "solver: {max_iterations: 1, tolerance: 1.0e-9}")
CONVERGENCE = "refitPipeline:Convergence"


def _run(config: Path, *args) -> int:
    return main(["-q", "run", str(config), "--progress", "none", *map(str, args)])


def _task_records(task: Path, prim: str) -> dict[str, dict]:
    layer = Sdf.Layer.FindOrOpen(str(task))  # held: a spec does not keep its layer alive
    return dict(layer.GetPrimAtPath(prim).customData["refit"]["convergence"])


def _composed_records(assembly: Path, prim: str, variant: str) -> dict:
    stage = Usd.Stage.Open(str(assembly))
    stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection(variant)
    return stage.GetPrimAtPath(prim).GetCustomDataByKey("refit:convergence") or {}


def _results(report, check=CONVERGENCE):
    return [r for r in report.merged() if r.check == check]


@pytest.fixture
def not_converging(assets) -> Path:
    path = assets["root"] / "config.yaml"
    path.write_text(NOT_CONVERGING)
    return path


def test_task_layers_and_manifest_record_convergence_per_frame(config_file, assets):
    assert _run(config_file) == 0
    out = assets["root"] / "out"
    manifest = json.loads((out / "manifest.json").read_text())["tasks"]
    for target in TARGETS:
        per_garment = []
        for garment, prim in PRIMS.items():
            records = _task_records(out / "tasks" / garment / f"{target}.usdc", prim)
            assert set(records) == set(FRAMES)  # one record per frame, keyed like "1"
            for rec in records.values():
                assert {k: type(v) for k, v in rec.items()} == RECORD_KEYS
                assert rec["tolerance"] > 0 and rec["residual"] >= 0 and rec["rounds"] >= 1
                assert rec["converged"] == (rec["residual"] < rec["tolerance"])
                assert math.isclose(rec["residual_ratio"], rec["residual"] / rec["tolerance"], rel_tol=1e-5)
            # what a shot sees through the assembly's variant is the task file's record
            assert _composed_records(out / "garments" / f"{garment}.usda", prim, target) == records
            per_garment.append(records)
        # the layer group is one refit: both garments carry the same record
        assert per_garment[0] == per_garment[1]
        records = per_garment[0]
        summary = manifest[f"upper__{target}"]["convergence"]
        assert set(summary) == SUMMARY_KEYS
        assert summary["frames"] == 3
        assert summary["not_converged"] == [f for f in FRAMES if not records[f]["converged"]]
        assert summary["worst_residual_ratio"] == max(r["residual_ratio"] for r in records.values())
        assert records[summary["worst_frame"]]["residual_ratio"] == summary["worst_residual_ratio"]
        assert summary["refused_rebindings"] == sum(r["refused_rebindings"] for r in records.values())
        assert summary["transport_fallbacks"] == sum(r["transport_fallbacks"] for r in records.values())
    # the synthetic refits converge at the config's settings, and validate says so
    report = validate_config(str(config_file), isolate=False)
    gate = _results(report)
    assert {(r.subject, r.frame) for r in gate} == {(f"outputs.{g}.{t}", f) for g in PRIMS for t in TARGETS
                                                     for f in FRAMES}
    assert {r.status for r in gate} == {"pass"} and all(r.value < r.limit == 1.0 for r in gate)
    assert report.exit_code == 0
    assert validate_config(str(config_file), isolate=False, strict=True).exit_code == 0


def test_not_converged_refit_warns_in_the_log_and_validate_and_fails_strict(not_converging, assets, capsys):
    assert _run(not_converging) == 0  # not converging is reported, not a failed task
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "not converged" in line]
    assert len(lines) == len(TARGETS) * len(FRAMES)  # one per refit: target x frame
    for target in TARGETS:
        for f in FRAMES:
            line = next(x for x in lines if f"upper -> {target} frame {f}:" in x)
            assert line.startswith("WARNING") and "1 rounds" in line and "vs tolerance" in line
    out = assets["root"] / "out"
    manifest = json.loads((out / "manifest.json").read_text())["tasks"]
    for target in TARGETS:
        assert manifest[f"upper__{target}"]["convergence"]["not_converged"] == list(FRAMES)
        assert manifest[f"upper__{target}"]["convergence"]["worst_residual_ratio"] > 1

    report = validate_config(str(not_converging), isolate=False)
    gate = _results(report)
    assert {(r.subject, r.status, r.frame) for r in gate} == {
        (f"outputs.{g}.{t}", "warn", f) for g in PRIMS for t in TARGETS for f in FRAMES}
    assert all(r.value > r.limit and "not converged: 1 rounds" in r.message for r in gate)
    # only the convergence gate complains: the points themselves pass the quality gates
    assert {r.check for r in report.merged() if r.status != "pass"} == {CONVERGENCE}
    assert report.exit_code == 0

    strict = validate_config(str(not_converging), isolate=False, strict=True)
    assert strict.exit_code == 1
    assert strict.summary().count("FAIL [outputs.") == len(gate)
    junit, js = assets["root"] / "r/junit.xml", assets["root"] / "r/report.json"
    strict.write_junit(junit)
    strict.write_json(js)
    failed = [c for c in ET.parse(junit).getroot().iter("testcase") if c.find("failure") is not None]
    assert len(failed) == len(gate) and {c.find("failure").get("type") for c in failed} == {CONVERGENCE}
    assert {c.get("name") for c in failed if c.get("classname") == "outputs.shirt.wide"} == {
        f"{CONVERGENCE} /Garment @ frame {f}" for f in FRAMES}
    data = json.loads(js.read_text())
    assert data["exit_code"] == 1 and data["counts"]["warn"] == len(gate)
    assert {r["status"] for r in data["results"] if r["check"] == CONVERGENCE} == {"warn"}

    # the CLI: exit 0 by default, 1 with --strict
    assert main(["validate", str(not_converging)]) == 0
    assert main(["validate", str(not_converging), "--strict"]) == 1
    assert f"FAIL [outputs.jacket.tall] {CONVERGENCE}" in capsys.readouterr().out


def test_outputs_without_a_record_are_a_skip_not_a_failure(config_file, assets):
    assert _run(config_file) == 0
    out = assets["root"] / "out"
    for task in (out / "tasks").rglob("*.usdc"):  # as written before convergence was recorded
        layer = Sdf.Layer.FindOrOpen(str(task))
        for prim in PRIMS.values():
            spec = layer.GetPrimAtPath(prim)
            if spec:
                spec.ClearInfo("customData")
        layer.Save()
    for strict in (False, True):
        report = validate_config(str(config_file), isolate=False, strict=strict)
        gate = _results(report)
        # one skip per garment x target, naming why
        assert {(r.subject, r.status, r.frame) for r in gate} == {
            (f"outputs.{g}.{t}", "skip", "") for g in PRIMS for t in TARGETS}
        assert all("no convergence record" in r.message for r in gate)
        assert report.exit_code == 0
        assert report.counts()["skip"] == len(gate)
        assert "4 skipped" in report.summary().splitlines()[-1]
        assert sum(line.startswith("info [") for line in report.summary().splitlines()) == len(gate)
    junit = assets["root"] / "junit.xml"
    report.write_junit(junit)
    root = ET.parse(junit).getroot()
    assert root.get("failures") == "0" and root.get("skipped") == str(len(gate))
    skipped = [c for c in root.iter("testcase") if c.find("skipped") is not None]
    assert len(skipped) == len(gate) and all(c.get("name") == f"{CONVERGENCE} /Garment" for c in skipped)


def test_records_are_byte_identical_across_reruns_workers_and_force(not_converging, assets):
    assert _run(not_converging) == 0
    out = assets["root"] / "out"
    first = tree_hashes(out)
    assert _run(not_converging) == 0  # up to date: nothing rewritten
    assert tree_hashes(out) == first
    assert _run(not_converging, "--force") == 0
    assert tree_hashes(out) == first
    # frames split between two worker processes: records merged back per frame
    assert _run(not_converging, "--force", "--workers", "2") == 0
    assert tree_hashes(out) == first


def test_farm_chunks_record_convergence_and_validate_reads_every_chunk(not_converging, assets):
    out = assets["root"] / "farm"
    assert _run(not_converging, "--output", out, "--shard", "1/1", "--chunk-size", "2") == 0
    for target in TARGETS:
        for label, frames in (("1-2", ["1", "2"]), ("3", ["3"])):
            record = json.loads((out / "records/upper" / f"{target}.{label}.json").read_text())
            assert record["convergence"]["frames"] == len(frames)
            assert record["convergence"]["not_converged"] == frames
            for garment, prim in PRIMS.items():
                assert set(_task_records(out / "tasks" / garment / f"{target}.{label}.usdc", prim)) == set(frames)
    assert main(["-q", "assemble", str(not_converging), "--output", str(out)]) == 0
    # the assembly joins the chunks with value clips; frame 3's record lives in the second chunk
    gate = _results(validate_config(str(not_converging), isolate=False, out_dir=str(out)))
    assert {(r.subject, r.status, r.frame) for r in gate} == {
        (f"outputs.{g}.{t}", "warn", f) for g in PRIMS for t in TARGETS for f in FRAMES}


def test_one_off_refit_records_and_reports_convergence(assets, tmp_path, capsys):
    out = tmp_path / "one.usda"
    assert main(["refit", "--source", f"{assets['base']}:/Character/Body",
                 "--target", f"{assets['wide']}:/Character/Body",
                 "--garment", f"{assets['shirt']}:/Garment/Shirt", "-o", str(out), "--progress", "none"]) == 0
    records = _task_records(out, "/Garment/Shirt")
    assert set(records) == set(FRAMES)
    assert all({k: type(v) for k, v in rec.items()} == RECORD_KEYS for rec in records.values())
    converged = sum(rec["converged"] for rec in records.values())
    err = capsys.readouterr().err
    assert f"wrote {out} (3 frames; converged {converged}/3, worst residual" in err


@pytest.mark.parametrize("name, value, bad, message", [
    # a ten times longer smoothing length makes the tightness 10^4 times weaker
    ("relax_length", "0.2", ("0", "-0.1"), "Input should be greater than 0"),
    # the same tightness across the body as along it
    ("normal_tightness", "1", ("0.5", "-2"), "Input should be greater than or equal to 1"),
])
def test_solver_weights_reach_the_engine(config_file, assets, capsys, name, value, bad, message):
    assert _run(config_file, "--target", "wide") == 0
    out = assets["root"] / "out"
    default = Sdf.Layer.FindOrOpen(str(out / "tasks/shirt/wide.usdc"))
    base = np.asarray(default.QueryTimeSample("/Garment/Shirt.points", 2.0))
    config_file.write_text(SYNTHETIC_CONFIG.replace("solver: {max_iterations: 10}",
                                                    f"solver: {{max_iterations: 10, {name}: {value}}}"))
    assert _run(config_file, "--target", "wide", "--output", assets["root"] / "other") == 0
    other = Sdf.Layer.FindOrOpen(str(assets["root"] / "other/tasks/shirt/wide.usdc"))
    assert not np.array_equal(np.asarray(other.QueryTimeSample("/Garment/Shirt.points", 2.0)), base)
    for text in bad:
        config_file.write_text(SYNTHETIC_CONFIG.replace("solver: {max_iterations: 10}",
                                                        f"solver: {{max_iterations: 10, {name}: {text}}}"))
        assert _run(config_file) == 2
        assert f"solver.{name}: {message}" in capsys.readouterr().err
