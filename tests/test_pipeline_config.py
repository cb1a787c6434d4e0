"""Config loading: validation with file:line:col messages, frames, layer groups, JSON Schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from refit_pipeline.errors import ConfigError
from refit_pipeline.pipeline.config import json_schema, json_schema_text, load_config
from refit_pipeline.pipeline.frame_ranges import format_frames, parse_frames, select_times
from refit_pipeline.pipeline.plan import make_plan

REPO = Path(__file__).resolve().parents[1]


# -- frames ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("expr, frames", [
    ("1-10,20,30-40:2", (*range(1, 11), 20, *range(30, 41, 2))),
    ("5", (5,)),
    (" 3 , 1-2 ", (1, 2, 3)),
    ("-3--1", (-3, -2, -1)),
    (7, (7,)),
    ([3, 1, 3], (1, 3)),
])
def test_parse_frames(expr, frames):
    assert parse_frames(expr) == frames


@pytest.mark.parametrize("expr", ["all", "ALL", None])
def test_all_frames(expr):
    assert parse_frames(expr) is None


@pytest.mark.parametrize("expr, message", [
    ("1-x", "cannot parse '1-x'"),
    ("10-1", "ends before it starts"),
    ("1-10:0", "must be positive"),
    ("", "empty"),
    ("1,,2", "cannot parse ''"),
    ([1, "a"], "must hold integers"),
])
def test_bad_frames(expr, message):
    with pytest.raises(ConfigError, match=message):
        parse_frames(expr)


@given(st.sets(st.integers(-50, 200), min_size=1, max_size=60))
def test_format_then_parse_roundtrips(frames):
    assert parse_frames(format_frames(sorted(frames))) == tuple(sorted(frames))


def test_select_times_keeps_only_selected_integer_frames():
    assert select_times([1.0, 1.5, 2.0, 3.0], (2, 3, 9)) == [2.0, 3.0]
    assert select_times([1.0, 1.5], None) == [1.0, 1.5]


# -- config validation ----------------------------------------------------------------------------

def _write(tmp_path, text, touch=("a.usdc", "g.usdc")):
    for f in touch:
        (tmp_path / f).touch()
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


GOOD = """\
version: 1
characters:
  base: {stage: a.usdc, prim: /Character/Body}
  wide: {stage: a.usdc}
  tall: {stage: a.usdc}
garments:
  shirt: {stage: g.usdc, source: base, layer_group: upper, tightness: 2.0, seams: false}
  jacket:
    stage: g.usdc
    prim: [/Garment/Jacket]
    source: base
    layer_group: upper
  pants: {stage: g.usdc, source: wide, targets: [base]}
