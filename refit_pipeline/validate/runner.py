"""Validate a config (inputs, then refit outputs) or a single stage.

Every asset is opened in its own worker process (``python -m
refit_pipeline.validate.worker``): a file that crashes the USD parser, or hangs it,
becomes a reported failure and the batch goes on. The main process never opens an
input stage; it only compares the facts workers return (units, connectivity
fingerprints, frames).

Phases (each runs its jobs in parallel, ``jobs`` at a time):

1. every garment stage (validators per mesh × frame);
2. every character stage (at the frames of the garments that use it) and every
   garment's distance to its source body;
3. with outputs: every garment's refit on every target (variants, frames, gates).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from refit_pipeline.validate.report import FAIL, PASS, WARN, CheckResult, Report

log = logging.getLogger(__name__)

WORKER = "refitPipeline:Worker"
CONNECTIVITY = "refitPipeline:Connectivity"
UNITS = "refitPipeline:Units"


def _rel(p: str | os.PathLike) -> str:
    try:
        r = os.path.relpath(p)
    except ValueError:  # other drive (Windows)
        return str(p)
    return r if not r.startswith("../../..") else str(p)


def run_worker(job: dict, timeout: float, threads: int) -> dict:
    """Run one job in a fresh process; a crash, hang or bad output becomes one failure."""
    with tempfile.TemporaryDirectory(prefix="refit_validate_") as tmp:
        job_file, out_file = Path(tmp) / "job.json", Path(tmp) / "out.json"
        job_file.write_text(json.dumps(job))
        env = dict(os.environ)
        env.setdefault("REFIT_PIPELINE_USD_THREADS", str(threads))
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, str(threads))
        env.pop("PXR_WORK_THREAD_LIMIT", None)  # pxr would print a banner; the worker applies the limit
        cmd = [sys.executable, "-m", "refit_pipeline.validate.worker", str(job_file), str(out_file)]
        what = job.get("path") or job.get("assembly") or job.get("garment", {}).get("stage")
        try:
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return _failure(job, f"timed out after {timeout:g} s validating {what}")
        if proc.returncode < 0:
            try:
                sig = signal.Signals(-proc.returncode).name
            except ValueError:
                sig = f"signal {-proc.returncode}"
            return _failure(job, f"worker crashed ({sig}) validating {what}")
        if proc.returncode != 0 or not out_file.is_file():
            tail = " ".join(proc.stderr.strip().splitlines()[-1:]) if proc.stderr.strip() else ""
            return _failure(job, f"worker exited with code {proc.returncode} validating {what}"
                                 + (f": {tail}" if tail else ""))
        out = json.loads(out_file.read_text())
        if "error" in out:
            log.debug("worker traceback:\n%s", out.get("traceback", ""))
            return _failure(job, f"internal error validating {what}: {out['error']}")
        return out


def _failure(job: dict, message: str) -> dict:
    asset = job.get("path") or job.get("assembly") or job.get("garment", {}).get("stage", "")
    r = CheckResult(WORKER, FAIL, job["subject"], asset, message=message)
    return {"results": [r.__dict__], "info": {"ok": False, "crashed": True}}


def run_in_process(job: dict) -> dict:
    """Run one job in this process (no crash isolation: for trusted assets and tests)."""
    from refit_pipeline.validate.worker import run

    try:
        return json.loads(json.dumps(run(job)))  # the same plain data a worker returns
    except Exception as exc:  # noqa: BLE001 - same contract as a worker: one failure
        return _failure(job, f"internal error: {type(exc).__name__}: {exc}")


class _Pool:
    def __init__(self, jobs: int, timeout: float, isolate: bool = True):
        self.jobs = max(1, jobs)
        self.timeout = timeout
        self.isolate = isolate
        self.threads = max(1, (os.cpu_count() or 1) // self.jobs)

    def map(self, jobs: list[dict]) -> list[dict]:
        if not jobs:
            return []
        if not self.isolate:
            return [run_in_process(j) for j in jobs]
        from refit_pipeline.pipeline.executors.local import ThreadExecutor

        # threads, each waiting on the worker process that isolates its asset
        outs: dict[int, dict] = {}
        ThreadExecutor(self.jobs).run(lambda pair, _report: run_worker(pair[1], self.timeout, self.threads),
                                      list(enumerate(jobs)), lambda pair, out, _error: outs.__setitem__(pair[0], out))
        return [outs[i] for i in range(len(jobs))]


def _collect(report: Report, outs: list[dict]) -> None:
    for out in outs:
        for r in out["results"]:
            r["asset"] = _rel(r["asset"])
            report.add(CheckResult(**r))


def validate_stage(path: str, *, frames: tuple[int, ...] | None = None, role: str = "stage",
                   prim: str | None = None, jobs: int = 1, timeout: float = 600.0, strict: bool = False,
                   isolate: bool = True, waive: dict[str, str] | None = None) -> Report:
    """Validate one stage: pxr's validators plus the project's, per mesh (× frame).

    Parameters
    ----------
    frames : frames whose time samples must exist (None: every authored sample).
    role : "stage" (every Mesh), "garment" (``prim`` and the meshes under it) or "body"
        (the one Mesh at or under ``prim``; non-manifold and degenerate faces fail).
    isolate : open the asset in a worker process (False: in this process, for trusted assets).
    waive : {check: reason}, checks whose failures and warnings are reported as waived.
    """
    t0 = time.perf_counter()
    report = Report(_rel(path), strict=strict)
    job = {"kind": "stage", "subject": f"stage.{Path(path).stem}", "path": str(Path(path).resolve()),
           "role": role, "frames": list(frames) if frames is not None else None}
    if role == "garment":
        job["prims"] = [prim] if prim else None
    elif role == "body":
        job["prim"] = prim
    _collect(report, _Pool(jobs, timeout, isolate).map([job]))
    _apply_waivers(report, waive or {}, "", str(path))
    report.seconds = time.perf_counter() - t0
    return report


def _apply_waivers(report: Report, waive: dict[str, str], subjects: str, where: str) -> None:
    used = report.waive(waive, subjects)
    for check in sorted(set(waive) - used):  # a typo'd check name waives nothing: say so
        log.warning("%s: the waiver for %s matched no failure or warning", where, check)


def _outputs_exist(out_dir: Path) -> bool:
    return (out_dir / "garments").is_dir() or (out_dir / "manifest.json").is_file()


def validate_config(path: str, *, outputs: bool | None = None, out_dir: str | None = None,
                    frames: str | None = None, jobs: int = 1, timeout: float = 600.0,
                    strict: bool = False, isolate: bool = True, waive: dict[str, str] | None = None) -> Report:
    """Validate a config's inputs and (``outputs`` True, or None and they exist) its refit outputs.

    The config's ``validate.waive`` checks, and ``waive``'s ({check: reason}, taking precedence),
    are reported as waived where they fail or warn on inputs; outputs stay strict.

    Raises
    ------
    ConfigError
        The config does not load, or ``frames`` is not a frame expression.
    """
    from refit_pipeline.errors import ConfigError
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.frame_ranges import parse_frames

    t0 = time.perf_counter()
    cfg = load_config(path)
    model = cfg.model
    try:
        frame_sel = parse_frames(frames if frames is not None else model.frames)
    except ConfigError as exc:
        raise ConfigError(f"--{exc}" if frames is not None else f"{cfg.path}: {exc}") from None
    report = Report(_rel(path), strict=strict)
    pool = _Pool(jobs, timeout, isolate)
    chars = {n: {"name": n, "stage": str(cfg.resolve(c.stage)), "prim": c.prim} for n, c in model.characters.items()}
    gout = dict(zip(model.garments, pool.map(_garment_jobs(cfg, frame_sel))))  # 1. garments
    _collect(report, gout.values())
    # garment frames that exist (selected): what bodies and outputs are checked at; None: a
    # static garment (its default value)
    gframes = {name: out["info"].get("frames") or None for name, out in gout.items()}
    cjobs = _character_jobs(cfg, chars, gframes)  # 2. characters and garment-to-body distances
    fjobs = [{"kind": "fit", "subject": f"inputs.garment.{name}",
              "garment": {"stage": str(cfg.resolve(g.stage)), "prims": g.prims()}, "source": chars[g.source],
              "frames": gframes[name], "max_distance": g.quality.max_body_distance}
             for name, g in model.garments.items() if _stage_opened(gout[name])]
    outs = pool.map(cjobs + fjobs)
    cout = {j["subject"].split(".")[-1]: o for j, o in zip(cjobs, outs[:len(cjobs)])}
    _collect(report, outs)
    _cross_checks(report, cfg, gout, cout, chars)
    base = cfg.resolve(out_dir if out_dir is not None else model.output.directory)  # 3. outputs
    if outputs or (outputs is None and _outputs_exist(base)):
        _collect(report, pool.map(_output_jobs(cfg, chars, gframes, base)))
    else:
        log.info("no outputs in %s; validated inputs only (--outputs to require them)", base)
    _apply_waivers(report, {**model.validate_.waive, **(waive or {})}, "inputs.", _rel(path))
    report.seconds = time.perf_counter() - t0
    return report


def _garment_jobs(cfg, frame_sel) -> list[dict]:
    """A stage job per garment; with selected frames, a garment lacking some only warns."""
    return [{"kind": "stage", "subject": f"inputs.garment.{name}", "path": str(cfg.resolve(g.stage)),
             "role": "garment", "prims": g.prims(), "frames": list(frame_sel) if frame_sel else None,
             "soften": ["refitPipeline:TimeSamples"] if frame_sel else []}
            for name, g in cfg.model.garments.items()]


def _character_jobs(cfg, chars: dict, gframes: dict) -> list[dict]:
    """A body stage job per character some garment uses (as source or target), at the frames
    of the garments that use it."""
    users: dict[str, set[float]] = {c: set() for c in chars}
    used: set[str] = set()
    for name, g in cfg.model.garments.items():
        for c in [g.source, *cfg.targets_of(name)]:
            used.add(c)
            users[c].update(gframes[name] or [])
    return [{"kind": "stage", "subject": f"inputs.character.{c}", "path": chars[c]["stage"], "role": "body",
             "prim": chars[c]["prim"], "frames": sorted(users[c]) or None} for c in chars if c in used]


def _output_jobs(cfg, chars: dict, gframes: dict, base: Path) -> list[dict]:
    """An output job per garment: its assembly's variants, one per target, and their gates."""
    model = cfg.model
    jobs = []
    for name, g in model.garments.items():
        targets = cfg.targets_of(name)
        jobs.append({"kind": "output", "subject": f"outputs.{name}",
                     "assembly": str(base / "garments" / f"{name}.{model.output.assembly_format}"),
                     "variant_set": model.output.variant_set,
                     "garment": {"stage": str(cfg.resolve(g.stage)), "prims": g.prims()},
                     "source": chars[g.source], "targets": [chars[t] for t in targets],
                     "task_files": {t: str(base / "tasks" / name / f"{t}.{model.output.task_format}")
                                    for t in targets},
                     "frames": gframes[name], "gates": g.quality.model_dump()})
    return jobs


