"""The batch configuration: pydantic models, YAML loading with line numbers, JSON Schema.

A config is validated on load. Every error names the file, line, column and key::

    configs/sample.yaml:14:5: garments.tshirt.tightnes: unknown key (extra inputs are not permitted)

Unknown keys are errors (``extra="forbid"`` on every model). Paths inside a config are
relative to the config file.

The YAML is read within limits (:mod:`.yaml_marks`: MAX_CONFIG_BYTES, MAX_NODES, MAX_DEPTH,
no alias cycles), so a hostile file is a ConfigError like any other; merge keys (``<<``)
follow the YAML merge spec. Names that become output file names must fit the output file
system.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator

from refit_pipeline.errors import ConfigError
from refit_pipeline.files import temp_token
from refit_pipeline.pipeline.frame_ranges import parse_frames
from refit_pipeline.pipeline.solver_defaults import SOLVER_DEFAULTS
from refit_pipeline.pipeline.yaml_marks import (  # noqa: F401 - the limits are part of the config's interface
    MAX_CONFIG_BYTES,
    MAX_DEPTH,
    MAX_NODES,
    Loc,
    Marks,
    compose,
    dotted,
    read_text,
)

SCHEMA_VERSION = 1

Name = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$",
                            description="An identifier: letters, digits and _, not starting with a digit. "
                                        "Used as a variant name and in file names.")]


def _refuse_control_characters(value: str, what: str) -> str:
    """``value`` as given, refused if it holds a control character (NUL, tab, newline, DEL...).

    YAML escapes (``"a\\0b"``) can put them in a string; the OS cannot open such paths and
    USD has no such names.
    """
    bad = next((c for c in value if ord(c) < 0x20 or ord(c) == 0x7F), None)
    if bad is not None:
        raise ValueError(f"control character U+{ord(bad):04X} in {what} (at offset {value.index(bad)})")
    return value


def _no_control_characters(value: str) -> str:
    return _refuse_control_characters(value, "a path")


def _no_control_characters_in_name(value: str) -> str:
    return _refuse_control_characters(value, "a USD name")


FilePath = Annotated[str, AfterValidator(_no_control_characters)]
PrimPath = Annotated[str, Field(pattern=r"^/", description="An absolute USD prim path, e.g. /Character/Body."),
                     AfterValidator(_no_control_characters)]
UsdName = Annotated[str, AfterValidator(_no_control_characters_in_name)]  # a primvar, subset or family name


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CharacterSpec(_Strict):
    """A character: the stage holding its body and the body prim."""

    stage: FilePath = Field(description="USD stage file, relative to the config file.")
    prim: PrimPath | None = Field(
        None, description="Body Mesh, or a prim (e.g. a UsdSkel SkelRoot) with exactly one Mesh "
                          "under it. Default: the stage's defaultPrim.")


class TightnessSpec(_Strict):
    """Per-vertex tightness weights: (primvar value or default) x subset multiplier."""

    default: float = Field(1.0, gt=0, description="Weight where no primvar value applies (1 = as modelled).")
    primvar: UsdName | None = Field(
        None, description="Vertex (or constant) float primvar holding per-vertex weights, without the "
                          "'primvars:' prefix, e.g. 'refit:tightness'. Meshes without it use `default`.")
    subset_family: UsdName | None = Field(
        None, description="GeomSubset family whose subsets `subsets` names (default: any family).")
    subsets: dict[UsdName, Annotated[float, Field(gt=0)]] = Field(
        default_factory=dict, description="Multiplier per GeomSubset name; a vertex in several listed "
                                          "subsets takes the largest multiplier.")


class SeamSpec(_Strict):
    """Seam handling: UV panel boundaries keep their shape."""

    enabled: bool = Field(True, description="Use UV islands as sewing panels.")
    uv: UsdName = Field("st", description="Texture-coordinate primvar name (faceVarying or vertex).")


#: default posed-agreement gate of skinned refits, % of body height (docs/CONFIG.md#quality)
SKIN_AGREEMENT_P95_DEFAULT = 2.0
# range-of-motion gates (the figures on the sample characters behind them: docs/BENCHMARKS.md,
# "Range of motion")
ROM_INSIDE_PERCENT_DEFAULT = 10.0
ROM_INSIDE_DEPTH_DEFAULT = 3.0
ROM_STRETCH_P95_DEFAULT = 1.0


class QualitySpec(_Strict):
    """Refit quality gates checked by ``refit-pipeline validate`` (per garment x target x frame)."""

    edge_distortion_p95: float = Field(
        0.6, gt=0, description="Largest allowed 95th percentile of the edge-length change |r / median(r) - 1| "
                                "(r = refit / modelled edge length; a uniform scale is not distortion).")
    inside_percent: float = Field(
        1.0, ge=0, le=100, description="Largest allowed percentage of garment vertices inside the target body "
                                       "(Embree ray test).")
    tightness_deviation_p95: float = Field(
        1.0, gt=0, description="Largest allowed 95th percentile of the change of each vertex's distance to the "
                               "body (refit on the target vs modelled on the source), in the garment's scene units.")
    max_body_distance: float | None = Field(
        None, gt=0, description="Input check: garment vertices farther than this from the source body (scene "
                                "units) are reported. Default: 20 % of the source body's bounding-box diagonal.")
    skin_agreement_p95_percent: float = Field(
        SKIN_AGREEMENT_P95_DEFAULT, gt=0, description="Skinned refits (output.skinning: transfer): largest "
        "allowed 95th percentile of the distance between the skinned garment (UsdSkel, the target's own pose) "
        "and the per-pose refit, in % of the target body's height.")
    rom_inside_percent: float = Field(
        ROM_INSIDE_PERCENT_DEFAULT, ge=0, le=100, description="Skinned refits, range of motion (the garment posed "
        "by UsdSkel through every time sample of the target's own animation): largest allowed percentage of "
        "garment vertices inside the posed body that are outside it in the bind pose, at the worst frame.")
    rom_inside_depth_percent: float = Field(
        ROM_INSIDE_DEPTH_DEFAULT, gt=0, description="Skinned refits, range of motion: largest allowed depth of a "
        "garment vertex inside the posed body (its distance to the body surface), in % of the body's height, at "
        "the worst frame.")
    rom_stretch_p95: float = Field(
        ROM_STRETCH_P95_DEFAULT, gt=0, description="Skinned refits, range of motion: largest allowed 95th "
        "percentile over edges of |l / l_rest - 1| (the posed garment's edge length against its rest shape's), "
        "at the worst frame.")


class GarmentSpec(_Strict):
    """A garment: its stage, mesh prim(s), the character it was modelled on, and refit settings."""

    stage: FilePath = Field(description="USD stage file, relative to the config file.")
    prim: PrimPath | list[PrimPath] | None = Field(
        None, description="Garment Mesh prim(s), or a prim whose Mesh descendants are the garment. "
                          "All must share one root prim. Default: the stage's defaultPrim.")
    source: Name = Field(description="The character the garment was modelled (and posed) on.")
    targets: Literal["all"] | list[Name] = Field(
        "all", description="Characters to refit to: a list, or 'all' (every character but the source).")
    tightness: TightnessSpec = Field(default_factory=TightnessSpec)
    seams: SeamSpec = Field(default_factory=SeamSpec)
    layer_group: Name | None = Field(
        None, description="Garments with the same layer_group are refit together as layers (e.g. a "
                          "shirt under a jacket); they must share source and targets. Order in the "
                          "file is inner to outer.")
    quality: QualitySpec = Field(default_factory=QualitySpec)

    @field_validator("tightness", mode="before")
    @classmethod
    def _tightness_shorthand(cls, v: Any) -> Any:
        # `tightness: 2.0` is short for `tightness: {default: 2.0}`
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return {"default": v}
        return v

    @field_validator("seams", mode="before")
    @classmethod
    def _seams_shorthand(cls, v: Any) -> Any:
        # `seams: false` is short for `seams: {enabled: false}`
        return {"enabled": v} if isinstance(v, bool) else v

    def prims(self) -> list[str] | None:
        """Garment prim paths, or None for the stage's defaultPrim."""
        if self.prim is None:
            return None
        return [self.prim] if isinstance(self.prim, str) else list(self.prim)



