"""Shared fixtures: synthetic stages on disk, configs, file hashing, sample assets."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # synthetic_stages, usd_diagnostics

from synthetic_stages import write_sample_like_set  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SAMPLE_ASSETS = REPO / "sample_assets"

SYNTHETIC_CONFIG = """\
version: 1
characters:
  base: {stage: characters/base.usdc, prim: /Character/Body}
  wide: {stage: characters/wide.usdc, prim: /Character/Body}
  tall: {stage: characters/tall.usda, prim: /Character}
garments:
  shirt:
    stage: garments/shirt.usdc
    source: base
    layer_group: upper
    tightness: {primvar: "refit:tightness", subset_family: region, subsets: {collar: 2.0}}
  jacket:
    stage: garments/jacket.usda
    source: base
    layer_group: upper
solver: {max_iterations: 10}
output: {directory: out}
"""


@pytest.fixture(autouse=True)
def _engine_thread_budget(monkeypatch):
    """An in-process `--threads N` (test_farm) sets the engine's thread budget: undone after each test."""
    monkeypatch.delenv("REFIT_PIPELINE_THREADS", raising=False)
    yield
    if "refit_pipeline.geometry.concurrency" in sys.modules:
        sys.modules["refit_pipeline.geometry.concurrency"].set_thread_budget(None)


@pytest.fixture
def assets(tmp_path: Path) -> dict[str, Path]:
    """Three characters (two baked, one skinned) and two garments under tmp_path."""
    paths = write_sample_like_set(tmp_path)
    paths["root"] = tmp_path
    return paths


@pytest.fixture
def config_file(assets) -> Path:
    """A config refitting shirt + jacket (a layer group) from base to wide and tall."""
    path = assets["root"] / "config.yaml"
    path.write_text(SYNTHETIC_CONFIG)
    return path


def tree_hashes(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``root``."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def hashes():
    return tree_hashes


@pytest.fixture
def sample_assets() -> Path:
    """The sample assets (committed; a missing one is a failure, never a skip)."""
    assert (SAMPLE_ASSETS / "manifest.json").is_file(), "sample_assets/manifest.json missing (make assets)"
    return SAMPLE_ASSETS
