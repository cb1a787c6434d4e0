"""The bad-input corpus: every case authors one broken project into a folder with pxr.

A *project* is the smallest thing a farm job gets: two synthetic characters (``base``
and ``wide``, same connectivity), one garment (``shirt``) modelled on ``base`` and a
config refitting it to ``wide`` only, so a single bad input fails the only task and a
correct run has nothing to leave behind. Each :class:`Case` breaks one thing and says
what the CLI must answer: the exit code (docs/CLI.md) and a regex that the single
error line must match. The regex names the culprit (file, prim path or config key).

Placeholders in ``argv``, ``message`` and ``culprit``: ``{root}`` is the project folder,
``{cfg}`` the config file; both are regex-escaped in ``message``.
"""

from __future__ import annotations

import os
import re
import resource
import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from synthetic_stages import cube_sphere, write_baked_character, write_garment, write_skel_character

from refit_pipeline.errors import (
    EXIT_INCOMPLETE,
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_USAGE,
    EXIT_VALIDATION,
)

CONFIG = """\
version: 1
characters:
  base: {{stage: characters/base.usdc, prim: /Character/Body}}
  wide: {{stage: characters/wide.usdc, prim: /Character/Body}}
garments:
  shirt:
    stage: garments/shirt.usdc
    prim: /Garment/Shirt
    source: base
    targets: [wide]
{extra}solver: {{max_iterations: 5}}
output: {{directory: out}}
"""

BODY = "/Character/Body"
SHIRT = "/Garment/Shirt"


@dataclass
class Project:
    """A project folder under test; ``argv`` is what the case runs (after ``-q``)."""

    root: Path
    config: Path
    argv: list[str] = field(default_factory=list)
    preexec: Callable[[], None] | None = None  # run in the child before exec (rlimits, uid)
    stream: str = "stderr"  # where the one error line is: "stderr" (run/refit) or "stdout" (validate)

    @property
    def out(self) -> Path:
        return self.root / "out"

    def path(self, rel: str) -> Path:
        return self.root / rel


@dataclass(frozen=True)
class Case:
    """One bad input and the CLI's documented answer to it."""

    id: str
    category: str
    build: Callable[[Project], None]
    exit_code: int
    message: str  # regex (with {root} / {cfg}) the single error line must match
    culprit: str  # plain text (with {root} / {cfg}) the line must contain: file, prim or key

    def expand(self, project: Project) -> tuple[re.Pattern, str]:
        subs = {"root": str(project.root), "cfg": str(project.config)}
        regex = self.message.format(**{k: re.escape(v) for k, v in subs.items()})
        return re.compile(regex), self.culprit.format(**subs)


# -- building blocks ----------------------------------------------------------------------------

def make_project(root: Path, *, extra_config: str = "") -> Project:
    """The good project every case starts from (runs cleanly: exit 0)."""
    (root / "characters").mkdir(parents=True, exist_ok=True)
    (root / "garments").mkdir(exist_ok=True)
    write_baked_character(root / "characters/base.usdc")
    write_baked_character(root / "characters/wide.usdc", (1.2, 1.0, 1.1))
    write_garment(root / "garments/shirt.usdc", name="Shirt")
    config = root / "config.yaml"
    config.write_text(CONFIG.format(extra=extra_config), encoding="utf-8")
    return Project(root, config, ["run", str(config), "--progress", "none"])


def edit_config(project: Project, old: str, new: str) -> None:
    text = project.config.read_text(encoding="utf-8")
    assert old in text, old
    project.config.write_text(text.replace(old, new, 1), encoding="utf-8")


def set_points(path: Path, prim: str, fn: Callable[[np.ndarray], np.ndarray], frames=None) -> None:
    """Rewrite the points of ``prim`` at every time sample (or ``frames``) with ``fn(points)``."""
    layer = Sdf.Layer.FindOrOpen(str(path))
    attr = f"{prim}.points"
    for t in (frames or layer.ListTimeSamplesForPath(attr)):
        pts = np.asarray(layer.QueryTimeSample(attr, t), dtype=np.float64)
        with np.errstate(over="ignore"):  # float32 overflow to inf is what some cases want
            new = fn(pts).astype(np.float32)
        layer.SetTimeSample(attr, float(t), Vt.Vec3fArray.FromNumpy(new))
    layer.Save()


def set_array(path: Path, prim: str, name: str, values, value_type=Sdf.ValueTypeNames.IntArray) -> None:
    """Set an attribute's default value (e.g. faceVertexIndices) with Sdf."""
    layer = Sdf.Layer.FindOrOpen(str(path))
    spec = layer.GetAttributeAtPath(f"{prim}.{name}")
    if spec is None:
        spec = Sdf.AttributeSpec(layer.GetPrimAtPath(prim), name, value_type)
    spec.default = values
    layer.Save()


