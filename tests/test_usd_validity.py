"""Every layer the pipeline writes passes pxr's own validators, and `validate` runs them on outputs.

pxr's validators are taken from its registry (every registered validator that is not
the project's own), so a validator a newer usd-core adds is checked too.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pxr import Sdf, Usd, UsdValidation

from refit_pipeline.cli import main

SAMPLE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "sample.yaml"


def _cli(*args) -> int:
    return main(["-q", *map(str, args)])


def pxr_validation_errors(path: Path) -> list[str]:
    """``name: message`` of every error or warning pxr's validators find on the stage of ``path``."""
    registry = UsdValidation.ValidationRegistry()
    validators = [v for v in registry.GetOrLoadAllValidators()
                  if not v.GetMetadata().name.startswith("refitPipeline:")]
    assert len(validators) > 10  # pxr's own (StageMetadataChecker, MissingReferenceValidator, ...)
    stage = Usd.Stage.Open(str(path))
    return [f"{e.GetName()}: {e.GetMessage()}" for e in UsdValidation.ValidationContext(validators).Validate(stage)
            if e.GetType() != UsdValidation.ValidationErrorType.None_]


def _layers(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.suffix in (".usd", ".usda", ".usdc"))


def test_every_layer_of_a_run_passes_pxr_validators(config_file, assets):
    root = assets["root"]
    assert _cli("run", config_file, "--output", root / "full", "--progress", "none") == 0
    # farm tasks in frame chunks, joined by value clips
    assert _cli("run", config_file, "--output", root / "chunks", "--shard", "1/1", "--chunk-size", "2",
                "--progress", "none") == 0
    assert _cli("assemble", config_file, "--output", root / "chunks") == 0
    # the one-off refit of a garment whose mesh is not the root prim
    assert _cli("refit", "--source-prim", f"{assets['base']}:/Character/Body", "--target-prim",
                f"{assets['wide']}:/Character/Body", "--garment-prim", f"{assets['shirt']}:/Garment/Shirt",
                "-o", root / "oneoff" / "shirt_wide.usda", "--progress", "none") == 0
    layers = _layers(root / "full") + _layers(root / "chunks") + _layers(root / "oneoff")
    names = {p.relative_to(root).as_posix() for p in layers}
    assert {"full/tasks/shirt/wide.usdc", "full/garments/jacket.usda", "chunks/tasks/jacket/tall.1-2.usdc",
            "chunks/garments/shirt.usda", "oneoff/shirt_wide.usda"} <= names
    assert len(layers) == 6 + 10 + 1
    problems = {p.relative_to(root).as_posix(): pxr_validation_errors(p) for p in layers}
    assert {k: v for k, v in problems.items() if v} == {}


def test_validate_runs_pxr_validators_on_every_output_layer(config_file, assets, capsys):
    root = assets["root"]
    assert _cli("run", config_file, "--progress", "none") == 0
    assert _cli("validate", config_file, "--outputs") == 0
    capsys.readouterr()
    # a task file without its defaultPrim, as written before: pxr's StageMetadataChecker refuses it
    task = root / "out" / "tasks" / "jacket" / "tall.usdc"
    layer = Sdf.Layer.FindOrOpen(str(task))
    layer.ClearDefaultPrim()
    layer.Save()
    assert pxr_validation_errors(task)
    assert _cli("validate", config_file, "--outputs") == 1
    fails = [line for line in capsys.readouterr().out.splitlines() if line.startswith("FAIL")]
    assert len(fails) == 1, fails
    assert "[outputs.jacket.tasks/jacket/tall.usdc]" in fails[0] and "MissingDefaultPrim" in fails[0]


def test_sample_slice_outputs_pass_pxr_validators(sample_assets, tmp_path):
    out = tmp_path / "out"
    assert _cli("run", SAMPLE_CONFIG, "--garment", "skirt", "--target", "teen_female", "--frames", "2",
                "--output", out, "--progress", "none") == 0
    layers = _layers(out)
    assert [p.relative_to(out).as_posix() for p in layers] == ["garments/skirt.usda", "tasks/skirt/teen_female.usdc"]
    assert {p.name: pxr_validation_errors(p) for p in layers} == {"skirt.usda": [], "teen_female.usdc": []}


if __name__ == "__main__":
    pytest.main([__file__])