class SolverSpec(_Strict):
    """Options passed to the refit engine (RefitOptions)."""

    mode: Literal["full", "warp", "relax"] = Field(
        SOLVER_DEFAULTS["mode"],
        description="full: warp + relaxation iterations; warp: initial warp only; relax: one relaxation.")
    clusters: bool = Field(SOLVER_DEFAULTS["clusters"],
                           description="Keep layers and fold-overs apart (binding-face clusters).")
    max_iterations: int = Field(SOLVER_DEFAULTS["max_iterations"], ge=1, le=1000)
    tolerance: float = Field(SOLVER_DEFAULTS["tolerance"], gt=0, lt=1,
                             description="Stop when the largest point change is below this fraction of the "
                                         "garment's bbox diagonal.")
    resolve_intersections: bool = Field(
        SOLVER_DEFAULTS["resolve_intersections"], description="Post-pass: move garment vertices that ended inside the target "
        "body (and outer layers that sank below inner ones) out, smoothly. Vertices already inside the source "
        "body (tucked in) stay.")
    binding: Literal["per_pose", "first_pose"] = Field(
        SOLVER_DEFAULTS["binding"], description="per_pose: each garment pose is bound to its own source pose "
        "by closest points. first_pose: every pose binds each vertex where the garment's first time sample "
        "binds it (the same surface coordinates of the source body, evaluated in each pose), so an animated "
        "garment does not pop between frames where a vertex lies between two body parts; the same for any "
        "frame selection or farm chunking.")
    clearance: Optional[float] = Field(
        None, gt=0, description="Clearance of that post-pass in scene units (default 0.15% of the target "
        "body's bounding-box diagonal, about 3 mm on a 1.8 m character).")
    relax_length: Optional[float] = Field(
        None, gt=0, description="Length over which the relaxation smooths the warp at tightness 1, as a "
        "fraction of the source body's bounding-box diagonal (default: the engine's, "
        "RefitOptions.relax_length).")
    gap_reach: Optional[float] = Field(
        None, ge=0, description="Looseness: the relaxation reaches at least this many times each vertex's gap "
        "to the source body, so where the garment stands off the body (skirt hems, hoods) the body's details "
        "smaller than the gap do not print through, and where it hugs the body it follows the skin. 0: one "
        "reach everywhere (default: the engine's, RefitOptions.gap_reach).")
    normal_tightness: Optional[float] = Field(
        None, ge=1, description="Tightness across the body relative to along it: the garment keeps its gap to "
        "the body over a length normal_tightness^(-1/4) times the relaxation length (default: the engine's, "
        "RefitOptions.normal_tightness; 1: the same both ways).")