def poke(index: int, value: float) -> Callable[[np.ndarray], np.ndarray]:
    def fn(p: np.ndarray) -> np.ndarray:
        p = p.copy()
        p[index, 1] = value
        return p
    return fn


# -- skinned output (output.skinning: transfer) ----------------------------------------------------

def _skinned_target(p: Project) -> Path:
    """The target ``wide`` as a UsdSkel-skinned character and skinning switched on."""
    path = p.path("characters/wide.usdc")
    path.unlink()
    write_skel_character(path, (1.2, 1.0, 1.1))
    edit_config(p, "output: {directory: out}", "output: {directory: out, skinning: transfer}")
    return path


def _n_points(path: Path) -> int:
    layer = Sdf.Layer.FindOrOpen(str(path))
    return len(layer.GetAttributeAtPath(f"{BODY}.points").default)


def skin_no_bind_transforms(p: Project) -> None:
    path = _skinned_target(p)
    layer = Sdf.Layer.FindOrOpen(str(path))
    spec = layer.GetPrimAtPath("/Character/Skeleton")
    spec.RemoveProperty(spec.properties["bindTransforms"])
    layer.Save()


def skin_joint_index_out_of_range(p: Project) -> None:
    path = _skinned_target(p)
    n = _n_points(path)
    set_array(path, BODY, "primvars:skel:jointIndices", Vt.IntArray([0] * (n - 1) + [3]))


def skin_nan_weight(p: Project) -> None:
    path = _skinned_target(p)
    n = _n_points(path)
    set_array(path, BODY, "primvars:skel:jointWeights", Vt.FloatArray([1.0] * (n - 1) + [float("nan")]),
              Sdf.ValueTypeNames.FloatArray)


def skin_negative_weight(p: Project) -> None:
    path = _skinned_target(p)
    n = _n_points(path)
    set_array(path, BODY, "primvars:skel:jointWeights", Vt.FloatArray([1.0] * 7 + [-0.5] + [1.0] * (n - 8)),
              Sdf.ValueTypeNames.FloatArray)


def skin_garment_far_from_body(p: Project) -> None:
    _skinned_target(p)
    # the shirt stands 40 cm off its source body: the refit keeps that gap, so no garment
    # vertex is within the match radius (5 % of the body's diagonal) of the target
    set_points(p.path("garments/shirt.usdc"), SHIRT, lambda q: q * np.array([1.0, 1.0, 1.0]) + np.array([0, 0, 40.0]))


# -- config cases ---------------------------------------------------------------------------------

def yaml_unclosed_bracket(p: Project) -> None:
    edit_config(p, "prim: /Garment/Shirt", "prim: [/Garment/Shirt")


def yaml_tab_indent(p: Project) -> None:
    edit_config(p, "    source: base", "\tsource: base")


def config_is_a_list(p: Project) -> None:
    p.config.write_text("- characters\n- garments\n")


def config_empty(p: Project) -> None:
    p.config.write_text("# nothing here\n")


def config_missing(p: Project) -> None:
    p.config.unlink()


def config_not_utf8(p: Project) -> None:
    p.config.write_bytes(p.config.read_bytes().replace(b"source: base", b"source: b\xe9se"))


def config_control_character(p: Project) -> None:
    edit_config(p, "source: base", "source: base\x1f")


def unknown_top_level_key(p: Project) -> None:
    edit_config(p, "solver:", "solvr: {mode: warp}\nsolver:")


def misspelled_garment_key(p: Project) -> None:
    edit_config(p, "    source: base", "    source: base\n    tightnes: 2.0")


def mistyped_max_iterations(p: Project) -> None:
    edit_config(p, "max_iterations: 5", "max_iterations: ten")


def tolerance_out_of_range(p: Project) -> None:
    edit_config(p, "max_iterations: 5", "max_iterations: 5, tolerance: 2")


def unsupported_version(p: Project) -> None:
    edit_config(p, "version: 1", "version: 2")


def missing_garment_source(p: Project) -> None:
    edit_config(p, "    source: base\n", "")


def duplicate_character(p: Project) -> None:
    edit_config(p, "  wide: {", "  base: {stage: characters/wide.usdc}\n  wide: {")


def unknown_target_character(p: Project) -> None:
    edit_config(p, "targets: [wide]", "targets: [wide, giant]")


def character_name_not_identifier(p: Project) -> None:
    edit_config(p, "  wide: {", "  wide-2: {stage: characters/wide.usdc}\n  wide: {")


def character_stage_missing(p: Project) -> None:
    p.path("characters/wide.usdc").unlink()


def garment_stage_missing(p: Project) -> None:
    edit_config(p, "stage: garments/shirt.usdc", "stage: garments/shrit.usdc")


