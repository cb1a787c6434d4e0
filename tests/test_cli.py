"""The command line: exit codes, one-line errors, refit / inspect / schema, progress output."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from pxr import Usd

from refit_pipeline.cli import main
from refit_pipeline.pipeline.config import json_schema_text
from synthetic_stages import garment_points, write_baked_character


def _cli(*args, cwd=None):
    """Run the real entry point in a subprocess (exit code, stdout, stderr)."""
    proc = subprocess.run([sys.executable, "-m", "refit_pipeline", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


def test_module_entry_point_and_exit_codes(config_file, assets, tmp_path):
    code, out, err = _cli("run", config_file, "--progress", "openjd")
    assert code == 0, err
    lines = out.splitlines()
    progress = [int(line.split(": ")[1]) for line in lines if line.startswith("openjd_progress: ")]
    assert progress and progress[-1] == 100 and progress == sorted(progress)
    assert any(line.startswith("openjd_status: done: upper__wide") for line in lines)
    assert "Traceback" not in err
    # bad config -> 2, one line naming file:line:key
    bad = config_file.with_name("bad.yaml")
    bad.write_text(config_file.read_text().replace("solver: {max_iterations: 10}", "solver: {max_iter: 10}"))
    code, out, err = _cli("run", bad)
    assert code == 2
    assert err.strip().splitlines() == [f"config error: {bad}:16:10: solver.max_iter: unknown key"]
    # bad input asset -> 3
    code, _, err = _cli("inspect", tmp_path / "nothere.usda")
    assert code == 3 and err.strip() == f"input error: {tmp_path / 'nothere.usda'}: file not found"
    # usage error -> 2
    code, _, err = _cli("run")
    assert code == 2 and "Missing argument 'CONFIG'" in err


def test_internal_errors_are_one_line_unless_debug(config_file, assets):
    # a directory where a task file must go makes the write fail (not a bad input): exit 4
    (assets["root"] / "out/tasks/shirt/wide.usdc").mkdir(parents=True)
    code, _, err = _cli("run", config_file, "--progress", "none")
    assert code == 4
    assert "error: task upper__wide:" in err and "Traceback" not in err


def test_debug_shows_traceback(tmp_path):
    code, _, err = _cli("--debug", "inspect", tmp_path / "nothere.usda")
    assert code == 3 and "Traceback" in err


def test_refit_one_off(assets, tmp_path):
    out = tmp_path / "one" / "wide_shirt.usdc"
    code = main(["-q", "refit", "--source", f"{assets['base']}:/Character/Body",
                 "--target", f"{assets['wide']}:/Character/Body",
                 "--garment", f"{assets['shirt']}:/Garment/Shirt", "-o", str(out), "--progress", "none"])
    assert code == 0
    stage = Usd.Stage.Open(str(out))
    attr = stage.GetPrimAtPath("/Garment/Shirt").GetAttribute("points")
    assert attr.GetTimeSamples() == [1.0, 2.0, 3.0]  # every frame the garment has
    for t in (1, 2, 3):
        pts = np.asarray(attr.Get(t))
        assert np.abs(pts - garment_points(t)).max() > 0.3
        # wide body is 1.2x in X: the refit garment widens
        assert np.ptp(pts[:, 0]) > 1.1 * np.ptp(garment_points(t)[:, 0])
    # the garment asset is referenced, not copied: topology comes from the source
    assert stage.GetPrimAtPath("/Garment/Shirt").GetTypeName() == "Mesh"
    assert len(out.read_bytes()) < 20_000


def test_refit_one_off_frames_and_skinned_target(assets, tmp_path):
    out = tmp_path / "tall.usda"
    assert main(["-q", "refit", "--source", f"{assets['base']}:/Character/Body", "--target", f"{assets['tall']}",
                 "--garment", str(assets["jacket"]), "-o", str(out), "--frames", "2", "--tightness", "2",
                 "--progress", "none"]) == 0
    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath("/Garment/Jacket").GetAttribute("points").GetTimeSamples() == [2.0]


def test_refit_one_off_connectivity_mismatch(assets, tmp_path, capsys):
    bad = write_baked_character(tmp_path / "bad.usdc", break_topology=True)
    out = tmp_path / "x.usda"
    code = main(["refit", "--source", f"{assets['base']}:/Character/Body", "--target", f"{bad}:/Character/Body",
                 "--garment", str(assets["shirt"]), "-o", str(out), "--progress", "none"])
    assert code == 3
    assert "does not share connectivity" in capsys.readouterr().err
    assert not out.exists()


def test_refit_rejects_bad_output_extension(assets, tmp_path, capsys):
    code = main(["refit", "--source", str(assets["base"]), "--target", str(assets["wide"]),
                 "--garment", str(assets["shirt"]), "-o", str(tmp_path / "x.abc")])
    assert code == 2 and "must end in .usd" in capsys.readouterr().err


def test_inspect_lists_meshes_and_skel(assets, capsys):
    assert main(["inspect", str(assets["tall"])]) == 0
    text = capsys.readouterr().out
    assert "mesh /Character/Body" in text and "points: 98" in text and "connectivity: " in text
    assert "skeleton /Character/Skeleton" in text and "3 time samples" in text
    assert main(["inspect", "--json", str(assets["shirt"])]) == 0
    info = json.loads(capsys.readouterr().out)
    mesh = info["meshes"][0]
    assert mesh["path"] == "/Garment/Shirt" and mesh["timeSamples"] == 3 and mesh["frames"] == "1-3"
    assert any(p.startswith("st (faceVarying, indexed)") for p in mesh["primvars"])
    assert any(s.startswith("collar (region") for s in mesh["subsets"])
    assert info["metersPerUnit"] == 0.01 and info["upAxis"] == "Y"


def test_inspect_shows_the_assembly_variant_set(config_file, assets, capsys):
    assert main(["-q", "run", str(config_file), "--progress", "none"]) == 0
    assert main(["inspect", str(assets["root"] / "out/garments/shirt.usda")]) == 0
    text = capsys.readouterr().out
    assert "variant set /Garment{fit}: base, tall, wide (selected: base)" in text
    assert "mesh /Garment/Shirt" in text


def test_schema_command(capsys, tmp_path):
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == json_schema_text()
    assert main(["schema", "-o", str(tmp_path / "s.json")]) == 0
    assert (tmp_path / "s.json").read_text() == json_schema_text()


def test_log_json(config_file, capsys):
    assert main(["--log-json", "run", str(config_file), "--progress", "none"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().err.splitlines() if line.startswith("{")]
    assert records and all({"level", "message", "logger"} <= set(r) for r in records)


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["refit", "--help"], ["--version"]])
def test_help_and_version(args, capsys):
    assert main(args) == 0
    assert capsys.readouterr().out


def test_usd_thread_limit_from_the_farm_keeps_errors_one_line(tmp_path):
    import os

    env = dict(os.environ, PXR_WORK_THREAD_LIMIT="1")
    proc = subprocess.run([sys.executable, "-m", "refit_pipeline", "inspect", str(tmp_path / "nothere.usda")],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 3
    assert proc.stderr.strip() == f"input error: {tmp_path / 'nothere.usda'}: file not found"