class SkinTransferSpec(_Strict):
    """Weight transfer options of skinned output (geometry.skinning.TransferOptions)."""

    distance_ratio: Optional[float] = Field(None, gt=0, description="Match radius as a fraction of the target "
                                            "body's bounding-box diagonal: closer garment vertices take the body's "
                                            "weights (default: the engine's, TransferOptions.distance_ratio).")
    max_angle_deg: Optional[float] = Field(None, gt=0, le=90, description="Largest angle between a garment "
                                           "vertex's normal line and the body normal for a match (flipped normals "
                                           "accepted; default: the engine's, TransferOptions.max_angle_deg).")
    smoothing_ratio: Optional[float] = Field(None, ge=0, description="Weights are smoothed along the garment over "
                                             "this times each vertex's distance to the body beyond "
                                             "smoothing_offset_ratio; 0: off (default: the engine's, "
                                             "TransferOptions.smoothing_ratio).")
    smoothing_offset_ratio: Optional[float] = Field(None, ge=0, description="Garment closer to the body than this "
                                                    "fraction of its bounding-box diagonal keeps its matched weights "
                                                    "unsmoothed (default: the engine's, "
                                                    "TransferOptions.smoothing_offset_ratio).")
    max_influences: Optional[int] = Field(None, ge=1, le=64, description="Joint influences kept per garment "
                                          "vertex (default: the body's own elementSize).")


class OutputSpec(_Strict):
    """Where and how results are written."""

    directory: FilePath = Field("refit_output", description="Output directory, relative to the config file.")
    variant_set: Name = Field("fit", description="Name of the variant set on the garment's root prim.")
    arc: Literal["reference", "payload"] = Field(
        "reference", description="How the assembly brings in the untouched garment asset.")
    task_format: Literal["usdc", "usda"] = Field("usdc", description="Format of per-task point files.")
    assembly_format: Literal["usda", "usdc"] = Field("usda", description="Format of assembly layers.")
    skinning: Literal["none", "transfer"] = Field(
        "none", description="transfer: bind every refit to its target's UsdSkel skeleton (weights transferred "
        "from the body, rest shape in the bind pose, per-pose refits kept in refit:posedPoints); none: point "
        "caches. Bodies without UsdSkel skinning always get point caches.")
    skin_transfer: SkinTransferSpec = Field(default_factory=SkinTransferSpec)