def bad_frames_in_config(p: Project) -> None:
    edit_config(p, "solver:", "frames: 1-x\nsolver:")


def bad_frames_option(p: Project) -> None:
    p.argv += ["--frames", "3-1"]


def unknown_target_option(p: Project) -> None:
    p.argv += ["--target", "giant"]


# -- input assets ---------------------------------------------------------------------------------

def body_prim_missing(p: Project) -> None:
    edit_config(p, "characters/wide.usdc, prim: /Character/Body", "characters/wide.usdc, prim: /Character/Bod")


def garment_prim_missing(p: Project) -> None:
    edit_config(p, "prim: /Garment/Shirt", "prim: /Garment/Shrit")


def body_prim_is_a_cube(p: Project) -> None:
    stage = Usd.Stage.Open(str(p.path("characters/wide.usdc")))
    UsdGeom.Cube.Define(stage, "/Character/Box")
    stage.GetRootLayer().Save()
    edit_config(p, "characters/wide.usdc, prim: /Character/Body", "characters/wide.usdc, prim: /Character/Box")


def garment_prim_is_a_scope(p: Project) -> None:
    stage = Usd.Stage.Open(str(p.path("garments/shirt.usdc")))
    UsdGeom.Scope.Define(stage, "/Garment/Looks")
    stage.GetRootLayer().Save()
    edit_config(p, "prim: /Garment/Shirt", "prim: /Garment/Looks")


def body_several_meshes(p: Project) -> None:
    stage = Usd.Stage.Open(str(p.path("characters/wide.usdc")))
    UsdGeom.Mesh.Define(stage, "/Character/Eyes")
    stage.GetRootLayer().Save()
    edit_config(p, "characters/wide.usdc, prim: /Character/Body", "characters/wide.usdc, prim: /Character")


def body_not_a_usd_file(p: Project) -> None:
    p.path("characters/wide.usdc").write_bytes(b"PXR-USDC\x00\x00\x00\x00 this is not a crate file" * 4)


def garment_damaged_compressed_data(p: Project) -> None:
    import subprocess
    import sys

    path = p.path("garments/shirt.usdc")
    script = Path(__file__).with_name("damage_crate.py")
    subprocess.run([sys.executable, str(script), str(path), str(path) + ".damaged", SHIRT], check=True)
    os.replace(str(path) + ".damaged", path)


def body_faces_wound_inconsistently(p: Project) -> None:
    for name in ("base", "wide"):  # both: the bodies must still share connectivity
        path = p.path(f"characters/{name}.usdc")
        layer = Sdf.Layer.FindOrOpen(str(path))
        counts = np.asarray(layer.GetAttributeAtPath(f"{BODY}.faceVertexCounts").default)
        idx = np.asarray(layer.GetAttributeAtPath(f"{BODY}.faceVertexIndices").default)
        faces = np.split(idx, np.cumsum(counts)[:-1])
        flipped = np.concatenate([f[::-1] if k % 2 else f for k, f in enumerate(faces)])
        set_array(path, BODY, "faceVertexIndices", Vt.IntArray.FromNumpy(flipped.astype(np.int32)))


def usda_syntax_error(p: Project) -> None:
    path = p.path("characters/wide.usda")
    path.write_text('#usda 1.0\n(\n    defaultPrim = "Character"\n)\ndef Xform "Character" {\n  def Mesh "Body" {\n')
    edit_config(p, "characters/wide.usdc", "characters/wide.usda")


def stage_without_default_prim(p: Project) -> None:
    layer = Sdf.Layer.FindOrOpen(str(p.path("characters/wide.usdc")))
    layer.ClearDefaultPrim()
    layer.Save()
    edit_config(p, "characters/wide.usdc, prim: /Character/Body", "characters/wide.usdc")


def target_connectivity_mismatch(p: Project) -> None:
    write_baked_character(p.path("characters/wide.usdc"), (1.2, 1.0, 1.1), break_topology=True)


def target_point_count_differs(p: Project) -> None:
    write_baked_character(p.path("characters/wide.usdc"), (1.2, 1.0, 1.1), n=5)


def nan_points_on_target(p: Project) -> None:
    set_points(p.path("characters/wide.usdc"), BODY, poke(7, np.nan), frames=[2.0])


def inf_points_on_garment(p: Project) -> None:
    set_points(p.path("garments/shirt.usdc"), SHIRT, poke(3, np.inf), frames=[1.0])


def nan_points_on_source(p: Project) -> None:
    set_points(p.path("characters/base.usdc"), BODY, poke(0, np.nan), frames=[3.0])