def _stage_opened(out: dict) -> bool:
    return not out["info"].get("crashed") and "meshes" in out["info"]


def _cross_checks(report: Report, cfg, gout: dict, cout: dict, chars: dict) -> None:
    """Connectivity of every target body against the source body, and units/up axis."""
    model = cfg.model

    def body_print(c: str) -> str | None:
        info = cout.get(c, {}).get("info", {})
        meshes = info.get("meshes") or {}
        return next(iter(meshes.values()), {}).get("fingerprint") if meshes else None

    def body_prim(c: str) -> str:
        meshes = cout.get(c, {}).get("info", {}).get("meshes") or {}
        return next(iter(meshes), chars[c]["prim"] or "")

    for name, g in model.garments.items():
        subject = f"inputs.garment.{name}"
        src_print = body_print(g.source)
        ginfo = gout[name]["info"]
        for t in cfg.targets_of(name):
            asset = _rel(chars[t]["stage"])
            tp = body_print(t)
            if src_print is None or tp is None:
                continue  # the body's own checks already failed
            ok = tp == src_print
            report.add(CheckResult(CONNECTIVITY, PASS if ok else FAIL, subject, asset, body_prim(t), "",
                                   f"connectivity {tp}" + ("" if ok else f" differs from source "
                                                                         f"{g.source!r} ({src_print})")))
        if "meters_per_unit" not in ginfo:
            continue
        for c in [g.source, *cfg.targets_of(name)]:
            binfo = cout.get(c, {}).get("info", {})
            if "meters_per_unit" not in binfo:
                continue
            same = (abs(binfo["meters_per_unit"] - ginfo["meters_per_unit"]) <= 1e-9 * ginfo["meters_per_unit"]
                    and binfo["up_axis"] == ginfo["up_axis"])
            msg = (f"character {c!r}: metersPerUnit={binfo['meters_per_unit']:g} upAxis={binfo['up_axis']}, "
                   f"garment: metersPerUnit={ginfo['meters_per_unit']:g} upAxis={ginfo['up_axis']}")
            status = PASS if same else (FAIL if model.units == "error" else WARN)
            if not same:
                msg += " (units: error)" if model.units == "error" else " (converted by run)"
            report.add(CheckResult(UNITS, status, subject, _rel(chars[c]["stage"]), body_prim(c), "", msg))
