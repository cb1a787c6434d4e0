"""Fault injection: SIGKILL a real ``run`` at random moments, then re-run to completion.

The run is a real CLI subprocess in its own process group (so ``--workers`` children
die with it, as when a farm pre-empts a job); the kill moments are drawn from a seeded
generator over the duration of an uninterrupted run. After every kill, every file in
the output folder must be either absent or byte-identical to the uninterrupted run's
(writes are atomic), and every manifest entry must describe files that are there with
those bytes. After the final, uninterrupted re-run, the folder must be byte-identical
to the reference: same files, same bytes, no temporaries left by the killed runs.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from refit_pipeline.files import temp_token

from conftest import tree_hashes
from synthetic_stages import write_sample_like_set

REPO = Path(__file__).resolve().parents[1]

# two units (no layer group) x two targets: four task files, two assemblies, a manifest
CONFIG = """\
version: 1
characters:
  base: {stage: characters/base.usdc, prim: /Character/Body}
  wide: {stage: characters/wide.usdc, prim: /Character/Body}
  tall: {stage: characters/tall.usda, prim: /Character}
garments:
  shirt: {stage: garments/shirt.usdc, source: base}
  jacket: {stage: garments/jacket.usda, source: base}
solver: {max_iterations: 6}
output: {directory: out}
"""


def _project(root: Path) -> Path:
    write_sample_like_set(root, frames=(1, 2, 3, 4, 5, 6))  # six poses: a unit takes a while to refit
    config = root / "config.yaml"
    config.write_text(CONFIG)
    return config


def _start(config: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    return subprocess.Popen([sys.executable, "-m", "refit_pipeline", "-q", "run", str(config), "--progress", "none",
                             *extra], env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)  # own process group: workers are killed with it


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=60)
    proc.stderr.close()


def _run_to_completion(config: Path, *extra: str) -> tuple[float, float]:
    """Run uninterrupted; returns (seconds until the first output file appeared, total seconds)."""
    out = config.parent / "out"
    t0 = time.perf_counter()
    first = None
    proc = _start(config, *extra)
    while proc.poll() is None:  # watch the folder to learn when writing starts
        if first is None and out.is_dir() and any(p.is_file() for p in out.rglob("*")):
            first = time.perf_counter() - t0
        time.sleep(0.005)
    total = time.perf_counter() - t0
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.returncode == 0, err
    return (first if first is not None else total), total


def _snapshot(out: Path) -> dict[str, int]:
    """{final file: mtime} (temporaries left out: they come and go within one write)."""
    if not out.is_dir():
        return {}
    return {str(p): p.stat().st_mtime_ns for p in out.rglob("*")
            if p.is_file() and ".tmp" not in p.name and ".probe" not in p.name}


def _wait_for_changes(proc: subprocess.Popen, out: Path, changes: int) -> None:
    """Return once ``changes`` final files appeared or were replaced in the output folder."""
    seen = _snapshot(out)
    while proc.poll() is None and changes > 0:
        try:
            now = _snapshot(out)
        except FileNotFoundError:  # a temporary vanished while listing
            continue
        if now != seen:
            changes -= 1
            seen = now
        time.sleep(0.002)


def _assert_consistent(out: Path, reference: dict[str, str]) -> None:
    """Whatever a killed run left is either absent or exactly the finished bytes."""
    if not out.is_dir():
        return
    now = tree_hashes(out)
    for rel, digest in now.items():
        if ".tmp" in rel or ".probe" in rel:
            continue  # a killed writer's temporary: never a final name, swept by the next run
        assert rel in reference, f"unexpected file {rel}"
        if rel != "manifest.json" and not rel.startswith("garments/"):
            assert digest == reference[rel], f"{rel} is not the finished file"
    if "manifest.json" in now:
        manifest = json.loads((out / "manifest.json").read_text())  # never half-written
        for entry in manifest["tasks"].values():
            for rel, digest in entry["outputs"].items():
                assert now.get(rel) == reference[rel] == digest, f"manifest records {rel} wrongly"


def _kill_and_resume(tmp_path: Path, kills: int, seed: int, extra: tuple[str, ...] = (),
                     require_partial: bool = True) -> None:
    reference_config = _project(tmp_path / "reference")
    _, duration = _run_to_completion(reference_config, *extra)
    reference = tree_hashes(tmp_path / "reference/out")
    config = _project(tmp_path / "killed")
    out = tmp_path / "killed/out"
    rng = random.Random(seed)
    partial = 0
    for i in range(kills):
        proc = _start(config, *extra)
        if i % 2 == 0:  # between writes: right after the first new final file, or the second
            _wait_for_changes(proc, out, rng.randint(1, 2))
            time.sleep(rng.uniform(0.0, 0.005))
        else:  # anywhere: start-up, reading, refitting or writing
            time.sleep(rng.uniform(0.1, duration))
        _kill_group(proc)
        _assert_consistent(out, reference)
        task_files = {r for r in tree_hashes(out) if r.startswith("tasks/")} if out.is_dir() else set()
        partial += 0 < len(task_files) < sum(r.startswith("tasks/") for r in reference)
    # serial runs write one unit's files ~0.1 s after the other's: a kill lands in between;
    # parallel units finish together, so there it depends on timing and is not required
    assert partial or not require_partial, "no kill landed between two units' task files"
    _run_to_completion(config, *extra)
    assert tree_hashes(out) == reference  # same files, same bytes, no leftovers


def test_killed_runs_resume_to_identical_outputs(tmp_path):
    _kill_and_resume(tmp_path, kills=3, seed=9)


@pytest.mark.slow
def test_killed_runs_resume_to_identical_outputs_many(tmp_path):
    _kill_and_resume(tmp_path, kills=12, seed=1009)


@pytest.mark.slow
def test_killed_parallel_runs_resume_to_identical_outputs(tmp_path):
    _kill_and_resume(tmp_path, kills=6, seed=2009, extra=("--workers", "2"), require_partial=False)


def test_leftover_temporaries_of_a_killed_run_are_swept(tmp_path):
    """A SIGKILLed writer leaves ``<name>.<pid>@<host>.tmp.<ext>``; the next run on that host removes it."""
    config = _project(tmp_path)
    _run_to_completion(config)
    out = tmp_path / "out"
    reference = tree_hashes(out)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that no longer runs
    stale = [out / f"tasks/shirt/wide.{temp_token(dead.pid)}.tmp.usdc",
             out / f"manifest.json.{temp_token(dead.pid)}.tmp", out / f"garments/shirt.{temp_token(dead.pid)}.probe.usda"]
    for p in stale:
        p.write_bytes(b"half a file")
    live = [out / f"tasks/shirt/tall.{temp_token()}.tmp.usdc",  # a live writer's file is left alone,
            out / f"tasks/jacket/tall.{dead.pid}@another-host.tmp.usdc"]  # and so are other hosts'
    for p in live:
        p.write_bytes(b"being written")
    _run_to_completion(config)
    assert not any(p.exists() for p in stale) and all(p.exists() for p in live)
    for p in live:
        p.unlink()
    assert tree_hashes(out) == reference  # and nothing else changed