CheckName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*:[A-Za-z_][A-Za-z0-9_]*$",
                                  description="A validate check, e.g. usdValidation:StageMetadataChecker.")]
WaiverReason = Annotated[str, Field(min_length=1, max_length=500, pattern=r"\S",
                                    description="Why the check is waived (recorded in every report).")]


class ValidateSpec(_Strict):
    """How ``refit-pipeline validate`` treats this project's assets."""

    waive: dict[CheckName, WaiverReason] = Field(
        default_factory=dict, description="Input checks to waive, each with the reason: their failures and "
        "warnings on the config's garment and character stages are reported as waived (with the reason) and "
        "do not fail validate. Refit outputs stay strict.")


class Config(_Strict):
    """refit_pipeline batch configuration."""

    model_config = ConfigDict(extra="forbid", frozen=True, title="refit_pipeline config")

    version: Literal[1] = Field(description="Config schema version.")
    characters: dict[Name, CharacterSpec] = Field(min_length=1)
    garments: dict[Name, GarmentSpec] = Field(min_length=1)
    frames: Literal["all"] | int | list[int] | str = Field(
        "all", description="Frames to refit: 'all', a frame, a list, or a range expression like "
                           "'1-10,20,30-40:2'. Only frames the garment has are used.")
    units: Literal["convert", "error"] = Field(
        "convert", description="When a body's metersPerUnit or upAxis differs from the garment's: "
                               "convert the body into the garment's units, or refuse.")
    solver: SolverSpec = Field(default_factory=SolverSpec)
    output: OutputSpec = Field(default_factory=OutputSpec)
    validate_: ValidateSpec = Field(default_factory=ValidateSpec, alias="validate")

    @field_validator("frames")
    @classmethod
    def _check_frames(cls, v: Any) -> Any:
        try:
            parse_frames(v)
        except ConfigError as exc:
            raise ValueError(str(exc).removeprefix("frames: ")) from None
        return v


class LoadedConfig:
    """A validated config plus where it came from.

    Attributes
    ----------
    model : Config
    path : Path of the YAML file (absolute)
    """

    def __init__(self, model: Config, path: Path, marks: Marks | None = None, display: str | None = None):
        self.model = model
        self.path = path
        self.base_dir = path.parent
        self.marks = marks or Marks()
        self.display = display or str(path)

    def where(self, loc: tuple) -> str:
        """``file:line:col: key.path`` of a config key (its nearest written ancestor's position)."""
        key = tuple(loc)
        while key and key not in self.marks:
            key = key[:-1]
        line, col = self.marks.get(key, (1, 1))
        return f"{self.display}:{line}:{col}: {dotted(tuple(loc))}"

    def resolve(self, rel: str) -> Path:
        """A path from the config, made absolute relative to the config file."""
        p = Path(rel).expanduser()
        return p if p.is_absolute() else (self.base_dir / p).resolve()

    def targets_of(self, garment: str) -> list[str]:
        """Resolved target character names of a garment, in config order."""
        g = self.model.garments[garment]
        if g.targets == "all":
            return [c for c in self.model.characters if c != g.source]
        return [t for t in g.targets if t != g.source]

    def units(self) -> list[tuple[str, list[str]]]:
        """Refit units in config order: (unit name, garment names).

        A unit is a single garment, or a layer group's garments refit together.
        """
        out: list[tuple[str, list[str]]] = []
        seen: dict[str, int] = {}
        for name, g in self.model.garments.items():
            if g.layer_group is None:
                out.append((name, [name]))
            elif g.layer_group in seen:
                out[seen[g.layer_group]][1].append(name)
            else:
                seen[g.layer_group] = len(out)
                out.append((g.layer_group, [name]))
        return out


# -- errors at their source marks ----------------------------------------------------------------

