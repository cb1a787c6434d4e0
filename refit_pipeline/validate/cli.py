"""The body of ``refit-pipeline validate`` (kept here so cli.py gets one small command)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import click

from refit_pipeline.errors import ConfigError

CONFIG_SUFFIXES = {".yaml", ".yml"}
STAGE_SUFFIXES = {".usd", ".usda", ".usdc", ".usdz"}


def validate_command(path: str, *, outputs: bool | None, out_dir: str | None, frames: str | None, role: str,
                     prim: str | None, junit_file: str | None, json_file: str | None, strict: bool, jobs: int,
                     timeout: float, waive: tuple[str, ...] = ()) -> int:
    """Validate, print the summary on stdout, write the reports; returns the exit code (0 or 1).

    ``json_file`` ``"-"`` prints the JSON report on stdout and the summary on stderr.

    Raises
    ------
    ConfigError
        Bad options or a config that does not load (exit code 2).
    """
    from refit_pipeline.pipeline.frame_ranges import parse_frames
    from refit_pipeline.validate.runner import validate_config, validate_stage

    waivers = {}
    for item in waive:
        check, sep, reason = item.partition("=")
        if not sep or not check.strip() or not reason.strip():
            raise ConfigError(f"--waive: expected CHECK=REASON (e.g. usdValidation:StageMetadataChecker=\"no "
                              f"defaultPrim in studio stages\"), got {item!r}")
        waivers[check.strip()] = reason.strip()
    suffix = Path(path).suffix.lower()
    if suffix in CONFIG_SUFFIXES:
        if prim or role != "stage":
            raise ConfigError("--role/--prim: only for a STAGE, not a config")
        report = validate_config(path, outputs=outputs, out_dir=out_dir, frames=frames, jobs=jobs,
                                 timeout=timeout, strict=strict, waive=waivers)
    elif suffix in STAGE_SUFFIXES:
        if outputs or out_dir:
            raise ConfigError("--outputs/--output-dir: only for a config")
        if prim is not None and not prim.startswith("/"):
            raise ConfigError(f"--prim: {prim!r} is not an absolute prim path")
        try:
            frame_sel = parse_frames(frames) if frames is not None else None
        except ConfigError as exc:
            raise ConfigError(f"--{exc}") from None
        report = validate_stage(path, frames=frame_sel, role=role, prim=prim, jobs=jobs, timeout=timeout,
                                strict=strict, waive=waivers)
    else:
        raise ConfigError(f"{path}: expected a config (.yaml/.yml) or a USD stage "
                          f"({', '.join(sorted(STAGE_SUFFIXES))})")
    # `--json -` puts the JSON report on stdout: the summary goes to stderr then
    click.echo(report.summary(), err=json_file == "-")
    if junit_file:
        report.write_junit(junit_file)
    if json_file == "-":
        click.echo(json.dumps(report.to_json(), indent=2))
    elif json_file:
        report.write_json(json_file)
    logging.getLogger("refit_pipeline").debug("validate: %s", report.counts())
    return report.exit_code
