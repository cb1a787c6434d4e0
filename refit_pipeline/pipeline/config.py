"""The batch configuration: pydantic models, YAML loading with line numbers, JSON Schema.

A config is validated on load. Every error names the file, line, column and key::

    configs/sample.yaml:14:5: garments.tshirt.tightnes: unknown key (extra inputs are not permitted)

Unknown keys are errors (``extra="forbid"`` on every model). Paths inside a config are
relative to the config file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from refit_pipeline.errors import ConfigError
from refit_pipeline.pipeline.frame_ranges import parse_frames
from refit_pipeline.pipeline.solver_defaults import SOLVER_DEFAULTS

SCHEMA_VERSION = 1

Name = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$",
                            description="An identifier: letters, digits and _, not starting with a digit. "
                                        "Used as a variant name and in file names.")]
PrimPath = Annotated[str, Field(pattern=r"^/", description="An absolute USD prim path, e.g. /Character/Body.")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CharacterSpec(_Strict):
    """A character: the stage holding its body and the body prim."""

    stage: str = Field(description="USD stage file, relative to the config file.")
    prim: PrimPath | None = Field(
        None, description="Body Mesh, or a prim (e.g. a UsdSkel SkelRoot) with exactly one Mesh "
                          "under it. Default: the stage's defaultPrim.")


class TightnessSpec(_Strict):
    """Per-vertex tightness weights: (primvar value or default) x subset multiplier."""

    default: float = Field(1.0, gt=0, description="Weight where no primvar value applies (1 = as modelled).")
    primvar: str | None = Field(
        None, description="Vertex (or constant) float primvar holding per-vertex weights, without the "
                          "'primvars:' prefix, e.g. 'refit:tightness'. Meshes without it use `default`.")
    subset_family: str | None = Field(
        None, description="GeomSubset family whose subsets `subsets` names (default: any family).")
    subsets: dict[str, Annotated[float, Field(gt=0)]] = Field(
        default_factory=dict, description="Multiplier per GeomSubset name; a vertex in several listed "
                                          "subsets takes the largest multiplier.")


class SeamSpec(_Strict):
    """Seam handling: UV panel boundaries keep their shape."""

    enabled: bool = Field(True, description="Use UV islands as sewing panels.")
    uv: str = Field("st", description="Texture-coordinate primvar name (faceVarying or vertex).")


#: default posed-agreement gate of skinned refits, % of body height (docs/CONFIG.md#quality)
SKIN_AGREEMENT_P95_DEFAULT = 2.0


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


class GarmentSpec(_Strict):
    """A garment: its stage, mesh prim(s), the character it was modelled on, and refit settings."""

    stage: str = Field(description="USD stage file, relative to the config file.")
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
    clearance: Optional[float] = Field(
        None, gt=0, description="Clearance of that post-pass in scene units (default 0.15% of the target "
        "body's bounding-box diagonal, about 3 mm on a 1.8 m character).")
    relax_length: Optional[float] = Field(
        None, gt=0, description="Length over which the relaxation smooths the warp at tightness 1, as a "
        "fraction of the source body's bounding-box diagonal (default: the engine's, "
        "RefitOptions.relax_length).")
    normal_tightness: Optional[float] = Field(
        None, ge=1, description="Tightness across the body relative to along it: the garment keeps its gap to "
        "the body over a length normal_tightness^(-1/4) times the relaxation length (default: the engine's, "
        "RefitOptions.normal_tightness; 1: the same both ways).")


class SkinTransferSpec(_Strict):
    """Weight transfer options of skinned output (geometry.skinning.TransferOptions)."""

    distance_ratio: float = Field(0.05, gt=0, description="Match radius as a fraction of the target body's "
                                  "bounding-box diagonal: closer garment vertices take the body's weights.")
    max_angle_deg: float = Field(30.0, gt=0, le=90, description="Largest angle between a garment vertex's "
                                 "normal line and the body normal for a match (flipped normals accepted).")
    max_influences: Optional[int] = Field(None, ge=1, le=64, description="Joint influences kept per garment "
                                          "vertex (default: the body's own elementSize).")


class OutputSpec(_Strict):
    """Where and how results are written."""

    directory: str = Field("refit_output", description="Output directory, relative to the config file.")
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

    def __init__(self, model: Config, path: Path):
        self.model = model
        self.path = path
        self.base_dir = path.parent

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


# -- YAML with source marks ---------------------------------------------------------------------

Loc = tuple[Any, ...]


class _Marks(dict):
    """{key path tuple: (line, column)} (1-based) for every mapping key and sequence item."""


def _compose(text: str, filename: str) -> tuple[Any, _Marks]:
    try:
        loader = yaml.SafeLoader(text)
    except yaml.reader.ReaderError as exc:  # a control character: checked before parsing starts
        line = text.count("\n", 0, exc.position) + 1
        col = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        raise ConfigError(f"{filename}:{line}:{col}: invalid YAML: unacceptable character "
                          f"#x{exc.character:04x}") from None
    marks = _Marks()
    try:
        node = loader.get_single_node()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{filename}:{mark.line + 1}:{mark.column + 1}" if mark else filename
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: invalid YAML: {problem}") from None
    finally:
        loader.dispose()
    if node is None:
        raise ConfigError(f"{filename}: empty config")

    def build(n: yaml.Node, path: Loc) -> Any:
        marks.setdefault(path, (n.start_mark.line + 1, n.start_mark.column + 1))
        if isinstance(n, yaml.MappingNode):
            loader.flatten_mapping(n)  # YAML merge keys (<<)
            out: dict[Any, Any] = {}
            for k, v in n.value:
                key = loader.construct_object(k, deep=True)
                if not isinstance(key, (str, int, float, bool)) or key is None:
                    raise ConfigError(f"{filename}:{k.start_mark.line + 1}:{k.start_mark.column + 1}: "
                                      "mapping keys must be scalars")
                if key in out:
                    raise ConfigError(f"{filename}:{k.start_mark.line + 1}:{k.start_mark.column + 1}: "
                                      f"{_dotted(path + (key,))}: duplicate key")
                marks[path + (key,)] = (k.start_mark.line + 1, k.start_mark.column + 1)
                out[key] = build(v, path + (key,))
            return out
        if isinstance(n, yaml.SequenceNode):
            return [build(v, path + (i,)) for i, v in enumerate(n.value)]
        try:
            return loader.construct_object(n, deep=True)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{filename}:{n.start_mark.line + 1}: {_dotted(path)}: {exc}") from None

    return build(node, ()), marks


def _dotted(loc: Loc) -> str:
    parts: list[str] = []
    for seg in loc:
        if isinstance(seg, int):
            parts.append(f"[{seg}]")
        else:
            parts.append(("." if parts else "") + str(seg))
    return "".join(parts) or "<root>"


def _locate(loc: Loc, marks: _Marks, missing: bool) -> tuple[Loc, tuple[int, int]]:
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


def _format_pydantic(exc: ValidationError, marks: _Marks, filename: str) -> list[str]:
    grouped: dict[Loc, tuple[tuple[int, int], list[str]]] = {}
    for err in exc.errors():
        missing = err["type"] == "missing"
        path, pos = _locate(tuple(err["loc"]), marks, missing)
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif missing:
            msg = "required key is missing"
        else:
            msg = err["msg"].removeprefix("Value error, ")
        entry = grouped.setdefault(path, (pos, []))
        if msg not in entry[1]:
            entry[1].append(msg)
    lines = [f"{filename}:{pos[0]}:{pos[1]}: {_dotted(path)}: {'; or '.join(msgs)}"
             for path, (pos, msgs) in sorted(grouped.items(), key=lambda kv: kv[1][0])]
    return lines


def _cross_errors(cfg: Config, loaded: LoadedConfig) -> list[tuple[Loc, str]]:
    """Checks that need the whole config: names that must refer to characters, groups, files."""
    errs: list[tuple[Loc, str]] = []
    chars = cfg.characters
    for name, c in chars.items():
        if not loaded.resolve(c.stage).is_file():
            errs.append((("characters", name, "stage"), f"file not found: {loaded.resolve(c.stage)}"))
    for name, g in cfg.garments.items():
        if not loaded.resolve(g.stage).is_file():
            errs.append((("garments", name, "stage"), f"file not found: {loaded.resolve(g.stage)}"))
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
    return errs


def load_config(path: str | Path) -> LoadedConfig:
    """Read and validate a YAML config.

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML, or schema violations; the message has one line
        per problem, each ``file:line:col: key.path: what is wrong``.
    """
    path = Path(path)
    display = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{display}: cannot read config: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        line = exc.object[:exc.start].count(b"\n") + 1
        raise ConfigError(f"{display}:{line}: cannot read config: not UTF-8 text "
                          f"(byte 0x{exc.object[exc.start]:02x})") from None
    data, marks = _compose(text, display)
    if not isinstance(data, dict):
        raise ConfigError(f"{display}:1:1: the config must be a mapping of keys")
    if "version" in data and data["version"] != SCHEMA_VERSION:
        line, col = marks[("version",)]
        raise ConfigError(f"{display}:{line}:{col}: version: unsupported config version "
                          f"{data['version']!r} (this tool reads version {SCHEMA_VERSION})")
    try:
        model = Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError("\n".join(_format_pydantic(exc, marks, display))) from None
    loaded = LoadedConfig(model, path.resolve())
    errs = _cross_errors(model, loaded)
    if errs:
        lines = []
        for loc, msg in errs:
            line, col = marks.get(loc, marks.get(loc[:-1], (1, 1)))
            lines.append(f"{display}:{line}:{col}: {_dotted(loc)}: {msg}")
        raise ConfigError("\n".join(lines))
    return loaded


def json_schema() -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of the config, for editor completion."""
    schema = Config.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def json_schema_text() -> str:
    """The schema as stable, pretty-printed JSON text (ends with a newline)."""
    return json.dumps(json_schema(), indent=2, sort_keys=True) + "\n"
