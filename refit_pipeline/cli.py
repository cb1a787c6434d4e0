"""Command line interface: ``refit-pipeline`` (also ``python -m refit_pipeline``).

Exit codes (docs/CLI.md):

- 0 success
- 1 validation failures (the ``validate`` command)
- 2 usage or config error
- 3 bad input asset (missing file or prim, bad topology, connectivity mismatch, units refused)
- 4 internal or environment error (a bug: run with ``--debug`` for the traceback; or an
  output that cannot be written: full disk, read-only folder, ``error: cannot write ...``)
- 5 ``assemble``: some tasks are not done yet
- 130 interrupted

Errors are printed as one line per problem on stderr, without a traceback unless
``--debug`` is given.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import traceback

import click

from refit_pipeline.errors import ConfigError, InputError, RefitError

EXIT_OK = 0
EXIT_VALIDATION = 1
EXIT_USAGE = 2
EXIT_INPUT = 3
EXIT_INTERNAL = 4
EXIT_INCOMPLETE = 5
EXIT_INTERRUPTED = 130

PROGRESS_CHOICES = ["auto", "bar", "plain", "openjd", "none"]
EXECUTORS = ["local", "dask"]


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.option("-v", "--verbose", count=True, help="Debug log output.")
@click.option("-q", "--quiet", is_flag=True, help="Only warnings and errors.")
@click.option("--log-json", is_flag=True, help="Log to stderr as one JSON object per line.")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.version_option(package_name="refit-pipeline", prog_name="refit-pipeline")
@click.pass_context
def cli(ctx: click.Context, verbose: int, quiet: bool, log_json: bool, debug: bool) -> None:
    """Refit garments from one character body to others that share its mesh connectivity."""
    from refit_pipeline.pipeline.logs import setup_logging

    level = logging.WARNING if quiet else (logging.DEBUG if verbose or debug else logging.INFO)
    setup_logging(level, log_json)
    ctx.obj = {"level": level, "log_json": log_json, "debug": debug}


@cli.command()
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--garment", "garments", multiple=True, metavar="G",
              help="Only this garment or layer group (repeatable).")
@click.option("--target", "targets", multiple=True, metavar="T", help="Only this target character (repeatable).")
@click.option("--frames", metavar="EXPR", help="Frames to refit, e.g. '1-10,20,30-40:2' (overrides the config).")
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True,
              help="Worker processes.")
@click.option("--force", is_flag=True, help="Redo tasks even when the manifest says they are up to date.")
@click.option("--dry-run", is_flag=True, help="Print the tasks and their state; write nothing.")
@click.option("--output", "out_dir", type=click.Path(file_okay=False), help="Override output.directory.")
@click.option("--progress", "progress_mode", type=click.Choice(PROGRESS_CHOICES), default="auto",
              show_default=True, help="Progress display; 'openjd' prints openjd_progress lines on stdout.")
@click.option("--task", "task_ids", multiple=True, metavar="ID",
              help="Only this farm task, UNIT@FRAMES as listed by `plan` (repeatable); writes no assembly.")
@click.option("--shard", metavar="K/N", help="Only farm tasks K, K+N, ... of `plan`'s list; writes no assembly.")
@click.option("--chunk-size", type=click.IntRange(1), default=None, metavar="N",
              help="Frames per farm task for --task/--shard ids (default 10).")
@click.option("--executor", type=click.Choice(EXECUTORS), default="local", show_default=True,
              help="local: this machine (--workers processes); dask: a dask.distributed cluster.")
@click.option("--scheduler", metavar="tcp://HOST:PORT", help="dask scheduler address (--executor dask).")
@click.option("--threads", type=click.IntRange(1, 1024), default=None, metavar="N",
              help="Threads one task may use (USD, BLAS, OpenMP), to fit a farm slot.")
@click.pass_context
def run(ctx, config, garments, targets, frames, workers, force, dry_run, out_dir, progress_mode, task_ids, shard,
        chunk_size, executor, scheduler, threads) -> int:
    """Refit every garment to every target in every pose, as described by CONFIG."""
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.pipeline.runner import run_plan, task_status

    if executor == "dask" and not scheduler:
        raise ConfigError("--executor dask needs --scheduler tcp://HOST:PORT")
    if scheduler and executor != "dask":
        raise ConfigError("--scheduler is only used with --executor dask")
    if threads:
        from refit_pipeline.pipeline.threads import limit_threads

        limit_threads(threads)
    cfg = load_config(config)
    plan = make_plan(cfg, garments=list(garments) or None, targets=list(targets) or None, frames=frames,
                     out_dir=out_dir)
    selected = plan.selected
    if task_ids or shard:
        return _run_farm(ctx, plan, task_ids, shard, chunk_size, force=force, dry_run=dry_run, workers=workers,
                         progress_mode=progress_mode, executor=executor, scheduler=scheduler, threads=threads)
    if chunk_size is not None:
        raise ConfigError("--chunk-size is only used with --task or --shard")
    if dry_run:
        from refit_pipeline.pipeline.execute import body_fingerprint

        status = task_status(plan, force)
        prints: dict[str, str] = {}

        def fingerprint(name: str) -> str:
            if name not in prints:
                try:
                    prints[name] = body_fingerprint(plan.bodies[name])
                except InputError as exc:
                    prints[name] = f"error: {exc}"
            return prints[name]

        problems = 0
        for t in selected:
            state = "up-to-date" if status[t.id] else "run"
            src, tgt = fingerprint(plan.sources[t.unit]), fingerprint(t.target)
            note = ""
            if tgt.startswith("error: ") or src.startswith("error: "):
                state, note = "bad-input", "  " + (tgt if tgt.startswith("error: ") else src)
            elif src != tgt:
                state, note = "bad-input", f"  connectivity differs from {plan.sources[t.unit]} ({tgt} vs {src})"
            problems += state == "bad-input"
            outs = ", ".join(os.path.relpath(p) for p in t.outputs.values())
            click.echo(f"{state:10s} {t.id:30s} {outs}{note}")
        click.echo(f"{sum(not s for s in status.values())} to run, {sum(status.values())} up to date, "
                   f"{problems} with bad inputs; output {plan.out_dir}", err=True)
        return EXIT_INPUT if problems else EXIT_OK
    summary = run_plan(plan, workers=workers, force=force, progress_mode=progress_mode,
                       log_level=ctx.obj["level"], log_json=ctx.obj["log_json"], executor=executor,
                       scheduler=scheduler, threads=threads)
    for tid, (kind, msg) in summary.failed.items():
        click.echo(f"error: task {tid}: {msg}", err=True)
    logging.getLogger("refit_pipeline").info(
        "%d ran, %d up to date, %d failed; %d assembly layers in %s", len(summary.ran), len(summary.skipped),
        len(summary.failed), len(summary.assemblies), plan.out_dir / "garments")
    return summary.exit_code


def _run_farm(ctx, plan, task_ids, shard, chunk_size, *, force, dry_run, workers, progress_mode, executor,
              scheduler, threads) -> int:
    """`run --task` / `run --shard`: farm tasks only (chunk files and records, no assembly)."""
    from refit_pipeline.pipeline import farm

    size = chunk_size or farm.DEFAULT_CHUNK_SIZE
    if task_ids and shard:
        raise ConfigError("--task and --shard cannot be combined")
    if shard:
        k, n = farm.parse_shard(shard)
        tasks = farm.shard(farm.farm_tasks(plan, size), k, n)
    else:
        tasks = farm.resolve_tasks(plan, list(task_ids), size)
    if dry_run:
        _print_farm_tasks(plan, tasks, force)
        return EXIT_OK
    summary = farm.run_farm_tasks(plan, tasks, force=force, progress_mode=progress_mode, workers=workers,
                                  executor=executor, scheduler=scheduler, threads=threads,
                                  log_level=ctx.obj["level"], log_json=ctx.obj["log_json"])
    for tid, (kind, msg) in summary.failed.items():
        click.echo(f"error: task {tid}: {msg}", err=True)
    logging.getLogger("refit_pipeline").info(
        "%d ran, %d up to date, %d failed; run `assemble` when every task is done", len(summary.ran),
        len(summary.skipped), len(summary.failed))
    return summary.exit_code


def _farm_task_rows(plan, tasks, force: bool) -> list[dict]:
    from refit_pipeline.pipeline import farm

    rows = []
    for ft in tasks:
        done = {t: (not force) and farm.chunk_done(plan, ft.unit, t, ft.times, ft.base[t], ft.label)
                for t in ft.targets}
        rows.append({
            "id": ft.id, "unit": ft.unit, "garments": ft.garments, "targets": ft.targets,
            "frames": ft.frames_expr, "state": "up-to-date" if all(done.values()) else "run",
            "outputs": sorted(os.path.relpath(p, plan.out_dir) for t in ft.targets
                              for p in farm.chunk_outputs(plan, ft, t).values()),
        })
    return rows


def _print_farm_tasks(plan, tasks, force: bool) -> None:
    for row in _farm_task_rows(plan, tasks, force):
        click.echo(f"{row['state']:10s} {row['id']:24s} frames {row['frames']:12s} targets {','.join(row['targets'])}")


@cli.command("plan")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--garment", "garments", multiple=True, metavar="G", help="Only this garment or layer group.")
@click.option("--target", "targets", multiple=True, metavar="T", help="Only this target character.")
@click.option("--frames", metavar="EXPR", help="Frames (overrides the config).")
@click.option("--chunk-size", type=click.IntRange(1), default=None, metavar="N",
              help="Frames per farm task (default 10).")
@click.option("--output", "out_dir", type=click.Path(file_okay=False), help="Override output.directory.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def plan_cmd(config, garments, targets, frames, chunk_size, out_dir, as_json) -> int:
    """List the farm tasks of CONFIG (unit x targets x frame chunk) with stable ids.

    Run one with `run CONFIG --task ID` (or a share with `--shard K/N`), then
    `assemble CONFIG` once all are done.
    """
    from refit_pipeline.pipeline import farm
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan

    plan = make_plan(load_config(config), garments=list(garments) or None, targets=list(targets) or None,
                     frames=frames, out_dir=out_dir)
    _refuse_unreadable_inputs(plan)
    size = chunk_size or farm.DEFAULT_CHUNK_SIZE
    rows = _farm_task_rows(plan, farm.farm_tasks(plan, size), False)
    if as_json:
        click.echo(json.dumps({"config": str(plan.config.path), "output": str(plan.out_dir), "chunk_size": size,
                               "tasks": rows}, indent=2))
    else:
        for row in rows:
            click.echo(f"{row['state']:10s} {row['id']:24s} frames {row['frames']:12s} targets {','.join(row['targets'])}")
        click.echo(f"{len(rows)} tasks ({sum(r['state'] == 'run' for r in rows)} to run); output {plan.out_dir}",
                   err=True)
    return EXIT_OK


@cli.command("assemble")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--frames", metavar="EXPR", help="Frames (as given to the tasks; overrides the config).")
@click.option("--output", "out_dir", type=click.Path(file_okay=False), help="Override output.directory.")
def assemble_cmd(config, frames, out_dir) -> int:
    """Write the assembly layers of CONFIG from finished tasks (joining frame chunks with value clips).

    Exit code 5 when some tasks are not done yet (their variants are left out).
    """
    from refit_pipeline.pipeline import farm
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan

    plan = make_plan(load_config(config), frames=frames, out_dir=out_dir)
    summary = farm.assemble(plan)
    for tid, what in summary.missing.items():
        click.echo(f"error: task {tid} not done: {what}", err=True)
    logging.getLogger("refit_pipeline").info("%d assembly layers in %s (%d targets joined from frame chunks)",
                                            len(summary.assemblies), plan.out_dir / "garments",
                                            len(summary.chunked))
    return EXIT_INCOMPLETE if summary.missing else EXIT_OK


@cli.command("export-job")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["openjd"]), default="openjd", show_default=True)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Job template file (.yaml/.json).")
@click.option("--chunk-size", type=click.IntRange(1), default=None, metavar="N", help="Frames per task (default 10).")
@click.option("--threads", type=click.IntRange(1, 1024), default=None, metavar="N",
              help="Threads per task (passed to every `run`).")
@click.option("--command", "command", default="refit-pipeline", show_default=True,
              help="How the farm host starts the CLI.")
def export_job(config, fmt, output, chunk_size, threads, command) -> int:
    """Write a farm job template for CONFIG (Open Job Description, for AWS Deadline Cloud)."""
    from refit_pipeline.pipeline import farm
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.jobs import openjd_template, write_template
    from refit_pipeline.pipeline.plan import make_plan

    plan = make_plan(load_config(config))
    _refuse_unreadable_inputs(plan)
    size = chunk_size or farm.DEFAULT_CHUNK_SIZE
    template = openjd_template(plan, farm.farm_tasks(plan, size), chunk_size=size, threads=threads,
                               command=command, template_dir=os.path.dirname(os.path.abspath(output)))
    write_template(template, output)
    logging.getLogger("refit_pipeline").info("wrote %s (%d steps)", output, len(template["steps"]))
    return EXIT_OK


@cli.command("report")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "report_dir", required=True, type=click.Path(file_okay=False),
              help="Report folder (index.html, report.json, img/); an earlier report there is replaced.")
@click.option("--garment", "garments", multiple=True, metavar="G", help="Only this garment or layer group.")
@click.option("--target", "targets", multiple=True, metavar="T", help="Only this target character.")
@click.option("--frames", metavar="EXPR", help="Frames (overrides the config).")
@click.option("--refits", "refits_dir", type=click.Path(file_okay=False),
              help="Where the run wrote (default: the config's output.directory).")
@click.option("--heat", type=click.Choice(["gap", "distortion"]), default="distortion", show_default=True,
              help="Heat map on the grid tiles: change of the distance to the body, or edge distortion.")
@click.option("--worst", type=click.IntRange(0), default=6, show_default=True, help="Worst refits shown large at the top.")
@click.option("--tile-width", type=click.IntRange(32, 2000), default=140, show_default=True,
              help="Pixels per view on the grid tiles (height is twice that).")
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True,
              help="Processes rendering side by side (same bytes as one).")
def report_cmd(config, report_dir, garments, targets, frames, refits_dir, heat, worst, tile_width, workers) -> int:
    """Render every refit of CONFIG's outputs and write an offline HTML report.

    Per garment: a grid of targets x frames (source fit, refit and heat map side by side,
    metric badges against the garment's quality gates, links to the USD files), worst
    targets first, and the worst refits overall at the top.
    """
    from refit_pipeline.report import build_report

    summary = build_report(config, report_dir, garments=list(garments) or None, targets=list(targets) or None,
                           frames=frames, refits_dir=refits_dir, heat=heat, worst=worst, tile_width=tile_width,
                           workers=workers)
    logging.getLogger("refit_pipeline").info(
        "wrote %s: %d refits, %d over a quality gate, %d missing; %d images in %.1f s (rendering %.1f s)",
        summary.path, summary.refits, summary.failed, summary.missing, summary.images, summary.seconds,
        summary.render_seconds)
    return EXIT_OK


@cli.command()
@click.option("--source", required=True, metavar="STAGE.usd:/Prim", help="Source character body.")
@click.option("--target", required=True, metavar="STAGE.usd:/Prim", help="Target character body.")
@click.option("--garment", required=True, metavar="STAGE.usd:/Prim", help="Garment mesh (or prim above meshes).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Output layer (.usd/.usda/.usdc).")
@click.option("--frames", metavar="EXPR", help="Frames to refit (default: every frame the garment has).")
@click.option("--tightness", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Tightness weight for every vertex (default: primvars:refit:tightness where present, else 1).")
@click.option("--tightness-primvar", default=None, metavar="NAME",
              help="Per-vertex tightness primvar (default 'refit:tightness' unless --tightness is given).")
@click.option("--seams/--no-seams", default=True, show_default=True, help="Use the 'st' UV panels as seams where present.")
@click.option("--mode", type=click.Choice(["full", "warp", "relax"]), default="full", show_default=True)
@click.option("--units", "units_policy", type=click.Choice(["convert", "error"]), default="convert", show_default=True,
              help="Convert bodies to the garment's metersPerUnit/upAxis, or refuse when they differ.")
@click.option("--progress", "progress_mode", type=click.Choice(PROGRESS_CHOICES), default="auto", show_default=True)
@click.option("--resolve-intersections/--no-resolve-intersections", default=None,
              help="Intersection post-pass (default: as a config's solver.resolve_intersections default).")
def refit(source, target, garment, output, frames, tightness, tightness_primvar, seams, mode, units_policy,
          progress_mode, resolve_intersections) -> int:
    """One-off refit of GARMENT from SOURCE to TARGET, no config needed.

    OUTPUT references the garment asset at its own prim path and carries the refit
    points (one time sample per frame) over it, with each frame's convergence record
    in the mesh prims' customData (refit:convergence); the last log line sums it up.
    """
    from refit_pipeline.pipeline.execute import parse_stage_prim, refit_one
    from refit_pipeline.pipeline.frame_ranges import parse_frames
    from refit_pipeline.pipeline.progress import Progress

    ext = os.path.splitext(output)[1]
    if ext not in (".usd", ".usda", ".usdc"):
        raise ConfigError(f"-o/--output: {output!r} must end in .usd, .usda or .usdc")
    try:
        frame_sel = parse_frames(frames) if frames is not None else None
    except ConfigError as exc:
        raise ConfigError(f"--{exc}") from None
    primvar = tightness_primvar if tightness_primvar is not None else (None if tightness is not None else "refit:tightness")
    progress = Progress(1, progress_mode)
    try:
        info = refit_one(garment=parse_stage_prim(garment, "--garment"), source=parse_stage_prim(source, "--source"),
                         target=parse_stage_prim(target, "--target"), out=output, frames=frame_sel,
                         tightness=tightness if tightness is not None else 1.0, tightness_primvar=primvar,
                         seams="auto" if seams else False,
                         solver={"mode": mode, "clusters": True, "max_iterations": 25, "tolerance": 1e-4,
                                 "resolve_intersections": _post_default() if resolve_intersections is None
                                 else resolve_intersections},
                         units_policy=units_policy, progress=lambda delta: progress.advance("refit", delta))
    finally:
        progress.close()
    conv = info["convergence"]
    logging.getLogger("refit_pipeline").info(
        "wrote %s (%d frames; converged %d/%d, worst residual %.3gx tolerance%s, %d refused rebindings)",
        info["output"], info["frames"], conv["frames"] - len(conv["not_converged"]), conv["frames"],
        conv["worst_residual_ratio"], f" at frame {conv['worst_frame']}" if conv["worst_frame"] else "",
        conv["refused_rebindings"])
    return EXIT_OK


@cli.command()
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def inspect(stage, as_json) -> int:
    """Meshes, point counts, connectivity fingerprints, time samples and skel bindings of STAGE."""
    from refit_pipeline.usd.inspect import format_inspect, inspect_stage

    info = inspect_stage(stage)
    click.echo(json.dumps(info, indent=2) if as_json else format_inspect(info))
    return EXIT_OK


@cli.command()
@click.argument("path", metavar="CONFIG_OR_STAGE", type=click.Path(exists=True, dir_okay=False))
@click.option("--outputs/--no-outputs", default=None,
              help="Also check the refit outputs (default: when the output directory exists).")
@click.option("--output", "out_dir", type=click.Path(file_okay=False), help="Override output.directory.")
@click.option("--frames", metavar="EXPR", help="Frames to check, e.g. '1-10,20' (overrides the config).")
@click.option("--role", type=click.Choice(["stage", "garment", "body"]), default="stage", show_default=True,
              help="For a STAGE: check every Mesh, a garment, or a body (stricter).")
@click.option("--prim", metavar="PATH", help="For a STAGE with --role garment/body: the prim to check.")
@click.option("--junit", "junit_file", type=click.Path(dir_okay=False), help="Write a JUnit XML report.")
@click.option("--json", "json_file", type=click.Path(dir_okay=False), help="Write a JSON report.")
@click.option("--strict", is_flag=True, help="Warnings fail too.")
@click.option("--jobs", type=click.IntRange(1, 256), default=min(2, os.cpu_count() or 1), show_default=True,
              help="Assets validated in parallel (one worker process each).")
@click.option("--timeout", type=click.FloatRange(min=1), default=600, show_default=True,
              help="Seconds one asset may take before it is reported as a failure.")
def validate(path, outputs, out_dir, frames, role, prim, junit_file, json_file, strict, jobs, timeout) -> int:
    """Check a config's assets and refit outputs, or one USD stage (docs/VALIDATE.md)."""
    from refit_pipeline.validate.cli import validate_command

    return validate_command(path, outputs=outputs, out_dir=out_dir, frames=frames, role=role, prim=prim,
                            junit_file=junit_file, json_file=json_file, strict=strict, jobs=jobs, timeout=timeout)


@cli.command()
@click.option("-o", "--output", type=click.Path(dir_okay=False), help="Write to a file instead of stdout.")
def schema(output) -> int:
    """Print the config's JSON Schema (for editor completion of the YAML)."""
    from refit_pipeline.pipeline.config import json_schema_text

    text = json_schema_text()
    if output:
        from refit_pipeline.files import write_text_atomic

        write_text_atomic(output, text)
    else:
        click.echo(text, nl=False)
    return EXIT_OK


def _refuse_unreadable_inputs(plan) -> None:
    """`plan` / `export-job` list work for a farm: an input stage that cannot be read is
    reported now (exit 3), not as failing farm tasks later. `run` fails only those tasks."""
    for t in plan.selected:
        if t.error:
            raise InputError(t.error[1])


def _one_line(exc: BaseException) -> str:
    return str(exc).strip() or type(exc).__name__


def _post_default() -> bool:
    from refit_pipeline.pipeline.config import RESOLVE_INTERSECTIONS_DEFAULT

    return RESOLVE_INTERSECTIONS_DEFAULT


def _adopt_usd_thread_limit() -> None:
    """Honour PXR_WORK_THREAD_LIMIT without pxr's stderr banner.

    Farms set the variable to fit a slot; pxr then prints a multi-line banner on stderr at
    import, which breaks our one-line errors. Take the value out of the environment before
    pxr loads (worker processes inherit that) and apply it through the Work API.
    """
    value = os.environ.pop("PXR_WORK_THREAD_LIMIT", None)
    if value is None:
        return
    try:
        limit = int(value)
    except ValueError:
        return
    os.environ["REFIT_PIPELINE_USD_THREADS"] = str(limit)
    from pxr import Work  # noqa: PLC0415 - only after the variable is gone

    Work.SetConcurrencyLimit(limit)


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns the process exit code (see module docstring)."""
    args = list(sys.argv[1:] if argv is None else argv)
    _adopt_usd_thread_limit()
    debug = "--debug" in args or os.environ.get("REFIT_PIPELINE_DEBUG") == "1"
    try:
        rv = cli.main(args=args, prog_name="refit-pipeline", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("interrupted", err=True)
        return EXIT_INTERRUPTED
    except click.ClickException as exc:  # usage errors
        exc.show()
        return EXIT_USAGE
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return EXIT_INTERRUPTED
    except ConfigError as exc:
        if debug:
            traceback.print_exc()
        for line in _one_line(exc).splitlines():
            click.echo(f"config error: {line}", err=True)
        return EXIT_USAGE
    except InputError as exc:
        if debug:
            traceback.print_exc()
        click.echo(f"input error: {_one_line(exc)}", err=True)
        return EXIT_INPUT
    except RefitError as exc:  # e.g. ExecutorError: the dask scheduler does not answer
        if debug:
            traceback.print_exc()
        click.echo(f"error: {_one_line(exc)}", err=True)
        return EXIT_INTERNAL
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence
        if debug:
            traceback.print_exc()
        click.echo(f"internal error: {type(exc).__name__}: {_one_line(exc)} (run with --debug for details)", err=True)
        return EXIT_INTERNAL
    return rv if isinstance(rv, int) else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