def huge_points_on_target(p: Project) -> None:
    # finite in float64 but beyond float32: USD stores it as inf
    set_points(p.path("characters/wide.usdc"), BODY, poke(5, 1e39), frames=[1.0])


def empty_garment_mesh(p: Project) -> None:
    set_array(p.path("garments/shirt.usdc"), SHIRT, "faceVertexCounts", Vt.IntArray())
    set_array(p.path("garments/shirt.usdc"), SHIRT, "faceVertexIndices", Vt.IntArray())


def empty_body_mesh(p: Project) -> None:
    path = p.path("characters/wide.usdc")
    layer = Sdf.Layer.FindOrOpen(str(path))
    for t in layer.ListTimeSamplesForPath(f"{BODY}.points"):
        layer.SetTimeSample(f"{BODY}.points", t, Vt.Vec3fArray())
    layer.Save()


def garment_index_out_of_range(p: Project) -> None:
    stage = Usd.Stage.Open(str(p.path("garments/shirt.usdc")))
    idx = np.array(UsdGeom.Mesh(stage.GetPrimAtPath(SHIRT)).GetFaceVertexIndicesAttr().Get())
    idx[5] = 999
    set_array(p.path("garments/shirt.usdc"), SHIRT, "faceVertexIndices", Vt.IntArray.FromNumpy(idx))


def garment_zero_area(p: Project) -> None:
    # the whole garment collapsed onto one point: every face has zero area
    set_points(p.path("garments/shirt.usdc"), SHIRT, lambda pts: np.zeros_like(pts) + pts.mean(0))


def garment_far_from_body(p: Project) -> None:
    # 20 m away from the body it was modelled on (a wrong transform or pose)
    set_points(p.path("garments/shirt.usdc"), SHIRT, lambda pts: pts + [2000.0, 0.0, 0.0])
    p.argv = ["validate", str(p.config), "--no-outputs", "--frames", "1", "--jobs", "1"]
    p.stream = "stdout"


def degenerate_faces_on_body(p: Project) -> None:
    # two faces whose corners coincide: zero area; a body must not have them
    def collapse(pts: np.ndarray) -> np.ndarray:
        _, counts, indices = cube_sphere(4)
        pts = pts.copy()
        for f in (0, 1):
            corners = indices[4 * f:4 * f + 4]
            pts[corners] = pts[corners[0]]
        return pts
    set_points(p.path("characters/wide.usdc"), BODY, collapse)
    p.argv = ["validate", str(p.path("characters/wide.usdc")), "--role", "body", "--prim", BODY, "--frames", "1",
              "--jobs", "1"]
    p.stream = "stdout"


def units_refused(p: Project) -> None:
    write_baked_character(p.path("characters/wide.usdc"), (1.2, 1.0, 1.1), meters_per_unit=1.0)
    edit_config(p, "solver:", "units: error\nsolver:")


def up_axis_refused(p: Project) -> None:
    write_baked_character(p.path("characters/wide.usdc"), (1.2, 1.0, 1.1), up_axis="Z")
    edit_config(p, "solver:", "units: error\nsolver:")


def frames_missing_on_target(p: Project) -> None:
    write_baked_character(p.path("characters/wide.usdc"), (1.2, 1.0, 1.1), frames=(1, 2))


def frames_not_in_garment(p: Project) -> None:
    p.argv += ["--frames", "40-50"]


def negative_tightness_primvar(p: Project) -> None:
    path = p.path("garments/shirt.usdc")
    layer = Sdf.Layer.FindOrOpen(str(path))
    spec = layer.GetAttributeAtPath(f"{SHIRT}.primvars:refit:tightness")
    vals = np.array(spec.default, dtype=np.float32)
    vals[4] = -1.0
    spec.default = Vt.FloatArray.FromNumpy(vals)
    layer.Save()
    edit_config(p, "    source: base", '    source: base\n    tightness: {primvar: "refit:tightness"}')


def unknown_tightness_subset(p: Project) -> None:
    edit_config(p, "    source: base", "    source: base\n    tightness: {subsets: {cuffs: 2.0}}")


def seams_uv_missing(p: Project) -> None:
    edit_config(p, "    source: base", "    source: base\n    seams: {uv: uvmap}")


def spaces_and_non_ascii_path(p: Project) -> None:
    # a real project under "my assets/ñandú 衣服" whose target body prim is missing
    body_prim_missing(p)


# -- other commands: farm tasks, assemble, the one-off refit ---------------------------------------

def farm_task_unknown_unit(p: Project) -> None:
    p.argv += ["--task", "trousers@1-3"]


def farm_task_nan_target(p: Project) -> None:
    nan_points_on_target(p)
    p.argv += ["--task", "shirt@1-3"]


