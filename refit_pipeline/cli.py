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
import time
import traceback

import click

from refit_pipeline.errors import (
    EXIT_INCOMPLETE,
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    ConfigError,
    InputError,
    RefitError,
    exit_code_of,
)
from refit_pipeline.text import one_line

PROGRESS_CHOICES = ["auto", "bar", "plain", "openjd", "none"]
EXECUTORS = ["local", "dask"]

#: the order of the work, as `--help` lists the commands; the rest follow under "Other commands"
WORK_ORDER = ["inspect", "validate", "plan", "run", "assemble", "report", "export-job"]


class _Command(click.Command):
    """A command whose old option spellings (:class:`_Option` aliases) the shell does not offer."""

    def shell_complete(self, ctx: click.Context, incomplete: str):
        hidden = {a for p in self.params for a in getattr(p, "aliases", ())}
        return [item for item in super().shell_complete(ctx, incomplete) if item.value not in hidden]


class _Commands(click.Group):
    """Commands listed in the order of the work, then the others, each with a one-line summary."""

    command_class = _Command

    def list_commands(self, ctx: click.Context) -> list[str]:
        rest = sorted(n for n in self.commands if n not in WORK_ORDER)
        return [n for n in WORK_ORDER if n in self.commands] + rest

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        names = self.list_commands(ctx)
        width = formatter.width - 6 - max(len(n) for n in names)
        for title, group in (("Commands, in the order of the work", [n for n in names if n in WORK_ORDER]),
                             ("Other commands", [n for n in names if n not in WORK_ORDER])):
            rows = [(n, self.commands[n].get_short_help_str(width)) for n in group if not self.commands[n].hidden]
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)


class _Option(click.Option):
    """An option whose ``aliases`` (old spellings, kept for one release) work but are not shown."""

    def __init__(self, param_decls, *, aliases: tuple[str, ...] = (), **kwargs):
        super().__init__([*param_decls, *aliases], **kwargs)
        self.aliases = tuple(aliases)

    def get_help_record(self, ctx: click.Context):
        shown = self.opts
        self.opts = [o for o in shown if o not in self.aliases]
        try:
            return super().get_help_record(ctx)
        finally:
            self.opts = shown


