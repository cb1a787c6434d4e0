"""Input checks before any work: every named stage and prim opens, every target body has its
source body's connectivity. One problem per config key, each a line naming the config
position, the file, and what to fix (``run --dry-run``).
"""

from __future__ import annotations

from dataclasses import dataclass

from refit_pipeline.errors import ConnectivityMismatchError, InputError

__all__ = ["BodyFacts", "InputProblem", "check_inputs"]


@dataclass(frozen=True)
class BodyFacts:
    """What the connectivity check compares, read once per character."""

    stage: str
    prim: str
    vertices: int
    faces: int
    fingerprint: str

    def describe(self) -> str:
        return f"{self.stage}:{self.prim} ({self.vertices} vertices, {self.faces} faces)"


@dataclass(frozen=True)
class InputProblem:
    """One input problem at one config key."""

    where: str    # "file:line:col: key.path"
    key: str      # "key.path", the config key at fault
    message: str
    error: type = InputError  # what a task stopped by it fails with

    def line(self) -> str:
        return f"{self.where}: {self.message}"

    def exception(self) -> InputError:
        return self.error(self.line())


def body_facts(ref) -> BodyFacts:
    """Open a character's stage (pre-flight first: a crashing file is an error here, not a
    crash) and read its body's connectivity.

    Raises
    ------
    InputError
    """
    from refit_pipeline.pipeline import preflight
    from refit_pipeline.usd.garment import default_prim
    from refit_pipeline.usd.mesh import read_topology
    from refit_pipeline.usd.skel import resolve_body_prim
    from refit_pipeline.usd.stage import get_prim, open_stage

    preflight.layer_files(ref.stage)
    stage = open_stage(ref.stage)
    prim = resolve_body_prim(get_prim(stage, ref.prim) if ref.prim else default_prim(stage))
    topo = read_topology(prim)
    return BodyFacts(ref.stage, str(prim.GetPath()), topo.num_points, len(topo.counts), topo.fingerprint)


def _garment_prims(job) -> None:
    """Raise :class:`InputError` unless a garment's stage opens and its prims name meshes."""
    from refit_pipeline.pipeline import preflight
    from refit_pipeline.usd.garment import garment_mesh_prims
    from refit_pipeline.usd.stage import open_stage

    preflight.layer_files(job.stage)
    garment_mesh_prims(open_stage(job.stage), list(job.prims) if job.prims else None)


def _problem(cfg, loc: tuple, message: str, error: type = InputError) -> InputProblem:
    from refit_pipeline.pipeline.yaml_marks import dotted

    return InputProblem(cfg.where(loc), dotted(loc), message, error)


def check_inputs(plan) -> tuple[dict[tuple, InputProblem], dict[str, BodyFacts]]:
    """Every selected garment's stage and prims, every character its tasks use, and each
    target's connectivity against its source, once each.

    Returns
    -------
    problems : {("garment", name) | ("character", name) | ("connectivity", source, target): InputProblem}
    bodies : {character: BodyFacts} of the bodies that opened
    """
    cfg = plan.config
    problems: dict[tuple, InputProblem] = {}
    bodies: dict[str, BodyFacts] = {}
    tasks = plan.selected
    for name in sorted({g for t in tasks for g in t.garments}):
        try:
            _garment_prims(plan.garments[name])
        except InputError as exc:
            key = "prim" if cfg.model.garments[name].prim is not None else "stage"
            problems[("garment", name)] = _problem(cfg, ("garments", name, key), str(exc))
    for name in sorted({t.target for t in tasks} | {plan.sources[t.unit] for t in tasks}):
        try:
            bodies[name] = body_facts(plan.bodies[name])
        except InputError as exc:
            key = "prim" if cfg.model.characters[name].prim is not None else "stage"
            problems[("character", name)] = _problem(cfg, ("characters", name, key), str(exc))
    for source, target in sorted({(plan.sources[t.unit], t.target) for t in tasks}):
        s, t = bodies.get(source), bodies.get(target)
        if s is None or t is None or s.fingerprint == t.fingerprint:
            continue
        same_counts = (s.vertices, s.faces) == (t.vertices, t.faces)
        problems[("connectivity", source, target)] = _problem(
            cfg, ("characters", target),
            f"body {t.describe()} does not share connectivity with the source {source!r}, {s.describe()}"
            + (": the counts match but the faces connect other vertices" if same_counts else "")
            + "; a target must be the source body's mesh in another shape (same vertices, same faces)",
            ConnectivityMismatchError)
    return problems, bodies


def task_problem(problems: dict[tuple, InputProblem], plan, task) -> InputProblem | None:
    """The first input problem a task runs into (its garments, its source, its target, their pair)."""
    source = plan.sources[task.unit]
    keys = [("garment", g) for g in task.garments] + [("character", source), ("character", task.target),
                                                       ("connectivity", source, task.target)]
    return next((problems[k] for k in keys if k in problems), None)
