"""Fault injection: SIGKILL a real ``run`` at random moments, then re-run to completion.

The run is a real CLI subprocess in its own process group (so ``--workers`` children
die with it, as when a farm pre-empts a job). Kill moments come from a seeded generator:
every other kill is at a random write step (the run SIGKILLs itself right after its N-th
temporary file is written, or right after it is replaced into place:
``REFIT_PIPELINE_KILL_AT_WRITE_STEP``, refit_pipeline/files.py), the others at a random
moment of the run (``os.killpg`` from the test), wherever that falls. After every kill, every file in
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

from refit_pipeline.files import KILL_AT_ENV, temp_token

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


def _start(config: Path, *extra: str, kill_at_write_step: int | None = None) -> subprocess.Popen:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop(KILL_AT_ENV, None)
    if kill_at_write_step is not None:
        env[KILL_AT_ENV] = str(kill_at_write_step)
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


def _kill_and_resume(tmp_path: Path, kills: int, seed: int, extra: tuple[str, ...] = ()) -> None:
    reference_config = _project(tmp_path / "reference")
    _, duration = _run_to_completion(reference_config, *extra)
    reference = tree_hashes(tmp_path / "reference/out")
    config = _project(tmp_path / "killed")
    out = tmp_path / "killed/out"
    rng = random.Random(seed)
    partial = 0
    history = []  # task files after each kill, for the failure message
    for i in range(kills):
        if i % 2 == 0:
            # at a write step: the run SIGKILLs itself when its N-th temporary is written
            # (odd N) or replaced into place (even N). A full run has 16 steps: 4 task files,
            # the manifest after each of the 2 units, 2 assemblies; steps 2-9 fall between
            # the first and the last task file
            step = rng.randint(2, 9) if i == 0 else rng.randint(1, 16)
            proc = _start(config, *extra, kill_at_write_step=step)
            proc.wait(timeout=600)
            assert proc.returncode == -signal.SIGKILL or (i > 0 and proc.returncode == 0), \
                f"kill {i} at write step {step}: exit code {proc.returncode}: {proc.stderr.read().decode()}"
        else:  # at a random moment: start-up, reading, refitting or writing
            proc = _start(config, *extra)
            time.sleep(rng.uniform(0.1, duration))
        _kill_group(proc)  # and any worker processes it left
        _assert_consistent(out, reference)
        task_files = {r for r in tree_hashes(out) if r.startswith("tasks/")} if out.is_dir() else set()
        finished = {r for r in task_files if ".tmp" not in r}  # a temporary is not a task file yet
        partial += 0 < len(finished) < sum(r.startswith("tasks/") for r in reference)
        history.append(sorted(task_files))
    # the first kill is at write step 2..9 of a full run: some task files are there, not all
    assert partial, f"no kill landed between two task files: {history}"
    _run_to_completion(config, *extra)
    assert tree_hashes(out) == reference  # same files, same bytes, no leftovers


def test_killed_runs_resume_to_identical_outputs(tmp_path):
    _kill_and_resume(tmp_path, kills=3, seed=9)


@pytest.mark.slow
def test_killed_runs_resume_to_identical_outputs_many(tmp_path):
    _kill_and_resume(tmp_path, kills=12, seed=1009)


@pytest.mark.slow
def test_killed_parallel_runs_resume_to_identical_outputs(tmp_path):
    _kill_and_resume(tmp_path, kills=6, seed=2009, extra=("--workers", "2"))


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