def _config_names(kind: str):
    """Shell completion of config names (``--garment``, ``--target``) from the CONFIG given so far."""

    def complete(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[str]:
        from refit_pipeline.pipeline.yaml_marks import read_yaml

        # while an option waits for its value, click leaves the arguments unparsed in ctx.args
        config = ctx.params.get("config") or next((a for a in ctx.args if a.endswith((".yaml", ".yml"))), "")
        try:  # the config loader's limits: a hostile file must not hang or crash the shell's completion
            data = read_yaml(config)
        except ConfigError:
            return []
        if not isinstance(data, dict):
            return []
        section = data.get("garments" if kind == "garment" else "characters")
        if not isinstance(section, dict):
            return []
        names = list(section)
        if kind == "garment":  # a layer group name selects its members
            names += [g["layer_group"] for g in section.values() if isinstance(g, dict) and g.get("layer_group")]
        return sorted({str(n) for n in names if str(n).startswith(incomplete)})

    return complete


def _garment_filter(help_text: str = "Only this garment or layer group (repeatable).", **kw):
    return click.option("--garment", "garments", multiple=True, metavar="NAME", help=help_text,
                        shell_complete=_config_names("garment"), **kw)


def _target_filter():
    return click.option("--target", "targets", multiple=True, metavar="NAME",
                        help="Only this target character (repeatable).", shell_complete=_config_names("target"))


def _frames_option(help_text: str = "Frames, e.g. '1-10,20,30-40:2' (overrides the config's frames)."):
    return click.option("--frames", metavar="EXPR", help=help_text)


def _output_dir_option(help_text: str = "The refit output folder (overrides the config's output.directory)."):
    # --output is accepted too: on these commands it names a folder (elsewhere -o/--output is a file)
    return click.option("--output-dir", "out_dir", cls=_Option, aliases=("--output",), metavar="DIR",
                        type=click.Path(file_okay=False), help=help_text)


def _json_option(help_text: str):
    # a bare --json writes to stdout
    return click.option("--json", "json_file", metavar="FILE", is_flag=False, flag_value="-", default=None,
                        type=click.Path(dir_okay=False, allow_dash=True), help=help_text)


def _bare_json(arg: str | None, json_file: str | None, name: str) -> tuple[str, str | None]:
    """``(argument, json_file)`` after the old ``plan --json CONFIG`` / ``inspect --json STAGE``.

    A bare ``--json`` was a flag there; as an option that takes a FILE it swallows the
    positional argument after it. The argument is optional in click's eyes so this can
    give it back (the JSON then goes to stdout, as the flag did).
    """
    if arg is None and json_file not in (None, "-"):
        return json_file, "-"
    if arg is None:
        raise click.UsageError(f"Missing argument '{name}'.")
    return arg, json_file


def _workers_option(help_text: str, default: int = 1, **kw):
    return click.option("--workers", "workers", cls=_Option, type=click.IntRange(1, 256), default=default,
                        show_default=True, metavar="N", help=help_text, **kw)


def _progress_option():
    return click.option("--progress", "progress_mode", type=click.Choice(PROGRESS_CHOICES), default="auto",
                        show_default=True,
                        help="Progress display: auto (a bar on a terminal, else plain lines), bar, plain, "
                             "openjd (openjd_progress lines on stdout, for farm adaptors) or none.")


def _write_json(dest: str, data: dict) -> None:
    """``data`` as indented JSON on stdout (``-``) or atomically to the file ``dest``."""
    text = json.dumps(data, indent=2) + "\n"
    if dest == "-":
        click.echo(text, nl=False)
    else:
        from refit_pipeline.files import write_text_atomic

        write_text_atomic(dest, text)


def _version() -> str:
    from refit_pipeline import __version__

    return __version__


@click.group(cls=_Commands, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.option("-v", "--verbose", count=True, help="Debug log output.")
@click.option("-q", "--quiet", is_flag=True, help="Only warnings and errors.")
@click.option("--log-json", is_flag=True, help="Log to stderr as one JSON object per line.")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.version_option(_version(), "--version", prog_name="refit-pipeline", message="%(prog)s %(version)s",
                      help="Print the version and exit.")
@click.pass_context
def cli(ctx: click.Context, verbose: int, quiet: bool, log_json: bool, debug: bool) -> None:
    """Refit garments from one character body to others that share its mesh connectivity.

    \b
    A config names the characters and garments (docs/CONFIG.md); the work goes:
      refit-pipeline inspect sample_assets/garments/tshirt.usdc
      refit-pipeline validate configs/sample.yaml
      refit-pipeline run configs/sample.yaml --workers 2
      refit-pipeline report configs/sample.yaml -o out/sample_report

    `refit-pipeline COMMAND -h` shows a command's options and an example (docs/CLI.md).
    """
    from refit_pipeline.pipeline.logs import setup_logging

    level = logging.WARNING if quiet else (logging.DEBUG if verbose or debug else logging.INFO)
    setup_logging(level, log_json)
    ctx.obj = {"level": level, "log_json": log_json, "debug": debug}


@cli.command(short_help="Refit every garment to every target in every pose of a config.")
@click.argument("config", type=click.Path(dir_okay=False))
@_garment_filter("Only this garment or layer group (repeatable; a member runs its whole group).")
@_target_filter()
@_frames_option()
@_workers_option("Worker processes on this machine (each unit's frames are split between them).")
@click.option("--force", is_flag=True, help="Redo tasks even when the manifest says they are up to date.")
@click.option("--dry-run", is_flag=True, help="Print the tasks and their state; write nothing.")
@_output_dir_option()
@_progress_option()
@_json_option("Write a summary of every task (state, frames, seconds, convergence, fit quality) "
              "to FILE, atomically; '-' for stdout.")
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
def run(ctx, config, garments, targets, frames, workers, force, dry_run, out_dir, progress_mode, json_file, task_ids,
        shard, chunk_size, executor, scheduler, threads) -> int:
    """Refit every garment to every target in every pose, as described by CONFIG.

    Tasks (garment or layer group x target) whose inputs and options are unchanged since
    the last run are skipped; the assembly layers (garments/<garment>.usda, one variant
    per character) are written last.

    \b
    Examples:
      refit-pipeline run configs/sample.yaml --workers 2
      refit-pipeline run configs/sample.yaml --garment tshirt --target child --frames 1-2 --json run.json
      refit-pipeline run configs/sample.yaml --task upper@1-10     # one farm task, as `plan` lists it
    """
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.pipeline.progress import plural
    from refit_pipeline.pipeline.runner import run_plan, run_report, task_status

    if executor == "dask" and not scheduler:
        raise ConfigError("--executor dask needs --scheduler tcp://HOST:PORT")
    if scheduler and executor != "dask":
        raise ConfigError("--scheduler is only used with --executor dask")
    if threads:
        from refit_pipeline.pipeline.threads import limit_threads

        limit_threads(threads)
    if json_file and dry_run:
        raise ConfigError("--json: not with --dry-run (`plan CONFIG --json` lists the work)")
    if json_file == "-" and progress_mode == "openjd":
        raise ConfigError("--json -: stdout carries the openjd progress lines; give --json a FILE")
    started = time.perf_counter()
    cfg = load_config(config)
    plan = make_plan(cfg, garments=list(garments) or None, targets=list(targets) or None, frames=frames,
                     out_dir=out_dir)
    selected = plan.selected
    if task_ids or shard:
        return _run_farm(ctx, plan, task_ids, shard, chunk_size, force=force, dry_run=dry_run, workers=workers,
                         progress_mode=progress_mode, executor=executor, scheduler=scheduler, threads=threads,
                         json_file=json_file, started=started)
    if chunk_size is not None:
        raise ConfigError("--chunk-size is only used with --task or --shard")
    if dry_run:
        from refit_pipeline.pipeline.inputs import check_inputs, task_problem

        status = task_status(plan, force)
        found, _ = check_inputs(plan)  # every named stage, prim and body, once per config key
        problems = 0
        for t in selected:
            state = "up-to-date" if status[t.id] else "run"
            bad = task_problem(found, plan, t)
            note = f"  {bad.key}" if bad else ""
            if bad:
                state = "bad-input"
            problems += state == "bad-input"
            outs = ", ".join(os.path.relpath(p) for p in t.outputs.values())
            click.echo(f"{state:10s} {t.id:30s} {outs}{note}")
        for problem in found.values():
            click.echo(f"error: {problem.line()}", err=True)
        click.echo(f"{sum(not s for s in status.values())} to run, {sum(status.values())} up to date, "
                   f"{problems} with bad inputs; output {plan.out_dir}", err=True)
        return EXIT_INPUT if problems else EXIT_OK
    summary = run_plan(plan, workers=workers, force=force, progress_mode=progress_mode,
                       log_level=ctx.obj["level"], log_json=ctx.obj["log_json"], executor=executor,
                       scheduler=scheduler, threads=threads)
    _echo_failures(summary.failed)
    logging.getLogger("refit_pipeline").info(
        "%d ran, %d up to date, %d failed; %s in %s", len(summary.ran), len(summary.skipped),
        len(summary.failed), plural(len(summary.assemblies), "assembly layer"), plan.out_dir / "garments")
    if json_file:
        _write_json(json_file, run_report(plan, summary, time.perf_counter() - started, summary.exit_code))
    return summary.exit_code


def _echo_failures(failed: dict) -> None:
    """One line per distinct problem, naming the tasks it stops (a wrong prim stops every task of
    its garment: one line, not one per task)."""
    by_message: dict[str, list[str]] = {}
    for tid, failure in failed.items():
        by_message.setdefault(failure.message, []).append(tid)
    for msg, tids in by_message.items():
        shown = ", ".join(tids[:4]) + (f" and {len(tids) - 4} more" if len(tids) > 4 else "")
        click.echo(f"error: task{'s' * (len(tids) > 1)} {shown}: {msg}", err=True)


def _run_farm(ctx, plan, task_ids, shard, chunk_size, *, force, dry_run, workers, progress_mode, executor,
              scheduler, threads, json_file=None, started=0.0) -> int:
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
    _echo_failures(summary.failed)
    logging.getLogger("refit_pipeline").info(
        "%d ran, %d up to date, %d failed; run `assemble` when every task is done", len(summary.ran),
        len(summary.skipped), len(summary.failed))
    if json_file:
        from refit_pipeline.pipeline.runner import run_report

        _write_json(json_file, run_report(plan, summary, time.perf_counter() - started, summary.exit_code))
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


@cli.command("plan", short_help="List the farm tasks of a config with stable ids.")
@click.argument("config", type=click.Path(dir_okay=False), required=False, metavar="CONFIG")
@_garment_filter()
@_target_filter()
@_frames_option()
@click.option("--chunk-size", type=click.IntRange(1), default=None, metavar="N",
              help="Frames per farm task (default 10).")
@_output_dir_option()
@_json_option("Write the task list as JSON to FILE (atomically) instead of the text lines; "
              "a bare --json or '-' prints it on stdout.")
def plan_cmd(config, garments, targets, frames, chunk_size, out_dir, json_file) -> int:
    """List the farm tasks of CONFIG (unit x targets x frame chunk) with stable ids.

    Run one with `run CONFIG --task ID` (or a share with `--shard K/N`), then
    `assemble CONFIG` once all are done.

    \b
    Examples:
      refit-pipeline plan configs/sample.yaml --chunk-size 2
      refit-pipeline plan configs/sample.yaml --json tasks.json
    """
    from refit_pipeline.pipeline import farm
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan

    config, json_file = _bare_json(config, json_file, "CONFIG")
    plan = make_plan(load_config(config), garments=list(garments) or None, targets=list(targets) or None,
                     frames=frames, out_dir=out_dir)
    _refuse_unreadable_inputs(plan)
    size = chunk_size or farm.DEFAULT_CHUNK_SIZE
    rows = _farm_task_rows(plan, farm.farm_tasks(plan, size), False)
    if json_file:
        _write_json(json_file, {"config": str(plan.config.path), "output": str(plan.out_dir), "chunk_size": size,
                                "tasks": rows})
    else:
        for row in rows:
            click.echo(f"{row['state']:10s} {row['id']:24s} frames {row['frames']:12s} targets {','.join(row['targets'])}")
        click.echo(f"{len(rows)} tasks ({sum(r['state'] == 'run' for r in rows)} to run); output {plan.out_dir}",
                   err=True)
    return EXIT_OK


@cli.command("assemble", short_help="Write the assembly layers from finished farm tasks.")
@click.argument("config", type=click.Path(dir_okay=False))
@_frames_option("Frames, as given to the tasks (overrides the config's frames).")
@_output_dir_option()
def assemble_cmd(config, frames, out_dir) -> int:
    """Write the assembly layers of CONFIG from finished tasks (joining frame chunks with value clips).

    Exit code 5 when some tasks are not done yet (their variants are left out).

    \b
    Example:
      refit-pipeline assemble configs/sample.yaml      # after every `run --task` of `plan`
    """
    from refit_pipeline.pipeline import farm
    from refit_pipeline.pipeline.config import load_config
    from refit_pipeline.pipeline.plan import make_plan
    from refit_pipeline.pipeline.progress import plural

    plan = make_plan(load_config(config), frames=frames, out_dir=out_dir)
    summary = farm.assemble(plan)
    for tid, what in summary.missing.items():
        click.echo(f"error: task {tid} not done: {what}", err=True)
    logging.getLogger("refit_pipeline").info("%s in %s (%d targets joined from frame chunks)",
                                            plural(len(summary.assemblies), "assembly layer"),
                                            plan.out_dir / "garments", len(summary.chunked))
    return EXIT_INCOMPLETE if summary.missing else EXIT_OK


@cli.command("export-job", short_help="Write a farm job template (Open Job Description) for a config.")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["openjd"]), default="openjd", show_default=True,
              help="Job template format: openjd (Open Job Description, AWS Deadline Cloud).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), metavar="FILE",
              help="The job template to write (.yaml or .json).")