def _locate(loc: Loc, marks: Marks, missing: bool) -> tuple[Loc, tuple[int, int]]:
    """Map a pydantic error location onto the YAML: (real key path, (line, col)).

    Pydantic inserts union-branch names (``'list[str]'``, ``'literal['all']'``) into
    locations; segments that are not in the YAML are dropped. A missing key is reported
    at its parent mapping.
    """
    path: Loc = ()
    for i, seg in enumerate(loc):
        if path + (seg,) in marks:
            path += (seg,)
        elif missing and i == len(loc) - 1:
            return path + (seg,), marks.get(path, (1, 1))
    return path, marks.get(path, (1, 1))


#: pydantic error types that only say a value is not of one union branch's type
_WRONG_TYPE = {"string_type", "list_type", "dict_type", "int_type", "float_type", "bool_type",
               "literal_error", "none_required"}


def _located_errors(exc: ValidationError, marks: Marks) -> list[tuple[Loc, tuple[int, int], dict]]:
    """(key path, (line, col), pydantic error) of every error, without union-branch noise.

    When one branch of a union (``prim: str | list[str]``) accepted the value's type and found
    a problem in it or inside it (``prim[0]``), the other branches' "not a list" errors at the
    value are dropped. A value no branch accepts keeps them all ("a string; or a list").
    """
    located = []
    for err in exc.errors():
        path, pos = _locate(tuple(err["loc"]), marks, err["type"] == "missing")
        located.append((path, pos, err))
    explained = {path[:i] for path, _, _ in located for i in range(len(path))}  # errors under it
    explained |= {path for path, _, err in located if err["type"] not in _WRONG_TYPE}  # a real one at it
    return [(path, pos, err) for path, pos, err in located
            if not (err["type"] in _WRONG_TYPE and path in explained)]


#: problems a config error lists one per line; past this, one line counts the rest (a generated
#: config with thousands of bad keys would otherwise print thousands of lines)
MAX_ERROR_LINES = 20


def _error_lines(lines: list[str], filename: str) -> str:
    """The first ``MAX_ERROR_LINES`` problems, one per line, and a last line counting the rest."""
    if len(lines) <= MAX_ERROR_LINES:
        return "\n".join(lines)
    more = len(lines) - MAX_ERROR_LINES
    return "\n".join(lines[:MAX_ERROR_LINES] + [f"{filename}: {more} more problem{'s' * (more > 1)} not shown"])


def _config_keys() -> list[str]:
    """Every key a config may use (field names, as written in YAML), for "did you mean"."""
    keys: set[str] = set()
    for model in (Config, CharacterSpec, GarmentSpec, TightnessSpec, SeamSpec, QualitySpec, SolverSpec,
                  OutputSpec, SkinTransferSpec, ValidateSpec):
        keys.update(f.alias or name for name, f in model.model_fields.items())
    return sorted(keys)


def _did_you_mean(key: object) -> str:
    """' (did you mean `targets`?)' for a near miss of a config key, else ''."""
    import difflib  # noqa: PLC0415

    if not isinstance(key, str):
        return ""
    close = difflib.get_close_matches(key, _config_keys(), n=1, cutoff=0.75)
    return f" (did you mean `{close[0]}`?)" if close else ""


def _format_pydantic(exc: ValidationError, marks: Marks, filename: str) -> list[str]:
    grouped: dict[Loc, tuple[tuple[int, int], list[str]]] = {}
    for path, pos, err in _located_errors(exc, marks):
        missing = err["type"] == "missing"
        if err["type"] == "extra_forbidden":
            msg = "unknown key" + _did_you_mean(path[-1] if path else None)
        elif missing:
            msg = "required key is missing"
        else:
            msg = err["msg"].removeprefix("Value error, ")
        entry = grouped.setdefault(path, (pos, []))
        if msg not in entry[1]:
            entry[1].append(msg)
    lines = [f"{filename}:{pos[0]}:{pos[1]}: {dotted(path)}: {'; or '.join(msgs)}"
             for path, (pos, msgs) in sorted(grouped.items(), key=lambda kv: kv[1][0])]
    return lines


#: Bytes the writers add to an output file name for its temporary or probe file,
#: ``<name>.<pid>@<host>.tmp<ext>`` or ``.probe`` (refit_pipeline/files.py): a 7-digit pid and
#: a host name of up to 25 bytes. A longer name of this host counts in full.
TEMP_SUFFIX_BYTES = 40

