"""Farm job templates: ``export-job CONFIG --format openjd -o job.yaml``.

An Open Job Description (``jobtemplate-2023-09``) template, as AWS Deadline Cloud and
``openjd run`` execute it:

- one step per refit unit (a garment or a layer group, with all its targets), whose
  ``Frame`` task parameter is a ``CHUNK[INT]`` over the unit's frames (the
  ``TASK_CHUNKING`` extension): each task is ``run CONFIG --task UNIT@<chunk>``;
- a final ``Assemble`` step that depends on every refit step: ``assemble CONFIG``.

Paths are job parameters (``Config``, ``Output``) so a farm can path-map them; they get
defaults only when they lie under the template's directory (an OpenJD rule).
"""

from __future__ import annotations

import json
import logging
import os
import re
import shlex
from pathlib import Path
from typing import Any

from refit_pipeline.errors import ConfigError
from refit_pipeline.files import write_text_atomic
from refit_pipeline.pipeline.plan import Plan
from refit_pipeline.text import one_line

SPEC_VERSION = "jobtemplate-2023-09"


def _step_name(unit: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", f"Refit_{unit}")[:64]


def openjd_template(plan: Plan, tasks, *, chunk_size: int, threads: int | None = None,
                    command: str = "refit-pipeline", template_dir: str | os.PathLike = ".") -> dict[str, Any]:
    """The job template as a dict (validated with ``openjd.model`` when it is installed).

    Parameters
    ----------
    tasks : the plan's farm tasks (:func:`refit_pipeline.pipeline.farm.farm_tasks`); their
        units and frames define the steps.
    chunk_size : frames per task (``chunks.defaultTaskCount``).
    command : how a farm host starts the CLI, e.g. ``refit-pipeline`` or
        ``/opt/venv/bin/python -m refit_pipeline``.
    template_dir : where the template will be written; OpenJD joins the default paths of
        PATH parameters to it, so they are written relative to it.

    Raises
    ------
    ConfigError
        A unit with non-integer time codes (a farm frame parameter holds integers).
    """
    argv = shlex.split(command)
    if not argv:
        raise ConfigError("--command: empty")
    exe, pre = argv[0], argv[1:]
    common = ["--output-dir", "{{Param.Output}}", "--progress", "openjd"]
    if threads:
        common += ["--threads", str(threads)]
    units: dict[str, list] = {}
    for ft in tasks:
        units.setdefault(ft.unit, []).append(ft)
    steps = [_refit_step(unit, [t for ft in fts for t in ft.times], [*argv, "run"], common, chunk_size)
             for unit, fts in units.items()]
    steps.append({
        "name": "Assemble",
        "dependencies": [{"dependsOn": s["name"]} for s in steps],
        "script": {"actions": {"onRun": {
            "command": exe, "args": [*pre, "assemble", "{{Param.Config}}", "--output-dir", "{{Param.Output}}"]}}},
    })
    if plan.frames is not None:  # the tasks' key includes the frame selection: keep it
        expr = ",".join(str(f) for f in plan.frames)
        for s in steps:
            args = s["script"]["actions"]["onRun"]["args"]
            args[len(pre) + 2:len(pre) + 2] = ["--frames", expr]
    template = {
        "specificationVersion": SPEC_VERSION,
        "extensions": ["TASK_CHUNKING"],
        "name": f"Garment refit {plan.config.path.stem}",
        "parameterDefinitions": [
            _path_param("Config", "FILE", "IN", plan.config.path, template_dir, "refit_pipeline config (YAML)"),
            _path_param("Output", "DIRECTORY", "OUT", plan.out_dir, template_dir, "output directory"),
        ],
        "steps": steps,
    }
    validate_openjd(template)
    return template


def _refit_step(unit: str, times: list, run: list[str], common: list[str], chunk_size: int) -> dict[str, Any]:
    """The step refitting ``unit`` at ``times``: one task for a static garment (``[None]``),
    else a chunked integer Frame parameter. ``run`` is the command line up to ``run``."""
    step: dict[str, Any] = {"name": _step_name(unit)}
    if times == [None]:
        task_arg = f"{unit}@static"
    else:
        if not all(float(t).is_integer() for t in times):
            raise ConfigError(f"export-job: unit {unit!r} has non-integer time codes; a farm frame "
                              "parameter holds integers (select integer frames with `frames`)")
        from refit_pipeline.pipeline.frame_ranges import format_frames

        step["parameterSpace"] = {"taskParameterDefinitions": [{
            "name": "Frame", "type": "CHUNK[INT]", "range": format_frames(times),
            "chunks": {"defaultTaskCount": chunk_size, "rangeConstraint": "NONCONTIGUOUS"}}]}
        task_arg = f"{unit}@{{{{Task.Param.Frame}}}}"
    step["script"] = {"actions": {"onRun": {
        "command": run[0], "args": [*run[1:], "{{Param.Config}}", "--task", task_arg, *common]}}}
    return step


def _path_param(name: str, kind: str, flow: str, path: Path, template_dir, description: str) -> dict[str, Any]:
    """A PATH job parameter; its default only when ``path`` lies under the template's directory
    (OpenJD joins defaults to that directory and refuses ``..``); else it must be passed (``-p``)."""
    param: dict[str, Any] = {"name": name, "type": "PATH", "objectType": kind, "dataFlow": flow,
                             "description": description}
    rel = Path(os.path.relpath(Path(path).resolve(), Path(template_dir).resolve())).as_posix()
    if rel != ".." and not rel.startswith("../"):
        param["default"] = rel
    return param


def validate_openjd(template: dict[str, Any]) -> bool:
    """Check the template with ``openjd.model``; when it is not installed, say so (one warning:
    the farm extra, ``pip install ".[farm]"``, brings it and ``openjd check``) and return False.

    Raises
    ------
    ConfigError
        The template does not validate (a bug, or a config that cannot be expressed).
    """
    try:
        from openjd.model import DecodeValidationError, decode_job_template
    except ImportError:
        logging.getLogger(__name__).warning(
            "export-job: openjd-model is not installed, so the template is written unvalidated; "
            "pip install \".[farm]\" (or: pip install openjd-model openjd-cli) to validate it here and to "
            "`openjd check` / `openjd run` it")
        return False
    try:
        decode_job_template(template=template, supported_extensions=["TASK_CHUNKING"])
    except DecodeValidationError as exc:
        raise ConfigError("export-job: invalid Open Job Description template: "
                          + one_line(exc)) from None
    return True


def write_template(template: dict[str, Any], path: str | os.PathLike) -> None:
    """Atomically write the template as YAML (or JSON for a ``.json`` path)."""
    import yaml

    path = Path(path)
    text = (json.dumps(template, indent=2) + "\n" if path.suffix == ".json"
            else yaml.safe_dump(template, sort_keys=False, width=120))
    write_text_atomic(path, text)
