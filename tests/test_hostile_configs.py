"""Hostile configs (issue #25): each is a config error (exit 2), never an internal error.

Every attack runs the real CLI (``run`` and ``validate``, which read the config the same
way) in a subprocess under a 1 GiB address-space limit, so an unbounded expansion fails
the test instead of eating the machine. It must answer with exit 2 and one line
``config error: FILE:LINE:COL: KEY: ...`` within seconds, with no traceback and nothing in
the output folder. The YAML a config may legitimately use (merge keys, plain aliases)
still loads, and names at the longest the file system allows still run.
"""

from __future__ import annotations

import json
import os
import re
import resource
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from bad_inputs.cases import CONFIG, Project, make_project
from refit_pipeline.cli import _config_names
from refit_pipeline.errors import ConfigError
from refit_pipeline.pipeline.config import MAX_CONFIG_BYTES, MAX_DEPTH, MAX_NODES, load_config
from test_bad_inputs import run_cli

REPO = Path(__file__).resolve().parents[1]
GOOD = CONFIG.format(extra="")

ATTACK_SECONDS = 5.0  # wall time of a refused attack, interpreter start included
ADDRESS_SPACE = 1 << 30  # bytes of virtual memory a refused attack may use


def _limit_address_space() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Project:
    """One good project (``base``, ``wide``, ``shirt``) whose configs the tests vary."""
    return make_project(tmp_path_factory.mktemp("hostile") / "project")


def write_config(project: Project, name: str, text: str) -> Path:
    path = project.root / f"{name}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def edited(*edits: tuple[str, str], extra: str = "") -> str:
    """The good config with each (old, new) replaced once and ``extra`` lines before ``solver``."""
    text = CONFIG.format(extra=extra)
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def run_timed(command: str, cfg: Path) -> tuple[subprocess.CompletedProcess, float]:
    """``refit-pipeline -q COMMAND CFG`` in a fresh, memory-limited process, and its wall time."""
    argv = [command, str(cfg)] + (["--progress", "none"] if command == "run" else [])
    start = time.monotonic()
    result = run_cli(argv, preexec=_limit_address_space, timeout=20)
    return result, time.monotonic() - start


def assert_one_config_error(result: subprocess.CompletedProcess, cfg: Path, key: str, what: str,
                            project: Project) -> tuple[int, int]:
    """Exit 2, exactly one ``config error: CFG:LINE:COL: KEY: ...WHAT...`` line, nothing written.

    ``key`` and ``what`` are regexes. Returns (line, col).
    """
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, lines
    m = re.match(rf"^config error: {re.escape(str(cfg))}:(\d+):(\d+): {key}: .*{what}", lines[0])
    assert m, lines[0]
    assert not project.out.exists(), sorted(p.name for p in project.out.rglob("*"))
    return int(m.group(1)), int(m.group(2))


def assert_load_error(cfg: Path, key: str, what: str) -> tuple[int, int]:
    """load_config raises one ``CFG:LINE:COL: KEY: ...WHAT...`` line; returns (line, col)."""
    with pytest.raises(ConfigError) as info:
        load_config(cfg)
    lines = str(info.value).splitlines()
    assert len(lines) == 1, lines
    m = re.match(rf"^{re.escape(str(cfg))}:(\d+):(\d+): {key}: .*{what}", lines[0])
    assert m, lines[0]
    return int(m.group(1)), int(m.group(2))


