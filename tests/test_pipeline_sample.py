"""The shipped config on the generated sample assets (skipped until sample_assets exist).

The default suite runs one small slice (one garment, one target, one frame); the full
sample run is marked slow.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd

from refit_pipeline.cli import main
from refit_pipeline.pipeline.config import load_config
from refit_pipeline.pipeline.plan import make_plan
from refit_pipeline.usd.skinning import posed_points_attr, skinned_world_points
from usd_diagnostics import no_diagnostics

REPO = Path(__file__).resolve().parents[1]
SAMPLE_CONFIG = REPO / "configs" / "sample.yaml"


def test_sample_config_covers_every_garment_and_character(sample_assets):
    cfg = load_config(SAMPLE_CONFIG)
    manifest = json.loads((sample_assets / "manifest.json").read_text())
    assert set(cfg.model.characters) == set(manifest["characters"])
    assert set(cfg.model.garments) == set(manifest["garments"])
    plan = make_plan(cfg)
    n_chars = len(cfg.model.characters)
    # tshirt+hoodie (one layer group), jeans, skirt and the two low-poly garments: each to
    # every character but its source
    assert len(plan.tasks) == 5 * (n_chars - 1)
    assert [u for u, _ in cfg.units()] == ["upper", "jeans", "skirt", "tshirt_lowpoly", "skirt_lowpoly"]
    assert cfg.model.frames == "all"


def _select(variant: str):
    from refit_pipeline.usd.layers import variant_selection_layer

    return variant_selection_layer("/Garment", "fit", variant)


def _points(assembly: Path, prim: str, variant: str, t: float):
    stage = Usd.Stage.Open(str(assembly))
    stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection(variant)
    # the sample config skins its refits: their per-pose points are in refit:posedPoints
    attr = posed_points_attr(stage.GetPrimAtPath(prim))
    return np.asarray(attr.Get(t)), attr.GetTimeSamples()


def test_sample_slice_runs_and_resolves(sample_assets, tmp_path, hashes):
    before = hashes(sample_assets / "garments") | hashes(sample_assets / "characters")
    out = tmp_path / "out"
    args = ["-q", "run", str(SAMPLE_CONFIG), "--garment", "skirt", "--target", "teen_female", "--frames", "2",
            "--output", str(out), "--progress", "none"]
    with no_diagnostics():
        assert main(args) == 0
    assembly = out / "garments/skirt.usda"
    refit, samples = _points(assembly, "/Garment/Skirt", "teen_female", 2)
    original, all_samples = _points(assembly, "/Garment/Skirt", "adult_female", 2)
    assert samples == [2.0] and len(all_samples) >= 2
    from pxr import Sdf

    stage = Usd.Stage.Open(Sdf.Layer.FindOrOpen(str(assembly)), _select("teen_female"))
    skinned = skinned_world_points(stage, "/Garment/Skirt", [2.0])[2.0]
    assert np.abs(skinned - refit).max() < 1e-3  # the rest frame is frame 2 itself: LBS gives the refit back
    assert refit.shape == original.shape and np.isfinite(refit).all()
    assert np.abs(refit - original).max() > 0.5  # centimetres: visibly refit
    assert main(args) == 0  # up to date
    assert (hashes(sample_assets / "garments") | hashes(sample_assets / "characters")) == before


@pytest.mark.parametrize("character", ["teen_male", "elder"])
def test_skinned_sample_bodies_match_their_baked_points(sample_assets, character):
    from refit_pipeline.usd.mesh import world_points
    from refit_pipeline.usd.skel import BodyEvaluator
    from refit_pipeline.usd.stage import open_stage

    skinned = open_stage(sample_assets / f"characters/{character}.usdc")
    baked = open_stage(sample_assets / f"characters/{character}_baked.usdc")
    body = BodyEvaluator(skinned.GetPrimAtPath("/Character/Body"))
    assert body.skinned
    for t in body.time_samples():
        np.testing.assert_allclose(body.points(Usd.TimeCode(t)),
                                   world_points(baked.GetPrimAtPath("/Character/Body"), Usd.TimeCode(t)),
                                   atol=1e-3)


@pytest.mark.slow
def test_full_sample_run(sample_assets, tmp_path):
    out = tmp_path / "out"
    assert main(["-q", "run", str(SAMPLE_CONFIG), "--output", str(out), "--workers", "2", "--progress", "none"]) == 0
    cfg = load_config(SAMPLE_CONFIG)
    for garment, spec in cfg.model.garments.items():
        stage = Usd.Stage.Open(str(out / f"garments/{garment}.usda"))
        vset = stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit")
        assert set(vset.GetVariantNames()) == set(cfg.model.characters)
        prim = stage.GetPrimAtPath(spec.prims()[0])
        src = {t: np.asarray(prim.GetAttribute("points").Get(t)) for t in prim.GetAttribute("points").GetTimeSamples()}
        for target in cfg.targets_of(garment):
            vset.SetVariantSelection(target)
            attr = posed_points_attr(prim)
            assert attr.GetName() == "refit:posedPoints"  # skinned (output.skinning: transfer)
            assert attr.GetTimeSamples() == sorted(src)
            for t, p in src.items():
                q = np.asarray(attr.Get(t))
                assert np.isfinite(q).all() and np.abs(q - p).max() > 0.5


SEQUENCE_CONFIG = REPO / "configs" / "sequence.yaml"


def test_sequence_sample_plays_the_key_poses(sample_assets):
    """The sample animation (sample_assets/sequences, configs/sequence.yaml): every frame a time
    sample of body and garment, the bodies exactly the characters' key poses interpolated by
    USD at each frame's key time, the garment at frame 1 exactly as modelled."""
    import sys

    sys.path.insert(0, str(sample_assets / "generator"))
    from sequence import FRAMES, Character, key_time

    from refit_pipeline.usd.mesh import load_mesh

    cfg = load_config(SEQUENCE_CONFIG)
    assert cfg.model.solver.binding == "first_pose"
    seq = sample_assets / "sequences"
    original = Character("heavy_adult")
    played = Character("heavy_adult", seq / "characters" / "heavy_adult.usdc")
    assert played.evaluator.time_samples() == [float(f) for f in range(1, FRAMES + 1)]
    for f in (1, 2, 17, 30, FRAMES):
        assert np.array_equal(played.body(f).points, original.body(key_time(f)).points)
    modelled = load_mesh(sample_assets / "garments" / "skirt.usdc", "/Garment/Skirt", 1)[0]
    first = load_mesh(seq / "garments" / "skirt.usdc", "/Garment/Skirt", 1)[0]
    last = load_mesh(seq / "garments" / "skirt.usdc", "/Garment/Skirt", FRAMES)[0]
    assert np.array_equal(first.points, modelled.points)
    assert np.abs(last.points - first.points).max() > 10.0  # centimetres: it is seated by then
    stage = Usd.Stage.Open(str(seq / "garments" / "skirt.usdc"))
    assert stage.GetPrimAtPath("/Garment/Skirt").GetAttribute("points").GetTimeSamples() == \
        [float(f) for f in range(1, FRAMES + 1)]