@click.option("--chunk-size", type=click.IntRange(1), default=None, metavar="N", help="Frames per task (default 10).")
@click.option("--threads", type=click.IntRange(1, 1024), default=None, metavar="N",
              help="Threads per task (passed to every `run`).")
@click.option("--command", "command", default="refit-pipeline", show_default=True,
              help="How the farm host starts the CLI.")
def export_job(config, fmt, output, chunk_size, threads, command) -> int:
    """Write a farm job template for CONFIG (Open Job Description, for AWS Deadline Cloud).

    \b
    Example:
      refit-pipeline export-job configs/sample.yaml -o job.yaml --threads 2
      openjd run job.yaml -p Config=configs/sample.yaml -p Output=out/sample   # try it locally
    """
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


@cli.command("report", short_help="Render every refit of a config into an offline HTML page.")
@click.argument("config", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "report_dir", required=True, type=click.Path(file_okay=False), metavar="DIR",
              help="Report folder to write (index.html, report.json, img/, 3d/, .refit-report): new, empty, or a "
                   "report this tool wrote (replaced). Any other folder, or one holding the config, an input "
                   "stage or the refit outputs, is refused (exit 2).")
@_garment_filter()
@_target_filter()
@_frames_option()
@click.option("--output-dir", "refits_dir", cls=_Option, aliases=("--refits",), metavar="DIR",
              type=click.Path(file_okay=False),
              help="The refit output folder to read (overrides the config's output.directory).")
