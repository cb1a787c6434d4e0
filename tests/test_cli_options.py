"""The CLI as a TD reads it: --version from a source checkout, help, one meaning per option
name (old spellings still work), `run --json` / `refit --json`, shell completion.

The option scheme is documented in docs/CLI.md (Option names).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import click
import pytest

from conftest import REPO, tree_hashes
from refit_pipeline.cli import WORK_ORDER, cli, main


def _cli(*args) -> int:
    return main(["-q", *map(str, args)])


def test_version_comes_from_the_source_being_run(tmp_path):
    # a source checkout that is not the installed one: a copy whose version differs
    shutil.copytree(REPO / "refit_pipeline", tmp_path / "refit_pipeline",
                    ignore=shutil.ignore_patterns("__pycache__"))
    init = tmp_path / "refit_pipeline" / "__init__.py"
    init.write_text(init.read_text().replace('__version__ = "', '__version__ = "9.9.9+source.'))
    proc = subprocess.run([sys.executable, "-m", "refit_pipeline", "--version"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("refit-pipeline 9.9.9+source.")


def test_the_version_is_written_once():
    import tomllib

    import refit_pipeline

    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "refit_pipeline.__version__"}
    assert main(["--version"]) == 0 and refit_pipeline.__version__


def test_top_help_lists_commands_in_work_order_with_whole_summaries(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    work, other = out.split("Commands, in the order of the work:")[1].split("Other commands:")
    def names(block: str) -> list[str]:  # "  name  summary" rows; a wrapped summary would start deeper
        return [line.split()[0] for line in block.splitlines() if line.startswith("  ") and line[2] != " "]

    assert names(work) == WORK_ORDER
    assert names(other) == ["refit", "schema"]
    assert "..." not in work + other
    assert [p.name for p in cli.params if isinstance(p, click.Option) and not p.help] == []  # global options
    assert len([line for line in (work + other).splitlines() if line.strip()]) == len(cli.commands)  # one line each


@pytest.mark.parametrize("name", sorted(cli.commands))
def test_every_command_has_an_example_and_every_option_help(name, capsys):
    command = cli.commands[name]
    assert command.short_help and len(command.short_help) <= 70
    missing = [p.name for p in command.params if isinstance(p, click.Option) and not p.hidden and not p.help]
    assert missing == []
    assert main([name, "--help"]) == 0
    text = capsys.readouterr().out
    assert "Example" in text and "refit-pipeline " + name in text.split("Example")[1]


def test_old_option_spellings_are_hidden_but_work(config_file, assets, capsys):
    root = assets["root"]
    assert _cli("run", config_file, "--output-dir", root / "new", "--progress", "none") == 0
    assert _cli("run", config_file, "--output", root / "old", "--progress", "none") == 0
    assert tree_hashes(root / "new") == tree_hashes(root / "old")
    capsys.readouterr()
    assert main(["run", "--help"]) == 0
    help_text = capsys.readouterr().out
    assert "--output-dir DIR" in help_text and "--output " not in help_text and "--output," not in help_text
    # plan: --output (folder) and a bare --json before CONFIG, as before
    assert _cli("plan", "--json", config_file, "--output", root / "old") == 0
    old = json.loads(capsys.readouterr().out)
    assert _cli("plan", config_file, "--json", root / "plan.json", "--output-dir", root / "old") == 0
    assert json.loads((root / "plan.json").read_text()) == old and old["output"] == str(root / "old")
    # validate: --jobs is --workers, --output is --output-dir
    assert _cli("validate", config_file, "--jobs", "1", "--output", root / "old", "--outputs") == 0
    ctx = cli.commands["validate"].make_context("validate", [str(config_file), "--workers", "1", "--output-dir", "x"])
    assert (ctx.params["workers"], ctx.params["out_dir"]) == (1, "x")
    # refit: --source/--target/--garment are --source-prim/--target-prim/--garment-prim
    args = {"source": f"{assets['base']}:/Character/Body", "target": f"{assets['wide']}:/Character/Body",
            "garment": f"{assets['shirt']}:/Garment/Shirt"}
    assert _cli("refit", *[x for k, v in args.items() for x in (f"--{k}-prim", v)], "-o", root / "a.usdc",
                "--frames", "1", "--progress", "none") == 0
    assert _cli("refit", *[x for k, v in args.items() for x in (f"--{k}", v)], "-o", root / "b.usdc",
                "--frames", "1", "--progress", "none") == 0
    assert (root / "a.usdc").read_bytes() == (root / "b.usdc").read_bytes()
    # report: --refits is --output-dir (parsed only: rendering is test_report's business)
    ctx = cli.commands["report"].make_context("report", [str(config_file), "-o", "r", "--refits", "x"])
    assert ctx.params["refits_dir"] == "x" and ctx.params["report_dir"] == "r"


def test_run_json_summarises_every_task(config_file, assets, capsys):
    root = assets["root"]
    summary_file = root / "run.json"
    assert _cli("run", config_file, "--progress", "none", "--json", summary_file) == 0
    doc = json.loads(summary_file.read_text())
    assert doc["exit_code"] == 0 and doc["counts"] == {"ran": 2, "up_to_date": 0, "failed": 0}
    tasks = {t["id"]: t for t in doc["tasks"]}
    assert list(tasks) == ["upper__wide", "upper__tall"]
    for t in tasks.values():
        assert t["state"] == "ran" and t["frames"] == 3 and t["seconds"] > 0 and t["error"] is None
        assert t["garments"] == ["shirt", "jacket"] and set(t["outputs"]) == {"shirt", "jacket"}
        assert t["convergence"]["frames"] == 3 and "worst_residual_ratio" in t["convergence"]
        assert set(t["quality"]) == {"shirt", "jacket"}
    # the edge distortion is the figure validate gates: same value at the same frame
    assert _cli("validate", config_file, "--json", root / "validate.json") == 0
    gate = [r for r in json.loads((root / "validate.json").read_text())["results"]
            if r["check"] == "refitPipeline:EdgeDistortion" and r["subject"] == "outputs.shirt.wide"]
    from refit_pipeline.pipeline.quality import TIE_RELATIVE

    # both are figures of the float32 points written, read back the same way (equal to 1e-10).
    # The frames here repeat one pose, so they tie to round-off: the run's worst frame is one
    # whose figure is the largest (ties go to the earliest, quality.TIE_RELATIVE); the summary
    # keeps 6 significant digits
    by_frame = {float(r["frame"]): r["value"] for r in gate}
    top = max(by_frame.values())
    q = tasks["upper__wide"]["quality"]["shirt"]
    assert by_frame[float(q["worst_frame"])] == pytest.approx(top, rel=TIE_RELATIVE)
    assert q["edge_distortion_p95"] == pytest.approx(by_frame[float(q["worst_frame"])], rel=1e-6)
    # a re-run reports the same figures from the manifest, without seconds
    capsys.readouterr()
    assert _cli("run", config_file, "--progress", "none", "--json", "-") == 0
    again = json.loads(capsys.readouterr().out)
    assert again["counts"] == {"ran": 0, "up_to_date": 2, "failed": 0}
    for t in again["tasks"]:
        assert t["state"] == "up-to-date" and t["seconds"] is None
        assert (t["convergence"], t["quality"]) == (tasks[t["id"]]["convergence"], tasks[t["id"]]["quality"])
    assert not [p for p in root.iterdir() if ".tmp" in p.name]  # written whole, through a temporary


def test_run_json_names_failed_tasks(config_file, assets):
    from synthetic_stages import write_baked_character

    write_baked_character(assets["root"] / "characters/wide.usdc", (1.2, 1.0, 1.1), (1, 2, 3), break_topology=True)
    assert _cli("run", config_file, "--progress", "none", "--json", assets["root"] / "run.json") == 3
    doc = json.loads((assets["root"] / "run.json").read_text())
    tasks = {t["id"]: t for t in doc["tasks"]}
    assert doc["exit_code"] == 3 and tasks["upper__tall"]["state"] == "ran"
    failed = tasks["upper__wide"]
    assert failed["state"] == "failed" and failed["error"]["kind"] == "ConnectivityMismatchError"
    assert "connectivity" in failed["error"]["message"] and failed["seconds"] is None


def test_farm_task_json(config_file, assets):
    out = assets["root"] / "run.json"
    assert _cli("run", config_file, "--task", "upper@1-2", "--progress", "none", "--json", out) == 0
    tasks = {t["id"]: t for t in json.loads(out.read_text())["tasks"]}
    assert set(tasks) == {"upper__wide@1-2", "upper__tall@1-2"}
    assert all(t["state"] == "ran" and t["frames"] == 2 and t["quality"] for t in tasks.values())


def test_refit_json(assets, tmp_path):
    out = tmp_path / "refit.json"
    assert _cli("refit", "--source-prim", f"{assets['base']}:/Character/Body", "--target-prim",
                f"{assets['wide']}:/Character/Body", "--garment-prim", f"{assets['shirt']}:/Garment/Shirt",
                "-o", tmp_path / "shirt.usdc", "--frames", "1-2", "--progress", "none", "--json", out) == 0
    doc = json.loads(out.read_text())
    assert doc["state"] == "ran" and doc["frames"] == 2 and doc["seconds"] > 0
    assert doc["convergence"]["frames"] == 2 and doc["quality"]["edge_distortion_p95"] > 0
    assert doc["output"] == str(tmp_path / "shirt.usdc")


def test_json_conflicts_are_usage_errors(config_file, capsys):
    assert _cli("run", config_file, "--dry-run", "--json", "x.json") == 2
    assert _cli("run", config_file, "--progress", "openjd", "--json", "-") == 2
    assert "--json" in capsys.readouterr().err


def _complete(words: str, cwd: Path) -> list[str]:
    env = dict(os.environ, _REFIT_PIPELINE_COMPLETE="bash_complete", COMP_WORDS=words,
               COMP_CWORD=str(len(words.split()) - (0 if words.endswith(" ") else 1)))
    proc = subprocess.run([sys.executable, "-m", "refit_pipeline"], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return [line.split(",", 1)[1] for line in proc.stdout.splitlines() if line]


def test_shell_completion_offers_config_names(config_file):
    cwd = config_file.parent
    assert _complete(f"refit-pipeline run {config_file.name} --garment ", cwd) == ["jacket", "shirt", "upper"]
    assert _complete(f"refit-pipeline report {config_file.name} -o r --target w", cwd) == ["wide"]
    assert _complete(f"refit-pipeline plan {config_file.name} --out", cwd) == ["--output-dir"]  # not --output
    assert _complete("refit-pipeline validate --jo", cwd) == []
    assert _complete("refit-pipeline as", cwd) == ["assemble"]


def test_worst_frame_breaks_ties_by_the_earliest_frame():
    from refit_pipeline.pipeline.quality import TIE_RELATIVE, quality_summary, worst_frame

    assert worst_frame({}) is None
    assert worst_frame({3.0: 0.2, 1.0: 0.1, 2.0: 0.3}) == 2.0  # a clear maximum wins wherever it is
    # figures 1e-13 apart (one pose repeated): the earliest frame, whichever bit is larger
    assert worst_frame({2.0: 0.07518106417382683, 1.0: 0.07518106417380263, 3.0: 0.0751810641696988}) == 1.0
    assert worst_frame({1.0: 0.5, None: 0.5}) is None  # the default value sorts first
    # the tie band is a margin, not round-off: 10x the band apart is a real difference
    assert worst_frame({1.0: 1.0, 2.0: 1.0 + 10 * TIE_RELATIVE}) == 2.0
    q = quality_summary({2.0: {"edge_distortion_p95": {"g": 0.3 + 1e-14}}, 1.0: {"edge_distortion_p95": {"g": 0.3}}})
    assert q == {"g": {"edge_distortion_p95": 0.3, "worst_frame": "1"}}
