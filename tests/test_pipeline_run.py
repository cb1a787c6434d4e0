"""End to end on synthetic stages: config -> tasks -> task files + assemblies + manifest."""

from __future__ import annotations

import json
import os

import numpy as np
from pxr import Usd
from scipy.spatial import cKDTree

from refit_pipeline.cli import main
from refit_pipeline.pipeline.config import load_config
from refit_pipeline.pipeline.plan import make_plan
from synthetic_stages import body_points, garment_points, write_baked_character
from usd_diagnostics import no_diagnostics

FRAMES = (1.0, 2.0, 3.0)


def _run(*args):
    return main(["-q", "run", *map(str, args), "--progress", "none"])


def _variant_points(assembly, prim, variant, t):
    stage = Usd.Stage.Open(str(assembly))
    root = stage.GetPrimAtPath("/Garment")
    vset = root.GetVariantSets().GetVariantSet("fit")
    if variant is not None:
        vset.SetVariantSelection(variant)
    attr = stage.GetPrimAtPath(prim).GetAttribute("points")
    return np.asarray(attr.Get(t)), attr.GetTimeSamples(), np.asarray(
        stage.GetPrimAtPath(prim).GetAttribute("extent").Get(t))


def test_run_writes_variants_that_resolve_to_refit_points(config_file, assets, hashes):
    before = hashes(assets["root"])
    with no_diagnostics():  # reading, skinning and authoring emit no USD warnings
        assert _run(config_file) == 0
    out = assets["root"] / "out"
    # source files are untouched
    after = hashes(assets["root"])
    assert {k: v for k, v in after.items() if not k.startswith("out/")} == before
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "garments/jacket.usda", "garments/shirt.usda", "manifest.json",
        "tasks/jacket/tall.usdc", "tasks/jacket/wide.usdc", "tasks/shirt/tall.usdc", "tasks/shirt/wide.usdc"]
    for garment, prim in (("shirt", "/Garment/Shirt"), ("jacket", "/Garment/Jacket")):
        assembly = out / "garments" / f"{garment}.usda"
        with no_diagnostics():
            stage = Usd.Stage.Open(str(assembly))
        names = stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").GetVariantNames()
        assert names == ["base", "tall", "wide"]  # Sdf lists variants sorted
        src_pts = {t: _variant_points(assembly, prim, None, t)[0] for t in FRAMES}  # default = source
        for t in FRAMES:
            src_stage = Usd.Stage.Open(str(assets[garment]))
            original = src_stage.GetPrimAtPath(prim).GetAttribute("points").Get(t)
            np.testing.assert_array_equal(src_pts[t], np.asarray(original))
        for target, scale in (("wide", (1.2, 1.0, 1.1)), ("tall", (0.95, 1.15, 1.0))):
            for t in FRAMES:
                pts, samples, extent = _variant_points(assembly, prim, target, t)
                assert samples == list(FRAMES)  # one time sample per frame
                assert np.abs(pts - src_pts[t]).max() > 0.3  # the refit, not the source's points
                np.testing.assert_allclose(extent, [pts.min(0), pts.max(0)], atol=1e-5)
                # the garment follows the target body (the walk along +X) and keeps its
                # distance to the body surface (sampled densely on the same ellipsoid)
                body = body_points(scale, t)
                np.testing.assert_allclose(pts.mean(0)[[0, 2]], body.mean(0)[[0, 2]], atol=0.6)
                gap = cKDTree(body_points(scale, t, n=16)).query(pts)[0]
                src_gap = cKDTree(body_points((1, 1, 1), t, n=16)).query(src_pts[t])[0]
                assert np.abs(gap - src_gap).max() < 0.25 * src_gap.mean()


def test_rerun_is_a_noop_with_identical_bytes(config_file, assets, hashes):
    assert _run(config_file) == 0
    out = assets["root"] / "out"
    first = hashes(out)
    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    plan = make_plan(load_config(config_file))
    assert all(plan.manifest.is_up_to_date(t) for t in plan.tasks)
    assert _run(config_file) == 0
    assert hashes(out) == first
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == mtimes  # nothing rewritten
    assert _run(config_file, "--force") == 0
    assert hashes(out) == first  # redone, same bytes


def test_changed_input_reruns_only_affected_tasks(config_file, assets, capsys):
    assert _run(config_file) == 0
    write_baked_character(assets["root"] / "characters/wide.usdc", (1.25, 1.0, 1.1), (1, 2, 3))
    plan = make_plan(load_config(config_file))
    state = {t.id: plan.manifest.is_up_to_date(t) for t in plan.tasks}
    assert state == {"upper__wide": False, "upper__tall": True}