frames: 1-3
"""


def test_good_config_and_defaults(tmp_path):
    cfg = load_config(_write(tmp_path, GOOD))
    m = cfg.model
    assert m.garments["shirt"].tightness.default == 2.0 and not m.garments["shirt"].seams.enabled
    assert m.garments["jacket"].seams.uv == "st" and m.garments["jacket"].prims() == ["/Garment/Jacket"]
    assert m.output.variant_set == "fit" and m.solver.max_iterations == 25
    assert cfg.units() == [("upper", ["shirt", "jacket"]), ("pants", ["pants"])]
    assert cfg.targets_of("shirt") == ["wide", "tall"] and cfg.targets_of("pants") == ["base"]
    assert cfg.resolve("a.usdc") == (tmp_path / "a.usdc").resolve()


def test_plan_ids_are_stable_and_filters_apply(tmp_path, monkeypatch):
    from refit_pipeline.pipeline import plan as plan_mod

    cfg = load_config(_write(tmp_path, GOOD))
    # the stage files are empty placeholders: plan without opening them
    monkeypatch.setattr(plan_mod, "_cached_layer_files", lambda s: ())
    plan = make_plan(cfg)
    assert [t.id for t in plan.tasks] == ["upper__wide", "upper__tall", "pants__base"]
    again = make_plan(cfg)
    assert [t.key for t in plan.tasks] == [t.key for t in again.tasks]
    assert len({t.key for t in plan.tasks}) == 3
    assert [t.id for t in make_plan(cfg, garments=["jacket"], targets=["tall"]).selected] == ["upper__tall"]
    assert make_plan(cfg, frames="1").tasks[0].key != plan.tasks[0].key
    assert plan.tasks[0].outputs == {"shirt": str(tmp_path / "refit_output/tasks/shirt/wide.usdc"),
                                     "jacket": str(tmp_path / "refit_output/tasks/jacket/wide.usdc")}
    with pytest.raises(ConfigError, match="--garment: unknown garment or layer group 'hat'"):
        make_plan(cfg, garments=["hat"])
    with pytest.raises(ConfigError, match="--target: unknown character 'giant'"):
        make_plan(cfg, targets=["giant"])
    with pytest.raises(ConfigError, match="--frames: cannot parse"):
        make_plan(cfg, frames="x")


@pytest.mark.parametrize("edit, expected", [
    (("  shirt: {stage", "  shirt: {tightnes: 1, stage"), r"c\.yaml:7:11: garments\.shirt\.tightnes: unknown key"),
    (("frames: 1-3", "frames: 1-3\ncolour: red"), r"c\.yaml:15:1: colour: unknown key"),
    (("frames: 1-3", "frames: 3-1"), r"c\.yaml:14:1: frames: range '3-1' ends before it starts"),
    (("source: wide, ", ""), r"c\.yaml:13:3: garments\.pants\.source: required key is missing"),
    (("tightness: 2.0", "tightness: -2.0"), r"c\.yaml:7:60: garments\.shirt\.tightness: Input should be greater than 0"),
    (("targets: [base]", "targets: [base, giant]"), r"c\.yaml:13:56: garments\.pants\.targets\[1\]: unknown character 'giant'"),
    (("source: wide", "source: nobody"), r"c\.yaml:13:26: garments\.pants\.source: unknown character 'nobody'"),
    (("stage: g.usdc, source: wide", "stage: missing.usdc, source: wide"), r"c\.yaml:13:11: garments\.pants\.stage: file not found"),
    (("wide: {stage: a.usdc}", "wide-1: {stage: a.usdc}"), r"c\.yaml:\d+:\d+: characters\.wide-1: String should match pattern"),
    (("version: 1", "version: 2"), r"c\.yaml:1:1: version: unsupported config version 2"),
    (("  tall: {stage: a.usdc}", "  tall: {stage: a.usdc}\n  tall: {stage: a.usdc}"), r"c\.yaml:6:3: characters\.tall: duplicate key"),
    (("prim: /Character/Body", "prim: Character/Body"), r"c\.yaml:3:\d+: characters\.base\.prim: String should match pattern '\^/'"),
    (("layer_group: upper, tightness", "layer_group: upper, source: wide, tightness"), r"duplicate key"),
    (("    source: base\n    layer_group", "    source: wide\n    layer_group"), r"garments\.jacket\.source: layer group 'upper': source 'wide' differs"),
    (("frames: 1-3", "frames: [1, 2"), r"c\.yaml:\d+:\d+: invalid YAML"),
])
def test_config_errors_name_file_line_and_key(tmp_path, edit, expected):
    text = GOOD.replace(*edit)
    assert text != GOOD
    with pytest.raises(ConfigError, match=expected):
        load_config(_write(tmp_path, text))


def test_several_errors_are_reported_one_per_line(tmp_path):
    text = GOOD.replace("frames: 1-3", "frames: 1-3\nsolver: {mode: fast, max_iterations: 0}")
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, text))
    lines = str(info.value).splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"{tmp_path / 'c.yaml'}:15:10: solver.mode")
    assert "solver.max_iterations" in lines[1]


def test_unreadable_and_empty_configs(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="empty config"):
        load_config(_write(tmp_path, ""))
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(_write(tmp_path, "- 1\n- 2\n"))


# -- JSON schema ----------------------------------------------------------------------------------

def test_json_schema_forbids_unknown_keys_everywhere():
    schema = json_schema()
    assert schema["$schema"].endswith("2020-12/schema")
    assert schema["additionalProperties"] is False
    for name, sub in schema["$defs"].items():
        if sub.get("type") == "object":
            assert sub.get("additionalProperties") is False, name
    assert set(schema["required"]) == {"version", "characters", "garments"}


def test_committed_schema_is_current():
    committed = REPO / "configs" / "schema.json"
    assert committed.read_text() == json_schema_text(), "run: refit-pipeline schema -o configs/schema.json"
    json.loads(committed.read_text())


def test_solver_defaults_are_the_engines_defaults():
    # a config without a solver section, `refit-pipeline refit` and the Python API refit alike
    from dataclasses import fields

    from refit_pipeline import RefitOptions
    from refit_pipeline.pipeline.execute import engine_options
    from refit_pipeline.pipeline.solver_defaults import SOLVER_DEFAULTS

    engine = RefitOptions()
    shared = {f.name for f in fields(RefitOptions)} & set(SOLVER_DEFAULTS)
    assert shared == {"mode", "clusters", "max_iterations", "tolerance", "resolve_intersections"}
    assert {k: SOLVER_DEFAULTS[k] for k in shared} == {k: getattr(engine, k) for k in shared}
    assert engine_options(dict(SOLVER_DEFAULTS), seams=True) == engine
    # a config's unset (None) engine keys keep the engine's default; set ones pass through
    assert engine_options({"relax_length": None, "tolerance": 1e-3, "binding": "first_pose"}, seams=False) \
        == RefitOptions(seams=False, tolerance=1e-3)