def test_sequence_sample_slice_runs(sample_assets, tmp_path, hashes):
    before = hashes(sample_assets / "sequences")
    out = tmp_path / "out"
    args = ["-q", "run", str(SEQUENCE_CONFIG), "--garment", "tshirt_lowpoly", "--target", "child",
            "--frames", "2-4", "--output", str(out), "--progress", "none"]
    with no_diagnostics():
        assert main(args) == 0
    stage = Usd.Stage.Open(str(out / "garments/tshirt_lowpoly.usda"))
    stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection("child")
    attr = stage.GetPrimAtPath("/Garment/Tshirt_lowpoly").GetAttribute("points")
    assert attr.GetTimeSamples() == [2.0, 3.0, 4.0]
    assert all(np.isfinite(np.asarray(attr.Get(t))).all() for t in (2, 3, 4))
    assert hashes(sample_assets / "sequences") == before


def test_output_does_not_depend_on_the_worker_count(sample_assets, tmp_path):
    """1 worker (a thread budget of 2: two targets refit at once, 2 BLAS threads) and 2 workers
    (1 thread each: one target after the other) write the same bytes, the skin weights
    included: their round-off tails (far below any weight that moves a vertex) differ with
    the thread count and must not reach the file."""
    outs = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        # a fresh process each, as a farm or a shell runs it (this one's BLAS is already set up)
        subprocess.run([sys.executable, "-m", "refit_pipeline", "-q", "run", str(SAMPLE_CONFIG), "--garment",
                        "tshirt_lowpoly", "--target", "child", "--target", "elder", "--output-dir", str(out),
                        "--workers", workers, "--progress", "none"], check=True)
        outs.append([(out / "tasks" / "tshirt_lowpoly" / f"{t}.usdc").read_bytes() for t in ("child", "elder")])
    assert outs[0] == outs[1]
