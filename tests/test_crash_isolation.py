"""`run` survives a crash below Python (issue #17, item 3).

A stage that makes the USD reader die (a real SIGSEGV or SIGABRT of the real process,
injected with REFIT_PIPELINE_READ_FAULT in whatever process opens that file, as a
malformed file does in the parser) fails only the tasks that use it, with one line each;
every other task is refit, recorded and assembled, and the exit code says some failed.
Since the hook crashes ANY process opening the file, a run that completes proves that
only the isolated pre-flight reader ever opened it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bad_inputs.cases import make_project
from synthetic_stages import write_baked_character, write_garment

REPO = Path(__file__).resolve().parents[1]


def _project(tmp_path: Path):
    p = make_project(tmp_path)
    write_baked_character(tmp_path / "characters/tall_crashes.usdc", (1.0, 1.2, 1.0))
    write_garment(tmp_path / "garments/pants_crashes.usdc", name="Pants")
    text = p.config.read_text()
    text = text.replace("  wide: {stage: characters/wide.usdc, prim: /Character/Body}\n",
                        "  wide: {stage: characters/wide.usdc, prim: /Character/Body}\n"
                        "  tall: {stage: characters/tall_crashes.usdc, prim: /Character/Body}\n")
    text = text.replace("    targets: [wide]\n", "    targets: [wide, tall]\n")
    text = text.replace("solver:", "  pants:\n    stage: garments/pants_crashes.usdc\n    prim: /Garment/Pants\n"
                        "    source: base\n    targets: [wide, tall]\nsolver:")
    p.config.write_text(text)
    return p


def _run(p, fault: str, *extra: str, **env_extra) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), REFIT_PIPELINE_READ_FAULT=fault, **env_extra)
    return subprocess.run([sys.executable, "-m", "refit_pipeline", "-q", *p.argv, *extra], capture_output=True,
                          text=True, env=env, timeout=300)


def failed_tasks(lines: list[str]) -> list[str]:
    """The task ids of the CLI's failure lines, sorted: ``error: task ID: ...`` or, for tasks
    stopped by one problem, ``error: tasks ID, ID: ...``."""
    ids = []
    for line in lines:
        head = line.split(": ", 2)[1] if line.startswith("error: ") else ""
        ids += head.removeprefix("tasks ").removeprefix("task ").split(", ")
    return sorted(ids)


@pytest.mark.parametrize("fault, culprit, signal_name, extra", [
    ("pants_crashes", "garments/pants_crashes.usdc", "SIGSEGV", ()),
    ("abort:tall_crashes", "characters/tall_crashes.usdc", "SIGABRT", ()),
    ("pants_crashes", "garments/pants_crashes.usdc", "SIGSEGV", ("--workers", "2")),
])
def test_a_file_that_crashes_the_reader_fails_only_its_tasks(tmp_path, fault, culprit, signal_name, extra):
    p = _project(tmp_path)
    res = _run(p, fault, *extra)
    assert res.returncode == 3, res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines and all(line.startswith("error: task") for line in lines), res.stderr
    assert all(f"{tmp_path}/{culprit}: the USD reader crashed on this file ({signal_name})" in line
               for line in lines)
    failed = failed_tasks(lines)
    expected_failed = (["pants__tall", "pants__wide"] if "pants" in culprit else ["pants__tall", "shirt__tall"])
    assert failed == expected_failed
    manifest = json.loads((p.out / "manifest.json").read_text())
    ok = sorted({"shirt__wide", "shirt__tall", "pants__wide", "pants__tall"} - set(failed))
    assert sorted(manifest["tasks"]) == ok
    for t in ok:
        garment, target = t.split("__")
        assert (p.out / "tasks" / garment / f"{target}.usdc").is_file()
        assembly = (p.out / "garments" / f"{garment}.usda").read_text()
        assert f'"{target}"' in assembly
    for t in failed:
        garment, target = t.split("__")
        assert not (p.out / "tasks" / garment / f"{target}.usdc").exists()


def test_without_the_preflight_the_hook_really_crashes(tmp_path):
    # the hook is a real crash of whatever process opens the file: the test above can fail
    write_garment(tmp_path / "pants_crashes.usdc", name="Pants")
    env = dict(os.environ, PYTHONPATH=str(REPO), REFIT_PIPELINE_READ_FAULT="pants_crashes")
    res = subprocess.run([sys.executable, "-m", "refit_pipeline", "inspect", str(tmp_path / "pants_crashes.usdc")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode < 0 or res.returncode == 139, (res.returncode, res.stderr[-500:])


def test_a_worker_that_dies_mid_refit_fails_only_its_jobs(tmp_path):
    # a crash below Python during the refit (not while reading): the pool breaks, every job it
    # took down runs again alone, and only the crashing unit's tasks fail
    p = _project(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(REPO), REFIT_PIPELINE_JOB_FAULT="pants")
    res = subprocess.run([sys.executable, "-m", "refit_pipeline", "-q", *p.argv, "--workers", "2"],
                         capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 4, res.stderr
    lines = res.stderr.strip().splitlines()
    assert failed_tasks(lines) == ["pants__tall", "pants__wide"]
    assert all("the worker process died refitting pants" in line for line in lines)
    manifest = json.loads((p.out / "manifest.json").read_text())
    assert sorted(manifest["tasks"]) == ["shirt__tall", "shirt__wide"]
    assembly = (p.out / "garments" / "shirt.usda").read_text()
    assert '"wide"' in assembly and '"tall"' in assembly
    assert not (p.out / "garments" / "pants.usda").exists() or '"wide"' not in (p.out / "garments" / "pants.usda").read_text()


def test_dry_run_reports_a_crashing_body_instead_of_crashing(tmp_path):
    p = _project(tmp_path)
    res = _run(p, "abort:tall_crashes", "--dry-run")
    assert res.returncode == 3, res.stderr
    rows = [line for line in res.stdout.splitlines() if "__tall" in line]
    assert rows and all(line.startswith("bad-input") and "characters.tall" in line for line in rows), res.stdout
    errors = [line for line in res.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "the USD reader crashed on this file (SIGABRT)" in errors[0], res.stderr


def test_a_file_that_hangs_the_reader_fails_only_its_tasks(tmp_path):
    p = _project(tmp_path)
    res = _run(p, "hang:pants_crashes", REFIT_PIPELINE_READ_TIMEOUT="3")
    assert res.returncode == 3, res.stderr
    lines = res.stderr.strip().splitlines()
    assert failed_tasks(lines) == ["pants__tall", "pants__wide"]
    assert all("pants_crashes.usdc: the USD reader did not finish reading this file in 3 s" in line for line in lines)
    assert sorted(json.loads((p.out / "manifest.json").read_text())["tasks"]) == ["shirt__tall", "shirt__wide"]