def laughs(indent: str, leaf: str) -> str:
    """A "billion laughs": 9 levels of 9 aliases, 9^9 leaves, as mapping lines at ``indent``."""
    lines = [f"{indent}a0: &a0 [{', '.join([leaf] * 9)}]"]
    lines += [f"{indent}a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    lines.append(f"{indent}boom: [{', '.join(['*a8'] * 9)}]")
    return "\n".join(lines) + "\n"


def laughs_flow(leaf: str) -> str:
    """The same as one flow sequence (to sit in a value such as ``targets``)."""
    levels = [f"&a0 [{', '.join([leaf] * 9)}]"]
    levels += [f"&a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    return f"[{', '.join(levels)}, [{', '.join(['*a8'] * 9)}]]"


# -- item 3: alias cycles, deep nesting, exponential expansion -------------------------------------

ATTACKS = {
    # id: (config text, key regex, message regex)
    "self-alias-in-targets": (edited(("targets: [wide]", "targets: &t [wide, *t]")),
                              r"garments\.shirt\.targets\[1\]", r"alias \*t .*a cycle"),
    "self-alias-under-unknown-key": (edited(extra="x: &a [*a]\n"), r"x\[0\]", r"a cycle"),
    "merge-key-cycle": (edited(("solver: {max_iterations: 5}", "solver: &s {<<: *s}")), r"solver\.<<", r"a cycle"),
    "deep-nesting": (edited(extra="frames: " + "[" * 20000 + "]" * 20000 + "\n"), r"frames(\[0\])+\.\.\.",
                     rf"nested deeper than {MAX_DEPTH} levels"),
    "billion-laughs-under-unknown-key": (edited(extra="lol:\n" + laughs("  ", "lol")), r"lol\.a\d(\[\d\])?",
                                         rf"more than {MAX_NODES} YAML nodes once aliases are expanded"),
    "billion-laughs-in-targets": (edited(("targets: [wide]", f"targets: {laughs_flow('wide')}")),
                                  r"garments\.shirt\.targets(\[\d\])+", rf"more than {MAX_NODES} YAML nodes"),
}


@pytest.mark.parametrize("command", ["run", "validate"])
@pytest.mark.parametrize("case", list(ATTACKS))
def test_attack_is_a_config_error_within_seconds_and_memory(project, case, command):
    text, key, what = ATTACKS[case]
    cfg = write_config(project, case, text)
    assert cfg.stat().st_size < 50_000
    result, seconds = run_timed(command, cfg)
    assert_one_config_error(result, cfg, key, what, project)
    assert seconds < ATTACK_SECONDS, f"{case}: {seconds:.1f} s"


WITHOUT_LIBYAML = ("import sys, yaml; yaml.__with_libyaml__ = False; "
                   "from refit_pipeline.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize("case", list(ATTACKS))
def test_attack_is_refused_by_pure_python_yaml_too(project, case):
    """Without libyaml's fast pre-scan the composer's own counting refuses the same files."""
    text, key, what = ATTACKS[case]
    cfg = write_config(project, f"{case}-no-libyaml", text)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    env.pop("REFIT_PIPELINE_DEBUG", None)
    start = time.monotonic()
    result = subprocess.run([sys.executable, "-c", WITHOUT_LIBYAML, "-q", "validate", str(cfg)],
                            capture_output=True, text=True, env=env, preexec_fn=_limit_address_space, timeout=20)
    assert_one_config_error(result, cfg, key, what, project)
    assert time.monotonic() - start < ATTACK_SECONDS


def test_cycle_is_reported_at_the_alias(project):
    cfg = write_config(project, "cycle-at", edited(("targets: [wide]", "targets: &t [wide, *t]")))
    line, col = assert_load_error(cfg, r"garments\.shirt\.targets\[1\]", "a cycle")
    assert cfg.read_text().splitlines()[line - 1][col - 1:].startswith("*t]")


def test_oversized_file_is_refused_before_parsing(project):
    cfg = write_config(project, "huge", GOOD + "#" * MAX_CONFIG_BYTES + "\n")
    start = time.monotonic()
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(cfg))}: cannot read config: larger than "
                                          rf"{MAX_CONFIG_BYTES} bytes"):
        load_config(cfg)
    assert time.monotonic() - start < 1.0


def test_shell_completion_ignores_a_hostile_config(project):
    cfg = write_config(project, "completion-laughs", edited(extra="lol:\n" + laughs("  ", "lol")))
    ctx = types.SimpleNamespace(params={"config": str(cfg)}, args=[])
    start = time.monotonic()
    assert _config_names("garment")(ctx, None, "") == []
    assert time.monotonic() - start < ATTACK_SECONDS
    merged = write_config(project, "completion-merge", edited(
        ("  wide: {stage: characters/wide.usdc, prim: /Character/Body}",
         "  wide: {<<: *body, stage: characters/wide.usdc}"),
        ("  base: {", "  base: &body {")))
    ctx = types.SimpleNamespace(params={"config": str(merged)}, args=[])
    assert _config_names("target")(ctx, None, "") == ["base", "wide"]