def test_dry_run_writes_nothing(config_file, assets, capsys):
    assert main(["run", str(config_file), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "run        upper__wide" in out and "upper__tall" in out
    assert not (assets["root"] / "out").exists()


def test_filters_and_frames(config_file, assets):
    assert _run(config_file, "--target", "wide", "--frames", "2-3") == 0
    out = assets["root"] / "out"
    assert sorted(p.name for p in (out / "tasks/shirt").iterdir()) == ["wide.usdc"]
    pts, samples, _ = _variant_points(out / "garments/shirt.usda", "/Garment/Shirt", "wide", 2)
    assert samples == [2.0, 3.0]
    stage = Usd.Stage.Open(str(out / "garments/shirt.usda"))
    assert stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").GetVariantNames() == ["base", "wide"]


def test_target_with_other_connectivity_fails_alone(config_file, assets, capsys):
    write_baked_character(assets["root"] / "characters/tall.usda", break_topology=True)
    assert main(["run", str(config_file), "--dry-run"]) == 3  # found before anything runs
    captured = capsys.readouterr()
    out = captured.out
    assert "bad-input  upper__tall" in out and "characters.tall" in out
    errors = [line for line in captured.err.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "does not share connectivity with the source 'base'" in errors[0]
    assert "run        upper__wide" in out and not (assets["root"] / "out").exists()
    assert _run(config_file) == 3
    err = capsys.readouterr().err
    assert "upper__tall" in err and "does not share connectivity" in err
    out = assets["root"] / "out"
    assert (out / "tasks/shirt/wide.usdc").is_file() and not (out / "tasks/shirt/tall.usdc").exists()
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["tasks"]) == {"upper__wide"}


def test_failure_mid_run_leaves_no_partial_file(config_file, assets, hashes, capsys):
    # frame 2 of "tall" is broken (NaN points): the failure comes after frame 1 was refit
    path = assets["root"] / "characters/tall.usda"
    write_baked_character(path, (0.95, 1.15, 1.0), (1, 2, 3))
    from pxr import Sdf, Vt
    layer = Sdf.Layer.FindOrOpen(str(path))
    bad = np.full((len(body_points()), 3), np.nan, dtype=np.float32)
    layer.SetTimeSample("/Character/Body.points", 2.0, Vt.Vec3fArray.FromNumpy(bad))
    layer.Save()
    before = hashes(assets["root"])
    assert _run(config_file) == 3
    assert "not finite" in capsys.readouterr().err
    out = assets["root"] / "out"
    files = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert not any("tall" in f for f in files) and not any(".tmp" in f for f in files)
    assert {k: v for k, v in hashes(assets["root"]).items() if not k.startswith("out/")} == before


def test_failure_while_writing_leaves_no_partial_file(config_file, assets, monkeypatch, capsys):
    import refit_pipeline.usd.layers as layers

    real_replace = os.replace
    calls = []

    def flaky_replace(src, dst):
        calls.append(dst)
        if str(dst).endswith("tasks/jacket/tall.usdc"):
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(layers.os, "replace", flaky_replace)
    assert _run(config_file) == 4  # not a bad input: an environment failure
    assert "No space left on device" in capsys.readouterr().err
    out = assets["root"] / "out"
    files = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert "tasks/jacket/tall.usdc" not in files and not any(".tmp" in f for f in files)
    assert set(json.loads((out / "manifest.json").read_text())["tasks"]) == {"upper__wide"}
    monkeypatch.setattr(layers.os, "replace", real_replace)
    assert _run(config_file) == 0  # the retry redoes only the failed task
    assert (out / "tasks/jacket/tall.usdc").is_file()


def test_units_are_converted_or_refused(config_file, assets, capsys):
    # "wide" re-authored in metres: converted, the result matches the centimetre run
    assert _run(config_file, "--target", "wide") == 0
    out = assets["root"] / "out"
    cm_pts = _variant_points(out / "garments/shirt.usda", "/Garment/Shirt", "wide", 2)[0]
    from pxr import Sdf, Vt
    path = assets["root"] / "characters/wide.usdc"
    write_baked_character(path, (1.2, 1.0, 1.1), (1, 2, 3), meters_per_unit=1.0)
    layer = Sdf.Layer.FindOrOpen(str(path))
    for t in layer.ListTimeSamplesForPath("/Character/Body.points"):
        v = np.asarray(layer.QueryTimeSample("/Character/Body.points", t)) / 100.0
        layer.SetTimeSample("/Character/Body.points", t, Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))
    layer.Save()
    assert _run(config_file, "--target", "wide") == 0
    m_pts = _variant_points(out / "garments/shirt.usda", "/Garment/Shirt", "wide", 2)[0]
    np.testing.assert_allclose(m_pts, cm_pts, atol=2e-3)
    cfg = config_file.read_text().replace("version: 1", "version: 1\nunits: error")
    config_file.write_text(cfg)
    assert _run(config_file, "--target", "wide") == 3
    assert "metersPerUnit=1" in capsys.readouterr().err


def test_workers_give_the_same_bytes(config_file, assets, hashes):
    assert _run(config_file) == 0
    out = assets["root"] / "out"
    serial = hashes(out)
    assert _run(config_file, "--force", "--workers", "2") == 0
    assert hashes(out) == serial


def test_z_up_body_is_converted(config_file, assets):
    assert _run(config_file, "--target", "wide") == 0
    out = assets["root"] / "out"
    y_up = _variant_points(out / "garments/shirt.usda", "/Garment/Shirt", "wide", 2)[0]
    from pxr import Sdf, Vt
    path = assets["root"] / "characters/wide.usdc"
    write_baked_character(path, (1.2, 1.0, 1.1), (1, 2, 3), up_axis="Z")
    layer = Sdf.Layer.FindOrOpen(str(path))
    for t in layer.ListTimeSamplesForPath("/Character/Body.points"):
        v = np.asarray(layer.QueryTimeSample("/Character/Body.points", t))
        z_up = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)  # Y-up (x, y, z) -> Z-up (x, -z, y)
        layer.SetTimeSample("/Character/Body.points", t, Vt.Vec3fArray.FromNumpy(z_up.astype(np.float32)))
    layer.Save()
    assert _run(config_file, "--target", "wide") == 0
    np.testing.assert_allclose(_variant_points(out / "garments/shirt.usda", "/Garment/Shirt", "wide", 2)[0],
                               y_up, atol=1e-3)