#: Longest frame label in farm chunk and record file names, ``<target>.<label>.<ext>``
#: (MAX_LABEL in refit_pipeline/pipeline/farm.py: longer labels are hashed to fit).
CHUNK_LABEL_BYTES = 40

#: The file system's limits when the output folder's cannot be asked (Linux's values).
NAME_MAX_FALLBACK = 255
PATH_MAX_FALLBACK = 4096

_PID_MAX = 4_194_304  # the largest pid Linux hands out: 7 digits in temporary file names


def _cross_errors(cfg: Config, loaded: LoadedConfig) -> list[tuple[Loc, str]]:
    """Checks that need the whole config: names that must refer to characters, groups, files."""
    errs: list[tuple[Loc, str]] = []
    chars = cfg.characters
    for name, c in chars.items():
        if (why := _stage_error(loaded, c.stage)) is not None:
            errs.append((("characters", name, "stage"), why))
    for name, g in cfg.garments.items():
        if (why := _stage_error(loaded, g.stage)) is not None:
            errs.append((("garments", name, "stage"), why))
        if g.source not in chars:
            errs.append((("garments", name, "source"), f"unknown character {g.source!r}"))
        if g.targets != "all":
            for i, t in enumerate(g.targets):
                if t not in chars:
                    errs.append((("garments", name, "targets", i), f"unknown character {t!r}"))
        if g.layer_group is not None and g.layer_group in cfg.garments:
            errs.append((("garments", name, "layer_group"),
                         f"layer group {g.layer_group!r} has the same name as a garment"))
    for unit, members in loaded.units():
        if len(members) < 2:
            continue
        first = cfg.garments[members[0]]
        for m in members[1:]:
            g = cfg.garments[m]
            if g.source != first.source:
                errs.append((("garments", m, "source"), f"layer group {unit!r}: source {g.source!r} differs "
                             f"from {members[0]}'s {first.source!r}"))
            elif loaded.targets_of(m) != loaded.targets_of(members[0]):
                errs.append((("garments", m, "targets"), f"layer group {unit!r}: targets differ from "
                             f"{members[0]}'s"))
    return errs + _file_name_errors(cfg, loaded)


def _stage_error(loaded: LoadedConfig, rel: str) -> str | None:
    """Why a stage path names no readable file, or None if it does (never raises)."""
    try:
        path = loaded.resolve(rel)
        if path.is_file():
            return None
    except OSError as exc:  # name too long, a folder on the way not searchable...
        return f"cannot open {rel}: {exc.strerror or exc}"
    except RuntimeError as exc:  # ~user of an unknown user
        return f"cannot open {rel}: {exc}"
    return f"file not found: {path}"


def _nbytes(text: str) -> int:
    return len(os.fsencode(text))


def _fs_limits(directory: Path) -> tuple[int, int]:
    """(NAME_MAX, PATH_MAX) of the file system of ``directory``'s nearest existing ancestor."""
    probe = directory
    while not os.path.exists(probe) and probe != probe.parent:
        probe = probe.parent

    def ask(name: str, fallback: int) -> int:
        try:
            value = os.pathconf(probe, name)
        except (OSError, ValueError):  # not supported here, or not an option of this OS
            return fallback
        return value if value > 0 else fallback  # -1: no limit reported

    return ask("PC_NAME_MAX", NAME_MAX_FALLBACK), ask("PC_PATH_MAX", PATH_MAX_FALLBACK)


def check_output_names(loaded: LoadedConfig, directory: str) -> None:
    """Refuse an output folder given on the command line (``--output-dir``) in which the
    config's names would make file names or paths too long (see :func:`_file_name_errors`).

    Raises
    ------
    ConfigError
        ``--output-dir: ...`` or naming the config key of the name that does not fit.
    """
    errs = _file_name_errors(loaded.model, loaded, directory)
    if errs:
        loc, msg = errs[0]
        where = "--output-dir" if loc == ("output", "directory") else f"{loaded.path}: {dotted(loc)}"
        raise ConfigError(f"{where}: {msg} (with --output-dir {directory})")