# -- item 4: control characters in paths -----------------------------------------------------------

@pytest.mark.parametrize("command", ["run", "validate"])
def test_nul_in_a_stage_path_is_a_config_error(project, command):
    cfg = write_config(project, f"nul-{command}", edited(("stage: garments/shirt.usdc",
                                                          r'stage: "garments/shirt\0.usdc"')))
    result, seconds = run_timed(command, cfg)
    line, col = assert_one_config_error(result, cfg, r"garments\.shirt\.stage", r"control character U\+0000", project)
    assert (line, col) == (7, 5)
    assert seconds < ATTACK_SECONDS


@pytest.mark.parametrize("edit, key, char", [
    (("stage: characters/base.usdc", r'stage: "characters/base\x01.usdc"'), r"characters\.base\.stage", "0001"),
    (("prim: /Character/Body", r'prim: "/Character/\x7fBody"'), r"characters\.base\.prim", "007F"),
    (("prim: /Garment/Shirt", r'prim: "/Garment/\tShirt"'), r"garments\.shirt\.prim", "0009"),
    (("prim: /Garment/Shirt", r'prim: ["/Garment/Shirt\n"]'), r"garments\.shirt\.prim\[0\]", "000A"),
    (("directory: out", r'directory: "out\e"'), r"output\.directory", "001B"),
], ids=["character-stage", "character-prim", "garment-prim", "garment-prim-list", "output-directory"])
def test_control_character_in_any_path_field_is_one_error(project, edit, key, char):
    cfg = write_config(project, "control-" + key.replace("\\", "").replace(".", "-")[:30], edited(edit))
    assert_load_error(cfg, key, rf"control character U\+{char} in a path")


@pytest.mark.parametrize("extra, key, char", [
    ('tightness: {primvar: "refit:\\ttightness"}', r"garments\.shirt\.tightness\.primvar", "0009"),
    ('tightness: {subset_family: "reg\\0ion"}', r"garments\.shirt\.tightness\.subset_family", "0000"),
    ('tightness: {subsets: {"coll\\x01ar": 1.5}}', r"garments\.shirt\.tightness\.subsets\.coll\\x01ar", "0001"),
    ('seams: {uv: "s\\nt"}', r"garments\.shirt\.seams\.uv", "000A"),
], ids=["primvar", "subset-family", "subset-name", "uv"])
def test_control_character_in_a_usd_name_field_is_one_error(project, extra, key, char):
    cfg = write_config(project, "control-name-" + key.split(".")[-1].strip("\\"),
                       edited(("targets: [wide]\n", "targets: [wide]\n    " + extra + "\n")))
    assert_load_error(cfg, key, rf"control character U\+{char} in a USD name")


# -- item 5: names too long for the file system ----------------------------------------------------

def _name_max(folder: Path) -> int:
    return os.pathconf(folder, "PC_NAME_MAX")


@pytest.mark.parametrize("command", ["run", "validate"])
def test_garment_name_too_long_for_a_file_name_is_a_config_error(project, command):
    name = "s" * 301
    cfg = write_config(project, f"long-name-{command}", edited(("  shirt:", f"  {name}:")))
    result, _ = run_timed(command, cfg)
    assert_one_config_error(result, cfg, rf"garments\.{name}",
                            rf"name too long: 301 bytes, .*the file system allows {_name_max(project.root)} "
                            r"bytes per file name\)$", project)


@pytest.mark.parametrize("edits, key", [
    ((("  wide:", "  " + "w" * 250 + ":"), ("targets: [wide]", "targets: [" + "w" * 250 + "]")),
     r"characters\.w{250}"),
    ((("targets: [wide]", "targets: [wide]\n    layer_group: " + "g" * 300),), r"garments\.shirt\.layer_group"),
    ((("directory: out", "directory: " + "d" * 300 + "/out"),), r"output\.directory"),
], ids=["target-character", "layer-group", "output-folder"])
def test_other_names_too_long_for_a_file_name(project, edits, key):
    cfg = write_config(project, "long-" + key[:12].replace("\\", ""), edited(*edits))
    assert_load_error(cfg, key, rf"name too long: .*the file system allows {_name_max(project.root)} bytes per "
                                r"file name\)$")