def _body_in_output_folder(p: Project, rel: str) -> None:
    """The target body moved to ``farm/<rel>``, inside a run's output folder ``farm``."""
    body = p.path("farm") / rel
    body.parent.mkdir(parents=True)
    p.path("characters/wide.usdc").rename(body)
    edit_config(p, "wide: {stage: characters/wide.usdc", f"wide: {{stage: farm/{rel}")
    edit_config(p, "output: {directory: out}", "output: {directory: farm}")


def farm_chunk_file_over_input(p: Project) -> None:
    # the chunk file `run --task shirt@1-3` writes is the target body's stage
    _body_in_output_folder(p, "tasks/shirt/wide.1-3.usdc")
    p.argv += ["--task", "shirt@1-3"]


def farm_record_over_input(p: Project) -> None:
    _body_in_output_folder(p, "records/shirt/wide.1-3.json")
    p.argv += ["--task", "shirt@1-3"]


def input_in_output_tasks_folder(p: Project) -> None:
    # not a path any task writes today, but one a chunk of another label would (or a sweep might)
    _body_in_output_folder(p, "tasks/shirt/wide.usdc.d/body.usdc")


def assemble_before_tasks(p: Project) -> None:
    p.argv = ["assemble", str(p.config)]


def _one_off(p: Project, target: str, out: str) -> None:
    p.argv = ["refit", "--source", f"{p.path('characters/base.usdc')}:{BODY}",
              "--target", f"{p.path(target)}:{BODY}", "--garment", f"{p.path('garments/shirt.usdc')}:{SHIRT}",
              "-o", str(p.path(out)), "--progress", "none"]


def one_off_nan_target(p: Project) -> None:
    nan_points_on_target(p)
    _one_off(p, "characters/wide.usdc", "out/shirt_wide.usdc")


def one_off_output_over_input(p: Project) -> None:
    _one_off(p, "characters/wide.usdc", "garments/shirt.usdc")


def one_off_output_parent_is_a_file(p: Project) -> None:
    p.out.write_text("not a folder\n")
    _one_off(p, "characters/wide.usdc", "out/shirt_wide.usdc")


# -- environment ------------------------------------------------------------------------------------

def output_parent_is_a_file(p: Project) -> None:
    p.path("blocked").write_text("a file where the output folder's parent should be\n")
    edit_config(p, "directory: out", "directory: blocked/out")


#: capabilities that let root ignore permission bits: CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER
_DAC_CAPABILITIES = (1, 2, 3)
_PR_CAPBSET_DROP = 24


def drop_permission_override() -> None:
    """In the child, before exec: take away root's power to ignore permission bits.

    Dropping the capabilities from the bounding set survives ``exec`` (a root process
    gets only what the bounding set allows), so the CLI then runs as uid 0 that must
    obey mode bits, like any farm user. Raises OSError where the kernel refuses.
    """
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for cap in _DAC_CAPABILITIES:
        if libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) refused")


def output_dir_read_only(p: Project) -> None:
    """The output folder exists but is read-only (mode 0555).

    root bypasses permission bits, so under root the child first drops the
    capabilities that allow it (:func:`drop_permission_override`): the permission
    check is then the kernel's real one.
    """
    p.out.mkdir()
    os.chmod(p.out, 0o555)
    if os.geteuid() == 0:
        p.preexec = drop_permission_override


def _file_size_limit(limit: int) -> Callable[[], None]:
    def apply() -> None:
        # SIGXFSZ would kill the process; ignored, the write fails with EFBIG instead
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def disk_full(p: Project) -> None:
    """A full disk, simulated with RLIMIT_FSIZE: no file may grow past 1 KiB.

    Task files of this project are ~2.8 KB, so the first task file write fails half way
    (EFBIG, like ENOSPC on a full disk) while reads and the small manifest still work.
    """
    p.preexec = _file_size_limit(1024)


