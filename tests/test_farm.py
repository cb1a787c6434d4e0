"""Farm execution: frame-chunk tasks, assemble with value clips, Open Job Description, Dask.

Everything runs for real on tiny synthetic stages: the CLI in-process, ``openjd run``
(openjd-cli) as a subprocess, and a dask.distributed scheduler with two worker
processes on 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, Vt

from conftest import tree_hashes
from refit_pipeline.cli import main
from usd_diagnostics import no_diagnostics

PRIMS = {"shirt": "/Garment/Shirt", "jacket": "/Garment/Jacket"}
TARGETS = ("base", "wide", "tall")
CLI = [sys.executable, "-m", "refit_pipeline"]


def _cli(*args) -> int:
    return main(["-q", *map(str, args)])


def _resolved(out: Path, garment: str, variant: str, frames=(1.0, 2.0, 3.0)) -> list[np.ndarray]:
    """points at every frame and the default time code, and extent at every frame, of one variant."""
    stage = Usd.Stage.Open(str(out / "garments" / f"{garment}.usda"))
    stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection(variant)
    prim = stage.GetPrimAtPath(PRIMS[garment])
    pts, ext = prim.GetAttribute("points"), prim.GetAttribute("extent")
    return [np.asarray(pts.Get(t)) for t in frames] + [np.asarray(pts.Get())] + [np.asarray(ext.Get(t)) for t in frames]


def _assert_same_resolution(a: Path, b: Path) -> None:
    """Every variant of every garment resolves to identical points (and extents) in a and b."""
    for garment in PRIMS:
        for variant in TARGETS:
            with no_diagnostics():  # clips resolve without warnings
                got, want = _resolved(a, garment, variant), _resolved(b, garment, variant)
            for x, y in zip(got, want):
                np.testing.assert_array_equal(x, y)


@pytest.fixture
def full_run(config_file, assets) -> Path:
    """A plain `run` of the synthetic config, the reference for every farm variant."""
    assert _cli("run", config_file, "--output", assets["root"] / "full", "--progress", "none") == 0
    return assets["root"] / "full"


def test_plan_lists_stable_ids_and_chunks(config_file, capsys):
    assert _cli("plan", config_file, "--chunk-size", "2", "--json") == 0
    first = json.loads(capsys.readouterr().out)
    assert [t["id"] for t in first["tasks"]] == ["upper@1-2", "upper@3"]
    t = first["tasks"][0]
    assert t["garments"] == ["shirt", "jacket"] and t["targets"] == ["wide", "tall"] and t["frames"] == "1-2"
    assert sorted(Path(p).name for p in t["outputs"]) == ["tall.1-2.usdc", "tall.1-2.usdc",
                                                         "wide.1-2.usdc", "wide.1-2.usdc"]
    # no two tasks share an output file
    outs = [p for task in first["tasks"] for p in task["outputs"]]
    assert len(outs) == len(set(outs))
    assert _cli("plan", config_file, "--chunk-size", "2", "--json") == 0
    assert json.loads(capsys.readouterr().out) == first  # stable


def test_chunk_tasks_assemble_to_the_points_of_run(config_file, assets, full_run, capsys):
    out = assets["root"] / "farm"
    common = ["--output", out, "--progress", "none", "--chunk-size", "2"]
    assert _cli("run", config_file, "--task", "upper@1-2", *common) == 0
    # the assembly is refused until every chunk is done: one line per missing task, exit 5
    capsys.readouterr()
    assert _cli("assemble", config_file, "--output", out) == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: task upper__wide not done: frames 3", "error: task upper__tall not done: frames 3"]
    assert _cli("run", config_file, "--shard", "2/2", *common) == 0  # the other chunk
    assert _cli("assemble", config_file, "--output", out) == 0
    assert not (out / "manifest.json").exists()  # farm tasks write only their own files
    _assert_same_resolution(out, full_run)
    layer = (out / "garments" / "shirt.usda").read_text()
    assert "clips" in layer and "../tasks/shirt/wide.3.usdc" in layer

    # retried tasks and assembly are no-ops: same bytes, files not rewritten
    before = tree_hashes(out)
    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    assert _cli("run", config_file, "--shard", "1/1", *common) == 0
    assert _cli("assemble", config_file, "--output", out) == 0
    assert tree_hashes(out) == before
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == mtimes

    # a farm that chunks differently (OpenJD CHUNK[INT]) passes any frame expression
    other = assets["root"] / "farm2"
    assert _cli("run", config_file, "--task", "upper@1", "--output", other, "--progress", "none") == 0
    assert _cli("run", config_file, "--task", "upper@2-3", "--output", other, "--progress", "none") == 0
    assert _cli("assemble", config_file, "--output", other) == 0
    _assert_same_resolution(other, full_run)


def test_assemble_after_a_plain_run_references_its_task_files(config_file, full_run, hashes):
    before = hashes(full_run)
    assert _cli("assemble", config_file, "--output", full_run) == 0
    assert hashes(full_run) == before  # same assemblies as `run` wrote


def test_bad_task_ids_are_one_line_usage_errors(config_file, capsys):
    for tid, text in (("upper", "expected UNIT@FRAMES"), ("coat@1-2", "unknown garment or layer group 'coat'"),
                      ("upper@7-9", "selects none of upper's frames (1-3)"), ("upper@x", "cannot parse 'x'")):
        assert _cli("run", config_file, "--task", tid, "--progress", "none") == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("config error: ") and text in err[0], err
    assert _cli("run", config_file, "--shard", "3/2") == 2
    assert "expected K/N" in capsys.readouterr().err


def test_threads_bounds_usd_and_blas(config_file, assets):
    from pxr import Work

    saved = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                            "REFIT_PIPELINE_USD_THREADS")}
    limit = Work.GetConcurrencyLimit()
    try:
        assert _cli("run", config_file, "--threads", "1", "--progress", "none") == 0
        assert Work.GetConcurrencyLimit() == 1
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1" and os.environ["REFIT_PIPELINE_USD_THREADS"] == "1"
    finally:
        Work.SetConcurrencyLimit(limit)
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)


def test_openjd_template_validates_and_runs_end_to_end(config_file, assets, full_run):
    from openjd.model import decode_job_template

    job = assets["root"] / "job" / "refit.yaml"
    command = " ".join(CLI)
    assert _cli("export-job", config_file, "--format", "openjd", "-o", job, "--chunk-size", "2",
                "--threads", "1", "--command", command) == 0
    import yaml

    template = yaml.safe_load(job.read_text())
    decoded = decode_job_template(template=template, supported_extensions=["TASK_CHUNKING"])
    assert [s.name for s in decoded.steps] == ["Refit_upper", "Assemble"]
    frame = template["steps"][0]["parameterSpace"]["taskParameterDefinitions"][0]
    assert frame["type"] == "CHUNK[INT]" and frame["range"] == "1-3" and frame["chunks"]["defaultTaskCount"] == 2
    assert template["steps"][1]["dependencies"] == [{"dependsOn": "Refit_upper"}]
    openjd = Path(sys.executable).with_name("openjd")
    out = assets["root"] / "openjd_out"
    res = subprocess.run([str(openjd), "run", str(job), "-p", f"Config={config_file}", "-p", f"Output={out}"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "openjd_progress: 100" in res.stdout and "Chunks run: 3" in res.stdout  # 2 refit chunks + assemble
    assert sorted(p.name for p in (out / "tasks" / "shirt").iterdir()) == [
        "tall.1-2.usdc", "tall.3.usdc", "wide.1-2.usdc", "wide.3.usdc"]
    _assert_same_resolution(out, full_run)


def test_dask_cluster_gives_the_bytes_of_a_local_run(config_file, assets, full_run):
    from refit_pipeline.pipeline.executors.dask import loopback_cluster

    dask_out, chunk_out = assets["root"] / "dask", assets["root"] / "dask_chunks"
    with loopback_cluster(n_workers=2) as address:
        assert _cli("run", config_file, "--output", dask_out, "--executor", "dask", "--scheduler", address,
                    "--progress", "none") == 0
        # farm tasks through the cluster too
        assert _cli("run", config_file, "--output", chunk_out, "--shard", "1/1", "--chunk-size", "1",
                    "--executor", "dask", "--scheduler", address, "--progress", "none") == 0
    assert tree_hashes(dask_out) == tree_hashes(full_run)
    assert _cli("assemble", config_file, "--output", chunk_out) == 0
    _assert_same_resolution(chunk_out, full_run)


def test_dask_jobs_share_their_hosts_cores_without_threads():
    """Without --threads a job on a dask worker takes its host's cores over the worker threads
    on that host (two single-threaded workers here: half each), not every core; --threads wins."""
    from refit_pipeline.pipeline.executors.dask import DaskExecutor, default_job_threads, loopback_cluster

    assert [default_job_threads(c, s) for c, s in ((8, 2), (2, 2), (2, 4), (16, 1))] == [4, 1, 1, 16]

    def budget(item, progress):
        from refit_pipeline.geometry.concurrency import thread_budget

        return thread_budget()

    with loopback_cluster(n_workers=2) as address:
        for threads, expected in ((None, default_job_threads(os.cpu_count() or 1, 2)), (3, 3)):
            executor = DaskExecutor(address, threads=threads)
            got = []
            try:
                executor.run(budget, range(4), lambda item, value, error: got.append((value, error)))
            finally:
                executor.close()
            assert got == [(expected, None)] * 4


def test_unreachable_scheduler_is_one_line_exit_4(config_file, capsys):
    import socket

    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rc = main(["-q", "run", str(config_file), "--executor", "dask", "--scheduler", f"tcp://127.0.0.1:{port}",
               "--progress", "none"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 4 and len(err) == 1 and err[0].startswith(f"error: cannot reach dask scheduler tcp://127.0.0.1:{port}")
    assert main(["-q", "run", str(config_file), "--executor", "dask"]) == 2


def test_static_garment_is_one_task_and_assembles(tmp_path):
    from synthetic_stages import write_baked_character, write_garment

    (tmp_path / "characters").mkdir()
    write_baked_character(tmp_path / "characters/a.usdc", frames=())
    write_baked_character(tmp_path / "characters/b.usdc", (1.2, 1.0, 1.0), frames=())
    write_garment(tmp_path / "g.usda", frames=())
    cfg = tmp_path / "c.yaml"
    cfg.write_text("version: 1\ncharacters:\n  a: {stage: characters/a.usdc}\n  b: {stage: characters/b.usdc}\n"
                   "garments:\n  g: {stage: g.usda, source: a}\noutput: {directory: out}\n")
    assert _cli("run", cfg, "--output", tmp_path / "full", "--progress", "none") == 0
    assert _cli("run", cfg, "--task", "g@static", "--progress", "none") == 0
    assert _cli("assemble", cfg) == 0
    for d in ("full", "out"):
        stage = Usd.Stage.Open(str(tmp_path / d / "garments/g.usda"))
        stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit").SetVariantSelection("b")
        attr = stage.GetPrimAtPath("/Garment/Tshirt").GetAttribute("points")
        assert attr.GetTimeSamples() == []
        if d == "full":
            want = np.asarray(attr.Get())
    np.testing.assert_array_equal(np.asarray(attr.Get()), want)
    assert (tmp_path / "out/tasks/g/b.static.usdc").is_file()


def test_failed_chunk_leaves_no_record_and_exit_3(config_file, assets, capsys):
    from synthetic_stages import write_baked_character

    write_baked_character(assets["root"] / "characters/wide.usdc", (1.2, 1.0, 1.1), (1, 2, 3), break_topology=True)
    assert _cli("run", config_file, "--task", "upper@1-3", "--progress", "none") == 3
    err = capsys.readouterr().err
    assert "error: task upper__wide@1-3:" in err and "connectivity" in err
    records = sorted(p.name for p in (assets["root"] / "out/records/upper").iterdir())
    assert records == ["tall.1-3.json"]  # the good target is done and recorded
    assert _cli("assemble", config_file) == 5


def test_first_pose_binding_gives_the_same_frames_for_any_chunking(config_file, assets):
    """solver.binding first_pose binds every frame where the garment's first frame binds:
    a chunk without that frame still binds there, so chunked and plain runs agree."""
    text = config_file.read_text().replace("solver: {max_iterations: 10}",
                                           "solver: {max_iterations: 10, binding: first_pose}")
    assert text != config_file.read_text()
    config_file.write_text(text)
    # the shirt slides along the body from frame to frame (its frames repeat one pose otherwise),
    # so each frame's own closest points are not the first frame's
    stage = Usd.Stage.Open(str(assets["root"] / "garments" / "shirt.usdc"))
    points = stage.GetPrimAtPath(PRIMS["shirt"]).GetAttribute("points")
    for t in (2.0, 3.0):
        p = np.asarray(points.Get(t), dtype=np.float64)
        points.Set(Vt.Vec3fArray.FromNumpy((p + [0.02 * (t - 1), 0.0, 0.0]).astype(np.float32)), t)
    stage.GetRootLayer().Save()
    per_pose = assets["root"] / "per_pose"
    config_file.write_text(text.replace("binding: first_pose", "binding: per_pose"))
    assert _cli("run", config_file, "--output", per_pose, "--progress", "none") == 0
    config_file.write_text(text)
    plain = assets["root"] / "plain"
    assert _cli("run", config_file, "--output", plain, "--progress", "none") == 0
    chunked = assets["root"] / "chunked"
    for task in ("upper@2-3", "upper@1"):  # the chunk without the first frame runs first
        assert _cli("run", config_file, "--task", task, "--output", chunked, "--progress", "none") == 0
    assert _cli("assemble", config_file, "--output", chunked) == 0
    _assert_same_resolution(chunked, plain)
    # and the binding is the first frame's: frame 3 differs from its per-pose refit
    first, own = _resolved(plain, "shirt", "wide")[2], _resolved(per_pose, "shirt", "wide")[2]
    assert np.abs(first - own).max() > 1e-4


def test_export_job_without_openjd_model_warns_that_the_template_is_unvalidated(monkeypatch, caplog):
    """Without the farm extra the template cannot be validated here: one warning says so and how
    to install it (it used to be skipped silently)."""
    import sys

    from refit_pipeline.pipeline.jobs import validate_openjd

    monkeypatch.setitem(sys.modules, "openjd.model", None)  # as on a machine without openjd-model
    with caplog.at_level("WARNING"):
        assert validate_openjd({"specificationVersion": "jobtemplate-2023-09"}) is False
    assert 'openjd-model is not installed' in caplog.text and 'pip install ".[farm]"' in caplog.text
    monkeypatch.undo()
    from refit_pipeline.errors import ConfigError

    with pytest.raises(ConfigError, match="invalid Open Job Description template"):  # installed: it checks
        validate_openjd({"specificationVersion": "jobtemplate-2023-09"})