def test_output_path_too_long_for_the_file_system(project):
    deep = "/".join(["d" * 200] * 25)  # every name fits; the whole path does not
    cfg = write_config(project, "long-path", edited(("directory: out", f"directory: {deep}")))
    assert_load_error(cfg, r"output\.directory", r"path too long: output files in it need paths of up to \d+ bytes "
                                                 r"\(the file system allows \d+ bytes per path\)$")


@pytest.mark.parametrize("out, what", [
    ("d" * 300 + "/out", r"name too long: a folder name in it is 300 bytes"),
    ("/".join(["d" * 200] * 25), r"path too long: output files in it need paths of up to \d+ bytes"),
], ids=["folder-name", "whole-path"])
def test_output_dir_option_too_long_is_a_config_error(project, out, what):
    # --output-dir overrides output.directory: the same limits, checked before anything is written
    cfg = write_config(project, "long-output-dir", edited())
    before = sorted(os.listdir(project.root))
    result = run_cli(["run", str(cfg), "--progress", "none", "--output-dir", str(project.root / out)], timeout=60)
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and re.match(rf"^config error: --output-dir: {what}", lines[0]), lines
    assert sorted(os.listdir(project.root)) == before  # nothing written


def _longest_allowed(project: Project, name: str, edit_for) -> int:
    """The longest ``name`` the config accepts, as a too-long one's error says ("at most N here")."""
    cfg = write_config(project, f"probe-{name}", edited(*edit_for("x" * 300)))
    with pytest.raises(ConfigError, match=r"at most \d+ here") as info:
        load_config(cfg)
    return int(re.search(r"at most (\d+) here", str(info.value)).group(1))


def _garment_edits(name: str) -> tuple[tuple[str, str], ...]:
    return (("  shirt:", f"  {name}:"),)


def _target_edits(name: str) -> tuple[tuple[str, str], ...]:
    return (("  wide:", f"  {name}:"), ("targets: [wide]", f"targets: [{name}]"))


def test_names_at_the_limit_load_and_one_byte_more_does_not(project):
    for name, edit_for in (("garment", _garment_edits), ("target", _target_edits)):
        n = _longest_allowed(project, name, edit_for)
        assert 150 < n < _name_max(project.root)
        load_config(write_config(project, f"fits-{name}", edited(*edit_for("a" * n))))
        with pytest.raises(ConfigError, match="name too long"):
            load_config(write_config(project, f"too-long-{name}", edited(*edit_for("a" * (n + 1)))))


def test_names_at_the_limit_run_and_run_as_farm_tasks(tmp_path):
    """The allowance for temporary files and chunk labels is enough: a real run writes them all."""
    project = make_project(tmp_path / "p")
    garment = "g" * _longest_allowed(project, "garment", _garment_edits)
    target = "t" * _longest_allowed(project, "target", _target_edits)
    group = "u" * _name_max(project.root)
    cfg = write_config(project, "at-limit", edited(*_garment_edits(garment), *_target_edits(target),
                                                   ("targets: [", f"layer_group: {group}\n    targets: [")))
    plan = run_cli(["plan", str(cfg), "--json", "-"], timeout=60)
    assert plan.returncode == 0, plan.stderr
    task_id = json.loads(plan.stdout)["tasks"][0]["id"]
    farm = run_cli(["run", str(cfg), "--task", task_id, "--progress", "none"], timeout=120)
    assert farm.returncode == 0, farm.stderr
    assert list((project.out / "records" / group).glob(f"{target}.*.json"))
    full = run_cli(["run", str(cfg), "--progress", "none"], timeout=120)
    assert full.returncode == 0, full.stderr
    assert (project.out / "garments" / f"{garment}.usda").is_file()
    assert (project.out / "tasks" / garment / f"{target}.usdc").is_file()


# -- item 6: merge keys ----------------------------------------------------------------------------

def test_merge_key_overrides_one_field_and_keeps_the_others(project):
    cfg = write_config(project, "merge-solver", edited((
        "solver: {max_iterations: 5}",
        "solver: {<<: &s {mode: warp, max_iterations: 3, tolerance: 0.01}, max_iterations: 7}")))
    solver = load_config(cfg).model.solver
    assert (solver.max_iterations, solver.mode, solver.tolerance) == (7, "warp", 0.01)