CASES: list[Case] = [
    # config and usage: exit 2, "config error: <file>:<line>:<col>: <key>: ..."
    Case("yaml-unclosed-bracket", "config", yaml_unclosed_bracket, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: invalid YAML", "{cfg}"),
    Case("yaml-tab-indentation", "config", yaml_tab_indent, EXIT_USAGE,
         r"^config error: {cfg}:9:1: invalid YAML: found character '\\t' that cannot start any token$", "{cfg}"),
    Case("config-is-a-list", "config", config_is_a_list, EXIT_USAGE,
         r"^config error: {cfg}:1:1: the config must be a mapping", "{cfg}"),
    Case("config-empty", "config", config_empty, EXIT_USAGE, r"^config error: {cfg}: empty config$", "{cfg}"),
    Case("config-file-missing", "config", config_missing, EXIT_USAGE,
         r"^config error: {cfg}: cannot read config: No such file", "{cfg}"),
    Case("config-not-utf8", "config", config_not_utf8, EXIT_USAGE,
         r"^config error: {cfg}:9: cannot read config: not UTF-8 text \(byte 0xe9\)$", "{cfg}"),
    Case("config-control-character", "config", config_control_character, EXIT_USAGE,
         r"^config error: {cfg}:9:17: invalid YAML: unacceptable character #x001f$", "{cfg}"),
    Case("unknown-top-level-key", "config", unknown_top_level_key, EXIT_USAGE,
         r"^config error: {cfg}:\d+:1: solvr: unknown key \(did you mean `solver`\?\)$", "solvr"),
    Case("misspelled-garment-key", "config", misspelled_garment_key, EXIT_USAGE,
         r"^config error: {cfg}:\d+:5: garments\.shirt\.tightnes: unknown key \(did you mean `tightness`\?\)$", "garments.shirt.tightnes"),
    Case("mistyped-max-iterations", "config", mistyped_max_iterations, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: solver\.max_iterations: .*integer", "solver.max_iterations"),
    Case("tolerance-out-of-range", "config", tolerance_out_of_range, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: solver\.tolerance: .*less than 1", "solver.tolerance"),
    Case("unsupported-config-version", "config", unsupported_version, EXIT_USAGE,
         r"^config error: {cfg}:1:1: version: unsupported config version 2", "version"),
    Case("garment-source-missing", "config", missing_garment_source, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: garments\.shirt\.source: required key is missing$", "garments.shirt.source"),
    Case("duplicate-character-key", "config", duplicate_character, EXIT_USAGE,
         r"^config error: {cfg}:\d+:3: characters\.base: duplicate key$", "characters.base"),
    Case("unknown-target-character", "config", unknown_target_character, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: garments\.shirt\.targets\[1\]: unknown character 'giant'$", "giant"),
    Case("character-name-not-identifier", "config", character_name_not_identifier, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: characters\.wide-2: ", "wide-2"),
    Case("character-stage-file-missing", "config", character_stage_missing, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: characters\.wide\.stage: file not found: {root}/characters/wide\.usdc$",
         "{root}/characters/wide.usdc"),
    Case("garment-stage-file-missing", "config", garment_stage_missing, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: garments\.shirt\.stage: file not found: {root}/garments/shrit\.usdc$",
         "garments/shrit.usdc"),
    Case("bad-frames-in-config", "config", bad_frames_in_config, EXIT_USAGE,
         r"^config error: {cfg}:\d+:\d+: frames: cannot parse '1-x'", "frames"),
    Case("bad-frames-option", "config", bad_frames_option, EXIT_USAGE,
         r"^config error: --frames: range '3-1' ends before it starts$", "--frames"),
    Case("unknown-target-option", "config", unknown_target_option, EXIT_USAGE,
         r"^config error: --target: unknown character 'giant'", "giant"),
    # bad input assets: exit 3, the task's line names the stage (and prim)
    Case("body-prim-missing", "missing", body_prim_missing, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide\.prim: {root}/characters/wide\.usdc: no prim at "
         r"/Character/Bod; /Character holds /Character/Body; Mesh prims: /Character/Body$", "/Character/Bod"),
    Case("garment-prim-missing", "missing", garment_prim_missing, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: garments\.shirt\.prim: {root}/garments/shirt\.usdc: no prim at "
         r"/Garment/Shrit; /Garment holds /Garment/Shirt; Mesh prims: /Garment/Shirt$", "/Garment/Shrit"),
    Case("body-prim-is-a-cube", "prim type", body_prim_is_a_cube, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide\.prim: {root}/characters/wide\.usdc:/Character/Box: no Mesh at or under this prim$",
         "/Character/Box"),
    Case("garment-prim-is-a-scope", "prim type", garment_prim_is_a_scope, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: garments\.shirt\.prim: {root}/garments/shirt\.usdc:/Garment/Looks: no Mesh at or under this prim$",
         "/Garment/Looks"),
    Case("body-prim-holds-several-meshes", "prim type", body_several_meshes, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide\.prim: {root}/characters/wide\.usdc:/Character: 2 meshes under this prim", "/Character"),
    Case("body-file-not-usd", "unreadable", body_not_a_usd_file, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/characters/wide\.usdc: cannot open USD stage", "characters/wide.usdc"),
    Case("usda-syntax-error", "unreadable", usda_syntax_error, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/characters/wide\.usda: cannot open USD stage", "characters/wide.usda"),
    Case("stage-without-default-prim", "missing", stage_without_default_prim, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide\.stage: {root}/characters/wide\.usdc: no defaultPrim", "characters/wide.usdc"),
    Case("target-connectivity-mismatch", "connectivity", target_connectivity_mismatch, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide: body {root}/characters/wide\.usdc:/Character/Body "
         r"\(98 vertices, 96 faces\) does not share connectivity with the source 'base', {root}/characters/base\.usdc:"
         r"/Character/Body \(98 vertices, 96 faces\): the counts match but the faces connect other vertices",
         "characters/wide.usdc"),
    Case("garment-damaged-compressed-data", "parse", garment_damaged_compressed_data, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc: cannot read USD data \(damaged file\?\): "
         r".*decompress", "garments/shirt.usdc"),
    Case("body-faces-wound-inconsistently", "topology", body_faces_wound_inconsistently, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/base\.usdc:/Character/Body: \d+ edges join faces wound "
         r"in opposite directions .*consistently oriented$", "characters/base.usdc"),
    Case("target-point-count-differs", "connectivity", target_point_count_differs, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide: body {root}/characters/wide\.usdc:/Character/Body "
         r"\(152 vertices, 150 faces\) does not share connectivity with the source 'base', .*\(98 vertices, 96 faces\); "
         r"a target must be", "characters/wide.usdc"),
    Case("nan-points-on-target", "non-finite", nan_points_on_target, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/wide\.usdc:/Character/Body.* not finite", "characters/wide.usdc"),
    Case("inf-points-on-garment", "non-finite", inf_points_on_garment, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc:/Garment/Shirt: points at time 1 are not finite",
         "garments/shirt.usdc:/Garment/Shirt"),
    Case("nan-points-on-source", "non-finite", nan_points_on_source, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/base\.usdc:/Character/Body.* not finite", "characters/base.usdc"),
    Case("float32-overflow-on-target", "non-finite", huge_points_on_target, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/wide\.usdc:/Character/Body.* not finite", "characters/wide.usdc"),
    Case("empty-garment-mesh", "empty", empty_garment_mesh, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc:/Garment/Shirt: mesh has no faceVertexCounts",
         "garments/shirt.usdc:/Garment/Shirt"),
    Case("empty-body-mesh", "empty", empty_body_mesh, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide\.prim: {root}/characters/wide\.usdc:/Character/Body: "
         r"mesh has no points$",
         "characters/wide.usdc"),
    Case("garment-index-out-of-range", "topology", garment_index_out_of_range, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc:/Garment/Shirt: invalid topology", "/Garment/Shirt"),
    Case("garment-all-faces-zero-area", "degenerate", garment_zero_area, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/garments/shirt\.usdc:/Garment/Shirt.*zero area", "/Garment/Shirt"),
    Case("degenerate-faces-on-body", "degenerate", degenerate_faces_on_body, EXIT_VALIDATION,
         r"^FAIL \[stage\.wide\] refitPipeline:DegenerateFaces .*characters/wide\.usdc:/Character/Body frame 1: "
         r"2 degenerate", "/Character/Body"),
    Case("garment-far-from-body", "placement", garment_far_from_body, EXIT_VALIDATION,
         r"^FAIL \[inputs\.garment\.shirt\] refitPipeline:DistanceToBody .*garments/shirt\.usdc:/Garment/Shirt frame 1: ",
         "/Garment/Shirt"),
    Case("units-mismatch-refused", "units", units_refused, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/characters/wide\.usdc: character 'wide' is in metersPerUnit=1, upAxis=Y; "
         r"the garment is in metersPerUnit=0\.01, upAxis=Y \(units: error\)$", "characters/wide.usdc"),
    Case("up-axis-mismatch-refused", "units", up_axis_refused, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/characters/wide\.usdc: character 'wide' is in metersPerUnit=0\.01, "
         r"upAxis=Z; .*upAxis=Y \(units: error\)$", "characters/wide.usdc"),
    Case("frames-missing-on-target", "frames", frames_missing_on_target, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/characters/wide\.usdc: body of 'wide' has no time sample at frames 3 ",
         "characters/wide.usdc"),
    Case("frames-not-in-garment", "frames", frames_not_in_garment, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc: none of the selected frames 40-50 exist", "40-50"),
    Case("negative-tightness-primvar", "primvars", negative_tightness_primvar, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc:/Garment/Shirt: primvar 'refit:tightness' must be "
         r"finite and > 0$", "refit:tightness"),
    Case("unknown-tightness-subset", "primvars", unknown_tightness_subset, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc: garment 'shirt': no GeomSubset named cuffs", "cuffs"),
    Case("seams-uv-primvar-missing", "primvars", seams_uv_missing, EXIT_INPUT,
         r"^error: task shirt__wide: {root}/garments/shirt\.usdc:/Garment/Shirt: seams are on but primvar 'uvmap' is "
         r"missing", "uvmap"),
    Case("spaces-and-non-ascii-in-paths", "paths", spaces_and_non_ascii_path, EXIT_INPUT,
         r"^error: task shirt__wide: {cfg}:\d+:\d+: characters\.wide\.prim: {root}/characters/wide\.usdc: no prim at "
         r"/Character/Bod; ", "my assets/ñandú 衣服/characters/wide.usdc"),
    # farm tasks, assemble and the one-off refit answer the same way
    Case("farm-task-unknown-unit", "farm", farm_task_unknown_unit, EXIT_USAGE,
         r"^config error: --task trousers@1-3: unknown garment or layer group 'trousers'", "trousers"),
    Case("farm-task-nan-points-on-target", "farm", farm_task_nan_target, EXIT_INPUT,
         r"^error: task shirt__wide@1-3: .*{root}/characters/wide\.usdc:/Character/Body.* not finite",
         "characters/wide.usdc"),
    Case("farm-chunk-file-over-input", "farm", farm_chunk_file_over_input, EXIT_USAGE,
         r"^config error: {cfg}: output\.directory: input layer {root}/farm/tasks/shirt/wide\.1-3\.usdc lies in the "
         r"output folder {root}/farm/tasks, whose files this tool writes", "farm/tasks/shirt/wide.1-3.usdc"),
    Case("farm-record-over-input", "farm", farm_record_over_input, EXIT_USAGE,
         r"^config error: {cfg}: output\.directory: input layer {root}/farm/records/shirt/wide\.1-3\.json lies in "
         r"the output folder {root}/farm/records,", "farm/records/shirt/wide.1-3.json"),
    Case("input-in-output-tasks-folder", "farm", input_in_output_tasks_folder, EXIT_USAGE,
         r"^config error: {cfg}: output\.directory: input layer {root}/farm/tasks/shirt/wide\.usdc\.d/body\.usdc lies "
         r"in the output folder", "farm/tasks/shirt/wide.usdc.d/body.usdc"),
    Case("assemble-before-tasks-ran", "farm", assemble_before_tasks, EXIT_INCOMPLETE,
         r"^error: task shirt__wide not done: frames 1-3$", "shirt__wide"),
    Case("one-off-refit-nan-points-on-target", "one-off", one_off_nan_target, EXIT_INPUT,
         r"^input error: .*{root}/characters/wide\.usdc:/Character/Body.* not finite", "characters/wide.usdc"),
    Case("one-off-refit-output-over-input", "one-off", one_off_output_over_input, EXIT_USAGE,
         r"^config error: -o/--output: {root}/garments/shirt\.usdc is an input layer", "garments/shirt.usdc"),
    Case("one-off-refit-output-parent-is-a-file", "one-off", one_off_output_parent_is_a_file, EXIT_INTERNAL,
         r"^error: cannot write {root}/out: it exists and is not a folder$", "{root}/out"),
    # skinned output: the body's skin is unusable, or the garment is nowhere near the body
    Case("skin-no-bind-transforms", "skinning", skin_no_bind_transforms, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/wide\.usdc:?.*/Character/Skeleton.*bind transforms",
         "characters/wide.usdc"),
    Case("skin-joint-index-out-of-range", "skinning", skin_joint_index_out_of_range, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/wide\.usdc:/Character/Body.*joint ind",
         "characters/wide.usdc"),
    Case("skin-nan-weight", "skinning", skin_nan_weight, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/wide\.usdc:/Character/Body.*weight.* not finite",
         "characters/wide.usdc"),
    Case("skin-negative-weight", "skinning", skin_negative_weight, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/characters/wide\.usdc:/Character/Body.*weight.* negative",
         "characters/wide.usdc"),
    Case("skin-garment-far-from-body", "skinning", skin_garment_far_from_body, EXIT_INPUT,
         r"^error: task shirt__wide: .*{root}/garments/shirt\.usdc:/Garment/Shirt: no garment vertex within",
         "garments/shirt.usdc:/Garment/Shirt"),
    # environment: exit 4, the line names the file that could not be written
    Case("output-parent-is-a-file", "output", output_parent_is_a_file, EXIT_INTERNAL,
         r"^error: .*{root}/blocked.*Not a directory", "{root}/blocked"),
    Case("output-dir-read-only", "output", output_dir_read_only, EXIT_INTERNAL,
         r"^error: .*{root}/out.*Permission denied", "{root}/out"),
    Case("disk-full", "output", disk_full, EXIT_INTERNAL,
         r"^error: task shirt__wide: cannot write {root}/out/tasks/shirt/wide\.usdc: USD export failed: .*File too large",
         "out/tasks/shirt/wide.usdc"),
]

#: project folder names: the "paths" case lives under a name with spaces and non-ASCII characters
FOLDER = {"spaces-and-non-ascii-in-paths": "my assets/ñandú 衣服"}