def _file_name_errors(cfg: Config, loaded: LoadedConfig, directory: str | None = None) -> list[tuple[Loc, str]]:
    """Names that make output file names or paths longer than the file system allows.

    Garment, layer group and target character names become file and folder names:
    ``tasks/<garment>/<target>[.<label>].<ext>``, ``records/<unit>/<target>.<label>.json``
    and ``garments/<garment>.<ext>``, each also with a temporary-file suffix while written.
    """
    out = cfg.output
    directory = out.directory if directory is None else directory
    try:
        out_dir = loaded.resolve(directory)
    except (OSError, RuntimeError) as exc:  # ~user of an unknown user
        return [(("output", "directory"), f"cannot resolve {directory}: {getattr(exc, 'strerror', None) or exc}")]
    name_max, path_max = _fs_limits(out_dir)
    temp = max(TEMP_SUFFIX_BYTES, _nbytes(f".{temp_token(_PID_MAX)}.probe"))
    garment_extra = 1 + len(out.assembly_format) + temp  # <garment>.usda + temporary suffix
    target_extra = 2 + CHUNK_LABEL_BYTES + max(len(out.task_format), len("json")) + temp  # <t>.<label>.<ext>
    units = loaded.units()
    targets = dict.fromkeys(t for _, members in units for t in loaded.targets_of(members[0]) if t in cfg.characters)
    names: list[tuple[Loc, str, int]] = [(("garments", g), g, garment_extra) for g in cfg.garments]
    names += [(("garments", members[0], "layer_group"), unit, 0)  # records/<group>/, at its first garment
              for unit, members in units if cfg.garments[members[0]].layer_group is not None]
    names += [(("characters", t), t, target_extra) for t in targets]
    errs = [(loc, _too_long(_nbytes(name), extra, name_max)) for loc, name, extra in names
            if _nbytes(name) + extra > name_max]
    errs += [(("output", "directory"), f"name too long: a folder name in it is {_nbytes(part)} bytes (the file "
              f"system allows {name_max} bytes per file name)") for part in out_dir.parts if _nbytes(part) > name_max]
    if errs:
        return errs
    g = max(_nbytes(n) for n in cfg.garments)
    t = max((_nbytes(n) for n in targets), default=0)
    u = max(_nbytes(n) for n, _ in units)
    base = _nbytes(str(out_dir))
    longest = max(base + len("/garments/") + g + garment_extra,
                  base + len("/tasks/") + g + 1 + t + target_extra if targets else 0,
                  base + len("/records/") + u + 1 + t + target_extra if targets else 0)
    if longest >= path_max:  # PATH_MAX counts the terminating NUL
        return [(("output", "directory"), f"path too long: output files in it need paths of up to {longest} "
                 f"bytes (the file system allows {path_max - 1} bytes per path)")]
    return []


def _too_long(nbytes: int, extra: int, name_max: int) -> str:
    if not extra:
        return f"name too long: {nbytes} bytes (the file system allows {name_max} bytes per file name)"
    return (f"name too long: {nbytes} bytes, at most {name_max - extra} here (output file names add up to "
            f"{extra} bytes to it; the file system allows {name_max} bytes per file name)")


def load_config(path: str | Path) -> LoadedConfig:
    """Read and validate a YAML config.

    Raises
    ------
    ConfigError
        Unreadable, too large or too deep file, invalid YAML, or schema violations; the
        message has one line per problem, each ``file:line:col: key.path: what is wrong``.
    """
    path = Path(path)
    display = str(path)
    data, marks = compose(read_text(path, display), display)
    if not isinstance(data, dict):
        raise ConfigError(f"{display}:1:1: the config must be a mapping of keys")
    if "version" in data and data["version"] != SCHEMA_VERSION:
        line, col = marks[("version",)]
        raise ConfigError(f"{display}:{line}:{col}: version: unsupported config version "
                          f"{data['version']!r} (this tool reads version {SCHEMA_VERSION})")
    try:
        model = Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_error_lines(_format_pydantic(exc, marks, display), display)) from None
    loaded = LoadedConfig(model, path.resolve(), marks, display)
    errs = _cross_errors(model, loaded)
    if errs:
        lines = []
        for loc, msg in errs:
            line, col = marks.get(loc, marks.get(loc[:-1], (1, 1)))
            lines.append(f"{display}:{line}:{col}: {dotted(loc)}: {msg}")
        raise ConfigError(_error_lines(lines, display))
    return loaded


def json_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of the config, for editor completion."""
    schema = Config.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def json_schema_text() -> str:
    """The schema as stable, pretty-printed JSON text (ends with a newline)."""
    return json.dumps(json_schema(), indent=2, sort_keys=True) + "\n"