def test_merge_keys_first_listed_mapping_wins_and_explicit_keys_win_over_all(project):
    quality = ("quality: {<<: [&q1 {inside_percent: 2.0, edge_distortion_p95: 0.5}, "
               "&q2 {inside_percent: 3.0, edge_distortion_p95: 0.7, tightness_deviation_p95: 0.9}]{explicit}}")
    cfg = write_config(project, "merge-list", edited(("targets: [wide]", "targets: [wide]\n    "
                                                      + quality.replace("{explicit}", ""))))
    q = load_config(cfg).model.garments["shirt"].quality
    assert (q.inside_percent, q.edge_distortion_p95, q.tightness_deviation_p95) == (2.0, 0.5, 0.9)
    cfg = write_config(project, "merge-list-explicit", edited(("targets: [wide]", "targets: [wide]\n    "
                                                               + quality.replace("{explicit}", ", inside_percent: 4.0"))))
    assert load_config(cfg).model.garments["shirt"].quality.inside_percent == 4.0


def test_merge_key_reuses_a_character_and_reports_errors_where_the_value_is(project):
    cfg = write_config(project, "merge-character", edited(
        ("  base: {", "  base: &body {"),
        ("  wide: {stage: characters/wide.usdc, prim: /Character/Body}",
         "  wide: {<<: *body, stage: characters/wide.usdc}")))
    wide = load_config(cfg).model.characters["wide"]
    assert (wide.stage, wide.prim) == ("characters/wide.usdc", "/Character/Body")
    bad = write_config(project, "merge-bad-value", edited(
        ("solver: {max_iterations: 5}", "solver: {<<: &s {mode: fast}, max_iterations: 7}")))
    line, col = assert_load_error(bad, r"solver\.mode", "Input should be")
    assert bad.read_text().splitlines()[line - 1][col - 1:].startswith("mode: fast")  # in the anchored mapping


@pytest.mark.parametrize("solver", [
    "solver: {max_iterations: 5, max_iterations: 7}",
    "solver: {<<: &s {mode: warp}, max_iterations: 5, max_iterations: 7}",
])
def test_a_duplicate_explicit_key_is_still_an_error(project, solver):
    cfg = write_config(project, "duplicate", edited(("solver: {max_iterations: 5}", solver)))
    line, col = assert_load_error(cfg, r"solver\.max_iterations", "duplicate key$")
    assert line == 11 and solver[col - 1:].startswith("max_iterations: 7")


# -- what a config may use still works -------------------------------------------------------------

def test_sample_config_still_loads(sample_assets):
    cfg = load_config(REPO / "configs" / "sample.yaml")
    assert "tshirt" in cfg.model.garments and len(cfg.model.characters) == 7


def test_a_plain_alias_reused_in_two_garments_works(project):
    cfg = write_config(project, "alias", edited(
        ("targets: [wide]", "targets: &t [wide]"),
        extra="  jacket: {stage: garments/shirt.usdc, prim: /Garment/Shirt, source: base, targets: *t}\n"))
    loaded = load_config(cfg)
    assert loaded.targets_of("shirt") == loaded.targets_of("jacket") == ["wide"]


def test_a_config_with_many_problems_lists_the_first_ones_and_counts_the_rest(project):
    from refit_pipeline.pipeline.config import MAX_ERROR_LINES

    bad = "".join(f"    bad_key_{i:03d}: 1\n" for i in range(MAX_ERROR_LINES + 30))
    cfg = write_config(project, "many-problems", edited(("targets: [wide]\n", "targets: [wide]\n" + bad)))
    with pytest.raises(ConfigError) as info:
        load_config(cfg)
    lines = str(info.value).splitlines()
    assert len(lines) == MAX_ERROR_LINES + 1
    assert all(re.match(rf"^{re.escape(str(cfg))}:\d+:5: garments\.shirt\.bad_key_{i:03d}: unknown key$", line)
               for i, line in enumerate(lines[:-1]))  # in file order
    assert lines[-1] == f"{cfg}: 30 more problems not shown"
