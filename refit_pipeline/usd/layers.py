"""Author the pipeline's output layers.

Layout (see docs/CLI.md):

- a *task file* per garment x target holding only ``over`` specs with ``points`` and
  ``extent`` time samples, in the garment prim's local space, and the refit's
  convergence record per frame in each prim's ``customData`` (:func:`convergence_custom_data`);
  its ``defaultPrim`` is the garment's root prim;
- an *assembly layer* per garment that references (or payloads) the untouched
  garment asset and carries a variant set, one variant per character. The source
  character's variant is empty (the original); every other variant references its
  task file. A reference inside a variant is stronger than the prim's own reference
  to the asset (LIVRPS), so selecting a variant shows the refit points.

All authoring is Sdf-level inside ``Sdf.ChangeBlock`` on an anonymous layer, then
:func:`export_atomic` writes it to ``name.<pid>@<host>.tmp.<ext>`` and ``os.replace`` s it into
place, so readers never see a half-written file and a re-run writes identical bytes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Vt

from refit_pipeline.errors import OutputError
from refit_pipeline.files import atomic_file
from refit_pipeline.usd.specs import asset_path_from, extent


@dataclass(frozen=True)
class LayerMetadata:
    """Stage metadata copied from the source garment so times and units line up."""

    meters_per_unit: float
    up_axis: str
    time_codes_per_second: float
    frames_per_second: float
    start_time_code: float | None = None
    end_time_code: float | None = None


# {prim path: {time code or None (default value): (n, 3) local-space points}}
PointSamples = dict[str, dict[float | None, np.ndarray]]

# {time code or None (a static garment's default value): RefitResult.convergence() dict}
ConvergenceRecords = dict[float | None, dict]

#: customData key path of the convergence record (``prim.GetCustomDataByKey(CONVERGENCE_KEY)``);
#: USD splits key paths at ":", so it is stored as customData["refit"]["convergence"]
CONVERGENCE_KEY = "refit:convergence"
#: significant digits floats of the record are rounded to (stable bytes, readable usda)
CONVERGENCE_DIGITS = 6


def frame_key(time: float | None) -> str:
    """A time code as a dictionary key: ``"1"``, ``"2.5"``, ``"default"`` (None)."""
    if time is None:
        return "default"
    t = float(time)
    return str(int(t)) if t.is_integer() else repr(t)


def rounded_record(record: dict) -> dict:
    """A convergence record with floats rounded to :data:`CONVERGENCE_DIGITS` significant digits.

    Rounding keeps the bytes identical between re-runs even if the last bits of a
    residual differed, and the values readable in usda.
    """
    out = {}
    for k, v in record.items():
        if isinstance(v, bool):
            out[k] = v
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        else:
            out[k] = float(f"{float(v):.{CONVERGENCE_DIGITS}g}")
    return out


def convergence_custom_data(records: ConvergenceRecords) -> dict[str, dict]:
    """``{frame key: rounded record}`` for every frame of ``records``.

    Parameters
    ----------
    records : {time code or None: dict}
        Per frame the engine's ``RefitResult.convergence()``: ``converged`` (bool),
        ``rounds``, ``refused_rebindings``, ``locked_vertices``, ``transport_fallbacks`` (int), ``residual``,
        ``rebind_residual``, ``tolerance`` (scene units), ``residual_ratio`` (float).
    """
    return {frame_key(t): rounded_record(rec) for t, rec in records.items()}


def _new_layer(ext: str, meta: LayerMetadata) -> Sdf.Layer:
    layer = Sdf.Layer.CreateAnonymous(f"refit.{ext}")
    root = layer.pseudoRoot
    root.SetInfo("metersPerUnit", float(meta.meters_per_unit))
    root.SetInfo("upAxis", meta.up_axis)
    layer.timeCodesPerSecond = float(meta.time_codes_per_second)
    layer.framesPerSecond = float(meta.frames_per_second)
    if meta.start_time_code is not None and meta.end_time_code is not None:
        layer.startTimeCode = float(meta.start_time_code)
        layer.endTimeCode = float(meta.end_time_code)
    return layer


def _author_point_overs(layer: Sdf.Layer, samples: PointSamples,
                        convergence: ConvergenceRecords | None = None) -> None:
    """``over`` specs with points + extent for every prim in ``samples`` (inside a ChangeBlock).

    With ``convergence``, every prim also gets ``customData["refit"]["convergence"]``:
    all prims of one refit (the pieces of a garment, the garments of a layer group)
    share the record, since they were solved together.
    """
    custom = {"refit": {"convergence": convergence_custom_data(convergence)}} if convergence else None
    for prim_path in sorted(samples):
        spec = Sdf.CreatePrimInLayer(layer, Sdf.Path(prim_path))
        if custom is not None:
            spec.SetInfo("customData", custom)
        points_attr = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray)
        extent_attr = Sdf.AttributeSpec(spec, "extent", Sdf.ValueTypeNames.Float3Array)
        for time in sorted(samples[prim_path], key=lambda t: -np.inf if t is None else t):
            pts = np.ascontiguousarray(samples[prim_path][time], dtype=np.float32)
            value = Vt.Vec3fArray.FromNumpy(pts)
            if time is None:
                points_attr.default = value
                extent_attr.default = extent(pts)
            else:
                layer.SetTimeSample(points_attr.path, float(time), value)
                layer.SetTimeSample(extent_attr.path, float(time), extent(pts))


def build_task_layer(samples: PointSamples, meta: LayerMetadata, ext: str = "usdc",
                     convergence: ConvergenceRecords | None = None, skins: dict | None = None,
                     task_file: Path | None = None) -> Sdf.Layer:
    """An anonymous layer with only ``over`` specs holding the refit points and extents.

    Parameters
    ----------
    samples : {prim path: {time: (n, 3) float32 local points}}
    meta : stage metadata copied from the garment.
    ext : file format of the layer (``"usdc"`` or ``"usda"``).
    convergence : {time: convergence record}, optional
        Recorded as each prim's ``customData["refit"]["convergence"][frame key]``
        (:func:`convergence_custom_data`); None writes no record.
    skins : {prim path: usd.skinning.GarmentSkin}, optional
        Skinned output for those prims (:func:`usd.skinning.author_skinned_overs`): rest
        points as defaults, the samples as ``refit:posedPoints``. Needs ``task_file``, the
        layer's final path (the skeleton reference is relative to it).
    """
    layer = _new_layer(ext, meta)
    with Sdf.ChangeBlock():
        root = str(Sdf.Path(sorted(skins)[0]).GetPrefixes()[0]) if skins else None
        _author_refit_overs(layer, samples, convergence, skins, root, task_file)
        # a garment's prims share one root (usd.garment.garment_mesh_prims); naming it keeps the
        # task file a referenceable asset for pxr's validators (StageMetadataChecker)
        if len(layer.rootPrims) == 1:
            layer.defaultPrim = layer.rootPrims[0].name
    return layer


def _author_refit_overs(layer: Sdf.Layer, samples: PointSamples, convergence: ConvergenceRecords | None,
                        skins: dict | None, root_path: str | None, layer_file: Path | None) -> None:
    """The refit's prims (inside a ChangeBlock): point overs, or for the prims in ``skins``
    the skinned garment under ``root_path`` (:func:`usd.skinning.author_skinned_overs`:
    their samples become ``refit:posedPoints``; the skeleton is referenced relative to
    ``layer_file``, the layer's final path) with the convergence record alone here."""
    if not skins:
        _author_point_overs(layer, samples, convergence)
        return
    from refit_pipeline.usd.skinning import author_skinned_overs

    _author_point_overs(layer, {p: v for p, v in samples.items() if p not in skins}, convergence)
    _author_convergence_only(layer, {p: samples[p] for p in samples if p in skins}, convergence)
    author_skinned_overs(layer, root_path, skins, Path(layer_file), samples)


def _author_convergence_only(layer: Sdf.Layer, samples: PointSamples,
                             convergence: ConvergenceRecords | None) -> None:
    if not convergence:
        return
    custom = {"refit": {"convergence": convergence_custom_data(convergence)}}
    for prim_path in sorted(samples):
        Sdf.CreatePrimInLayer(layer, Sdf.Path(prim_path)).SetInfo("customData", custom)


def read_convergence(spec_or_prim) -> dict[str, dict]:
    """``{frame key: record}`` stored on a prim spec (Sdf) or composed prim (Usd); {} if none."""
    if isinstance(spec_or_prim, Sdf.PrimSpec):
        data = spec_or_prim.customData.get("refit", {})
        data = data.get("convergence") if isinstance(data, dict) else None
    else:
        data = spec_or_prim.GetCustomDataByKey(CONVERGENCE_KEY)
    return {str(k): dict(v) for k, v in data.items() if isinstance(v, dict)} if isinstance(data, dict) else {}


@dataclass(frozen=True)
class Variant:
    """One variant of the assembly: ``task_file`` None means the untouched original."""

    name: str
    task_file: Path | None


def build_assembly_layer(out_file: Path, *, root_path: str, garment_file: Path, variant_set: str,
                         variants: list[Variant], default_variant: str, meta: LayerMetadata,
                         arc: str = "reference") -> Sdf.Layer:
    """An anonymous layer that brings in the garment asset and carries the variant set.

    Parameters
    ----------
    out_file : where the layer will be written (asset paths are made relative to it).
    root_path : the garment asset's root prim, e.g. ``/Garment``; the assembly uses the same path.
    arc : ``"reference"`` or ``"payload"`` for the untouched garment asset.
    """
    layer = _new_layer(out_file.suffix.lstrip(".") or "usda", meta)
    path = Sdf.Path(root_path)
    with Sdf.ChangeBlock():
        prim = Sdf.CreatePrimInLayer(layer, path)
        prim.specifier = Sdf.SpecifierDef
        source = asset_path_from(out_file, garment_file)
        if arc == "payload":
            prim.payloadList.Prepend(Sdf.Payload(source, path))
        else:
            prim.referenceList.Prepend(Sdf.Reference(source, path))
        vset = Sdf.VariantSetSpec(prim, variant_set)
        prim.variantSetNameList.Prepend(variant_set)
        for v in variants:
            vspec = Sdf.VariantSpec(vset, v.name)
            if v.task_file is not None:
                vspec.primSpec.referenceList.Prepend(Sdf.Reference(asset_path_from(out_file, v.task_file), path))
        prim.variantSelections[variant_set] = default_variant
        if len(path.GetPrefixes()) == 1:
            layer.defaultPrim = path.name
    return layer


def build_refit_layer(out_file: Path, *, root_path: str, garment_file: Path, samples: PointSamples,
                      meta: LayerMetadata, convergence: ConvergenceRecords | None = None,
                      skins: dict | None = None) -> Sdf.Layer:
    """One-off output: the garment asset referenced at its own path, refit points authored over it
    (with the convergence record per frame in each mesh prim's customData, as in task files);
    with ``skins`` ({prim path: GarmentSkin}) those prims are skinned as in task files."""
    layer = _new_layer(out_file.suffix.lstrip(".") or "usda", meta)
    path = Sdf.Path(root_path)
    with Sdf.ChangeBlock():
        prim = Sdf.CreatePrimInLayer(layer, path)
        prim.specifier = Sdf.SpecifierDef
        prim.referenceList.Prepend(Sdf.Reference(asset_path_from(out_file, garment_file), path))
        _author_refit_overs(layer, samples, convergence, skins, root_path, out_file)
        prim.specifier = Sdf.SpecifierDef  # the skinned overs set the root's type only
        if len(path.GetPrefixes()) == 1:
            layer.defaultPrim = path.name
    return layer


def variant_selection_layer(root_path: str, variant_set: str, variant: str) -> Sdf.Layer:
    """An anonymous layer selecting ``variant`` on ``root_path``: use it as a stage's session
    layer to read one character's refit from an assembly without changing anything on disk."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    spec = Sdf.CreatePrimInLayer(layer, root_path)
    spec.specifier = Sdf.SpecifierOver
    spec.variantSelections[variant_set] = variant
    return layer


def export_atomic(layer: Sdf.Layer, path: str | os.PathLike) -> Path:
    """Write ``layer`` to ``path`` atomically.

    Exports to ``<stem>.<pid>@<host>.tmp<suffix>`` (a real extension so the right file format
    is chosen) in the same directory, then ``os.replace`` s it over ``path``. On any
    failure the temporary file is removed and ``path`` is untouched.

    Raises
    ------
    OutputError
        The file cannot be written (full disk, read-only folder, a directory in the
        way); the message names ``path``.
    """
    from pxr import Tf

    from refit_pipeline.usd.stage import usd_error_text

    path = Path(path)
    with atomic_file(path, keep_suffix=True) as tmp:
        try:
            with Tf.DiagnosticTrap() as trap:  # USD reports a failed write as errors, not an exception
                ok = layer.Export(str(tmp))
                problems = [usd_error_text(d.commentary) for d in trap.GetErrors()]
                trap.Clear()
        except Tf.ErrorException as exc:
            ok, problems = False, [usd_error_text(exc)]
        if not ok:
            raise OutputError(f"cannot write {path}: USD export failed"
                              + (f": {problems[0]}" if problems else ""))
    return path