def test_static_garment_gives_default_values(tmp_path):
    from synthetic_stages import write_garment

    (tmp_path / "characters").mkdir()
    write_baked_character(tmp_path / "characters/a.usdc", frames=())
    write_baked_character(tmp_path / "characters/b.usdc", (1.2, 1.0, 1.0), frames=())
    write_garment(tmp_path / "g.usda", frames=())
    cfg = tmp_path / "c.yaml"
    cfg.write_text("version: 1\ncharacters:\n  a: {stage: characters/a.usdc}\n  b: {stage: characters/b.usdc}\n"
                   "garments:\n  g: {stage: g.usda, source: a}\noutput: {directory: out}\n")
    assert _run(cfg) == 0
    stage = Usd.Stage.Open(str(tmp_path / "out/garments/g.usda"))
    stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection("b")
    attr = stage.GetPrimAtPath("/Garment/Tshirt").GetAttribute("points")
    assert attr.GetTimeSamples() == []
    pts = np.asarray(attr.Get())
    assert np.ptp(pts[:, 0]) > 1.1 * np.ptp(garment_points(None)[:, 0])


def test_outputs_never_overwrite_inputs(config_file, assets, capsys):
    # an output directory laid over the assets, with usdc assemblies, would replace garments/shirt.usdc
    text = config_file.read_text().replace("output: {directory: out}",
                                           "output: {directory: ., assembly_format: usdc}")
    config_file.write_text(text)
    before = assets["shirt"].read_bytes()
    assert _run(config_file) == 2
    assert "would overwrite an input layer" in capsys.readouterr().err
    assert assets["shirt"].read_bytes() == before
    code = main(["refit", "--source", str(assets["base"]), "--target", str(assets["wide"]),
                 "--garment", str(assets["shirt"]), "-o", str(assets["shirt"]), "--progress", "none"])
    assert code == 2 and assets["shirt"].read_bytes() == before


def test_concurrent_runs_merge_their_manifest_entries(config_file, assets):
    # two farm chunks split by target share one output directory
    plan_a = make_plan(load_config(config_file), targets=["wide"])
    plan_b = make_plan(load_config(config_file), targets=["tall"])
    from refit_pipeline.pipeline.runner import run_plan

    run_plan(plan_a, progress_mode="none")
    run_plan(plan_b, progress_mode="none")  # plan_b's manifest was read before plan_a wrote
    manifest = json.loads((assets["root"] / "out/manifest.json").read_text())
    assert set(manifest["tasks"]) == {"upper__wide", "upper__tall"}
    stage = Usd.Stage.Open(str(assets["root"] / "out/garments/shirt.usda"))
    names = stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").GetVariantNames()
    assert names == ["base", "tall", "wide"]


def test_parallel_jobs_split_frames_not_targets(config_file, assets):
    from refit_pipeline.pipeline.runner import make_jobs

    plan = make_plan(load_config(config_file))
    serial = make_jobs(plan, plan.tasks, 1)
    assert len(serial) == 1 and serial[0].times is None
    jobs = make_jobs(plan, plan.tasks, 2)
    # every garment pose is prepared once: chunks partition the frames, each takes all targets
    assert sorted(t for j in jobs for t in j.times) == list(FRAMES)
    assert all([b.name for b in j.targets] == ["wide", "tall"] for j in jobs)
    assert len(jobs) == 2


def test_default_value_of_an_animated_garment_is_refit_too(config_file, assets):
    from synthetic_stages import write_garment

    write_garment(assets["shirt"], FRAMES, name="Shirt", default=True)  # like the sample assets
    assert _run(config_file, "--target", "wide") == 0
    stage = Usd.Stage.Open(str(assets["root"] / "out/garments/shirt.usda"))
    stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection("wide")
    attr = stage.GetPrimAtPath("/Garment/Shirt").GetAttribute("points")
    assert attr.GetTimeSamples() == list(FRAMES)
    np.testing.assert_array_equal(np.asarray(attr.Get(Usd.TimeCode.Default())), np.asarray(attr.Get(1.0)))
    assert np.abs(np.asarray(attr.Get(Usd.TimeCode.Default())) - garment_points(None)).max() > 0.3