@click.option("--heat", type=click.Choice(["gap", "distortion"]), default="distortion", show_default=True,
              help="Heat map on the grid tiles: change of the distance to the body, or edge distortion.")
@click.option("--worst", type=click.IntRange(0), default=6, show_default=True, metavar="N",
              help="Worst refits shown large at the top.")
@click.option("--tile-width", type=click.IntRange(32, 2000), default=140, show_default=True, metavar="PX",
              help="Pixels per view on the grid tiles (height is twice that).")
@_workers_option("Processes rendering side by side (same bytes as one).")
def report_cmd(config, report_dir, garments, targets, frames, refits_dir, heat, worst, tile_width, workers) -> int:
    """Render every refit of CONFIG's outputs and write an offline HTML report.

    Per garment: a grid of targets x frames (source fit, refit and heat map side by side,
    metric badges against the garment's quality gates, a 3D view, links to the USD files),
    worst targets first, and the worst refits overall at the top.

    \b
    Example:
      refit-pipeline report configs/sample.yaml -o out/sample_report --workers 2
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


@cli.command(short_help="One-off refit of one garment from one body to another, no config.")
# -prim names because elsewhere --target/--garment filter config names; --source/--target/--garment
# stay accepted here as hidden aliases, so scripts written against them keep working
@click.option("--source-prim", "source", cls=_Option, aliases=("--source",), required=True,
              metavar="STAGE.usd:/Prim", help="Source character body (the body the garment was modelled on).")
@click.option("--target-prim", "target", cls=_Option, aliases=("--target",), required=True,
              metavar="STAGE.usd:/Prim", help="Target character body.")
@click.option("--garment-prim", "garment", cls=_Option, aliases=("--garment",), required=True,
              metavar="STAGE.usd:/Prim", help="Garment mesh (or a prim above its meshes).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), metavar="FILE",
              help="Output layer to write (.usd/.usda/.usdc).")
@_frames_option("Frames to refit (default: every frame the garment has).")
@click.option("--tightness", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Tightness weight for every vertex (default: primvars:refit:tightness where present, else 1).")
@click.option("--tightness-primvar", default=None, metavar="NAME",
              help="Per-vertex tightness primvar (default 'refit:tightness' unless --tightness is given).")
@click.option("--seams/--no-seams", default=True, show_default=True, help="Use the 'st' UV panels as seams where present.")
@click.option("--mode", type=click.Choice(["full", "warp", "relax"]), default="full", show_default=True,
              help="full: the method; relax: relaxation without seam and cluster terms; warp: the initial warp only.")
@click.option("--units", "units_policy", type=click.Choice(["convert", "error"]), default="convert", show_default=True,
              help="Convert bodies to the garment's metersPerUnit/upAxis, or refuse when they differ.")
@_progress_option()
@click.option("--resolve-intersections/--no-resolve-intersections", default=None,
              help="Intersection post-pass (default: as a config's solver.resolve_intersections default).")
@click.option("--skinning", type=click.Choice(["none", "transfer"]), default="none", show_default=True,
              help="transfer: bind the refit to TARGET's UsdSkel skeleton (as output.skinning in a config).")
@click.option("--binding", type=click.Choice(["per_pose", "first_pose"]), default="per_pose", show_default=True,
              help="first_pose: bind every frame where the garment's first frame binds (an animation does not "
                   "pop; as solver.binding in a config).")
@_json_option("Write a summary (frames, seconds, convergence, fit quality) to FILE, atomically; '-' for stdout.")
def refit(source, target, garment, output, frames, tightness, tightness_primvar, seams, mode, units_policy,
          progress_mode, resolve_intersections, skinning, binding, json_file) -> int:
    """One-off refit of GARMENT from SOURCE to TARGET, no config needed.

    OUTPUT references the garment asset at its own prim path and carries the refit
    points (one time sample per frame) over it, with each frame's convergence record
    in the mesh prims' customData (refit:convergence); the last log line sums it up.
    With --skinning transfer and a UsdSkel-skinned TARGET, the garment is bound to
    TARGET's skeleton instead (rest shape in points, per-pose refits in refit:posedPoints).

    \b
    Example:
      refit-pipeline refit --source-prim sample_assets/characters/adult_female_baked.usdc:/Character/Body \\
          --target-prim sample_assets/characters/child_baked.usdc:/Character/Body \\
          --garment-prim sample_assets/garments/tshirt.usdc:/Garment/Tshirt -o tshirt_child.usda --frames 1
    """
    from refit_pipeline.pipeline.execute import parse_stage_prim, refit_one
    from refit_pipeline.pipeline.solver_defaults import SOLVER_DEFAULTS
    from refit_pipeline.pipeline.frame_ranges import parse_frames
    from refit_pipeline.pipeline.progress import Progress, frames_text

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
        info = refit_one(garment=parse_stage_prim(garment, "--garment-prim"),
                         source=parse_stage_prim(source, "--source-prim"),
                         target=parse_stage_prim(target, "--target-prim"), out=output, frames=frame_sel,
                         tightness=tightness if tightness is not None else 1.0, tightness_primvar=primvar,
                         seams="auto" if seams else False,
                         solver={**SOLVER_DEFAULTS, "mode": mode, "binding": binding,
                                 **({} if resolve_intersections is None else
                                    {"resolve_intersections": resolve_intersections}),
                                 **({"skinning": {"mode": "transfer"}} if skinning == "transfer" else {})},
                         units_policy=units_policy, progress=lambda delta: progress.advance("refit", delta))
        progress.finish("refit", "")
    finally:
        progress.close()
    conv = info["convergence"]
    logging.getLogger("refit_pipeline").info(
        "wrote %s (%s; converged %d/%d, worst residual %.3gx tolerance%s, %d refused rebindings)",
        info["output"], frames_text(info["frames"]), conv["frames"] - len(conv["not_converged"]), conv["frames"],
        conv["worst_residual_ratio"], f" at frame {conv['worst_frame']}" if conv["worst_frame"] else "",
        conv["refused_rebindings"])
    if json_file:
        _write_json(json_file, {"version": 1, "output": info["output"], "state": "ran", "frames": info["frames"],
                                "seconds": round(info["seconds"], 3), "convergence": conv,
                                "quality": info["quality"]})
    return EXIT_OK


@cli.command(short_help="Show a stage's meshes, connectivity, time samples and variants.")
@click.argument("stage", type=click.Path(dir_okay=False), required=False, metavar="STAGE")
@_json_option("Write the facts as JSON to FILE (atomically) instead of the text; a bare --json or '-' "
              "prints it on stdout.")
def inspect(stage, json_file) -> int:
    """Meshes, point counts, connectivity fingerprints, time samples and skel bindings of STAGE.

    \b
    Examples:
      refit-pipeline inspect sample_assets/characters/child.usdc
      refit-pipeline inspect out/sample/garments/tshirt.usda     # the 'fit' variants of a run
    """
    from refit_pipeline.usd.inspect import format_inspect, inspect_stage

    stage, json_file = _bare_json(stage, json_file, "STAGE")
    info = inspect_stage(stage)
    if json_file:
        _write_json(json_file, info)
    else:
        click.echo(format_inspect(info))
    return EXIT_OK


@cli.command(short_help="Check a config's assets and outputs, or one USD stage (CI).")
@click.argument("path", metavar="CONFIG_OR_STAGE", type=click.Path(exists=True, dir_okay=False))
@click.option("--outputs/--no-outputs", default=None,
              help="Also check the refit outputs (default: when the output directory exists).")
@_output_dir_option()
@_frames_option("Frames to check, e.g. '1-10,20' (overrides the config's frames).")
@click.option("--role", type=click.Choice(["stage", "garment", "body"]), default="stage", show_default=True,
              help="For a STAGE: check every Mesh, a garment, or a body (stricter).")
@click.option("--prim", metavar="PATH", help="For a STAGE with --role garment/body: the prim to check.")
@click.option("--junit", "junit_file", type=click.Path(dir_okay=False), metavar="FILE",
              help="Write a JUnit XML report to FILE.")
@_json_option("Write a JSON report to FILE; '-' prints it on stdout (the summary then goes to stderr).")
@click.option("--strict", is_flag=True, help="Warnings fail too.")
@_workers_option("Assets validated in parallel (one worker process each).", default=min(2, os.cpu_count() or 1),
                 aliases=("--jobs",))
@click.option("--timeout", type=click.FloatRange(min=1), default=600, show_default=True, metavar="SECONDS",
              help="Seconds one asset may take before it is reported as a failure.")
@click.option("--waive", multiple=True, metavar="CHECK=REASON",
              help="Report this check's failures and warnings on inputs as waived, with the reason (repeatable; "
                   "adds to the config's validate.waive). Outputs stay strict.")
def validate(path, outputs, out_dir, frames, role, prim, junit_file, json_file, strict, workers, timeout,
             waive) -> int:
    """Check a config's assets and refit outputs, or one USD stage (docs/VALIDATE.md).

    Exit code 1 when a check fails (with --strict also on warnings).

    \b
    Examples:
      refit-pipeline validate configs/sample.yaml --junit validate.xml
      refit-pipeline validate sample_assets/characters/child.usdc --role body --prim /Character/Body
    """
    from refit_pipeline.validate.cli import validate_command

    return validate_command(path, outputs=outputs, out_dir=out_dir, frames=frames, role=role, prim=prim,
                            junit_file=junit_file, json_file=json_file, strict=strict, jobs=workers,
                            timeout=timeout, waive=waive)


@cli.command(short_help="Print the config's JSON Schema (editor completion of the YAML).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), metavar="FILE",
              help="Write the schema to FILE (atomically) instead of stdout.")
def schema(output) -> int:
    """Print the config's JSON Schema (for editor completion of the YAML).

    \b
    Example:
      refit-pipeline schema -o refit-config.schema.json
    """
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
            raise InputError(t.error.message)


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
    except RefitError as exc:  # bad config or input, or e.g. ExecutorError: the dask scheduler does not answer
        if debug:
            traceback.print_exc()
        code = exit_code_of(exc)
        prefix = {EXIT_USAGE: "config error", EXIT_INPUT: "input error"}.get(code, "error")
        # a config error may list several problems, one per line; anything else is one line
        lines = (str(exc).strip() or type(exc).__name__).splitlines() if code == EXIT_USAGE else [one_line(exc)]
        for line in lines:
            click.echo(f"{prefix}: {line}", err=True)
        return code
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence
        if debug:
            traceback.print_exc()
        click.echo(f"internal error: {type(exc).__name__}: {one_line(exc)} (run with --debug for details)", err=True)
        return EXIT_INTERNAL
    return rv if isinstance(rv, int) else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
