"""Open source stages safely and describe their units.

Every source layer is locked as soon as it is opened (``SetPermissionToSave(False)``,
``SetPermissionToEdit(False)``), so no code path in the pipeline can modify an input
asset, even by accident.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom

from refit_pipeline.errors import InputError
from refit_pipeline.faults import READ_FAULT_ENV, inject_failure
from refit_pipeline.text import one_line

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StageUnits:
    """Linear unit and up axis of a stage (after USD's fallbacks: 0.01 m and Y)."""

    meters_per_unit: float
    up_axis: str  # "Y" or "Z"


def lock_layers(stage: Usd.Stage) -> None:
    """Forbid editing and saving every layer the stage uses (sublayers, references, ...)."""
    for layer in stage.GetUsedLayers():
        layer.SetPermissionToSave(False)
        layer.SetPermissionToEdit(False)


def open_stage(path: str | os.PathLike, session_layer: Sdf.Layer | None = None) -> Usd.Stage:
    """Open a source stage with all payloads loaded and every used layer locked.

    ``session_layer`` (optional) is opened above the root layer, e.g. a variant selection
    (:func:`refit_pipeline.usd.layers.variant_selection_layer`).

    Raises
    ------
    InputError
        The file is missing or cannot be parsed (message names the file).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    inject_failure(READ_FAULT_ENV, str(path))  # test hook: a crash in the parser, as a malformed file can
    # USD's own warnings (e.g. an unresolved reference) become one log line each that
    # names the stage, instead of multi-line reports on stderr
    with Tf.DiagnosticTrap() as trap:
        try:
            if session_layer is None:
                stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
            else:
                root = Sdf.Layer.FindOrOpen(str(path))
                stage = Usd.Stage.Open(root, session_layer, Usd.Stage.LoadAll) if root else None
        except Tf.ErrorException as exc:
            trap.Clear()
            raise InputError(f"{path}: cannot open USD stage: {usd_error_text(exc)}") from exc
        for diag in list(trap.GetWarnings()) + list(trap.GetErrors()):
            log.warning("%s: USD: %s", path, usd_error_text(diag.commentary))
        trap.Clear()
    if stage is None:
        raise InputError(f"{path}: cannot open USD stage")
    lock_layers(stage)
    return stage



@contextlib.contextmanager
def usd_read_errors(path: str | os.PathLike):
    """Turn a USD error raised while reading ``path``'s data into an :class:`InputError` naming it.

    Crate files load values lazily, so a damaged compressed array (``TfFastCompression``)
    surfaces at ``Get()`` time, not at open: it is a bad asset (exit 3) like a truncated
    or unparsable file, not an internal error a farm would retry.
    """
    try:
        yield
    except Tf.ErrorException as exc:
        raise InputError(f"{path}: cannot read USD data (damaged file?): {usd_error_text(exc)}") from None


_TF_ERROR = re.compile(r"Error in '[^']*' at line \d+ in file \S+ : '(.*?)'(?= Error in '|$)")


def usd_error_text(exc: BaseException | str) -> str:
    """One line of a USD error: the first commentary, without Tf's C++ function and file."""
    text = one_line(exc)
    m = _TF_ERROR.search(text)
    return (m.group(1) if m else text)[:300]


def stage_units(stage: Usd.Stage) -> StageUnits:
    """Units of ``stage``; missing metadata takes USD's fallbacks (0.01, "Y")."""
    return StageUnits(float(UsdGeom.GetStageMetersPerUnit(stage)), str(UsdGeom.GetStageUpAxis(stage)))


def get_prim(stage: Usd.Stage, prim_path: str) -> Usd.Prim:
    """The prim at ``prim_path``, or an :class:`InputError` naming file and prim."""
    if not Sdf.Path.IsValidPathString(prim_path) or not Sdf.Path(prim_path).IsAbsolutePath():
        raise InputError(f"{stage_file(stage)}: invalid prim path {prim_path!r}")
    prim = stage.GetPrimAtPath(prim_path)
    if not prim or not prim.IsValid():
        raise InputError(f"{stage_file(stage)}: no prim at {prim_path}; {_prims_near(stage, Sdf.Path(prim_path))}")
    return prim


def _prims_near(stage: Usd.Stage, path: Sdf.Path, most: int = 6) -> str:
    """What the stage holds around a missing ``path``: its nearest existing ancestor's children
    and the first Mesh prims (to pick the right path from)."""
    from pxr import UsdGeom  # noqa: PLC0415

    anc = path.GetParentPath()
    while anc != Sdf.Path.absoluteRootPath and not stage.GetPrimAtPath(anc):
        anc = anc.GetParentPath()
    parent = stage.GetPrimAtPath(anc) if anc != Sdf.Path.absoluteRootPath else stage.GetPseudoRoot()
    kids = [str(c.GetPath()) for c in parent.GetAllChildren()]
    meshes = []
    for p in stage.Traverse():
        if p.IsA(UsdGeom.Mesh):
            meshes.append(str(p.GetPath()))
            if len(meshes) > most:
                break

    def listed(paths):
        return ", ".join(paths[:most]) + (", ..." if len(paths) > most else "")

    where = "the stage's root" if parent.IsPseudoRoot() else str(anc)
    text = f"{where} holds {listed(kids)}" if kids else f"{where} holds no prims"
    return text + (f"; Mesh prims: {listed(meshes)}" if meshes else "; no Mesh prims")


def stage_file(stage: Usd.Stage) -> str:
    """Path of the stage's root layer as given when opened."""
    layer = stage.GetRootLayer()
    return layer.realPath or layer.identifier


# Rotation taking Z-up coordinates to Y-up coordinates (x, y, z) -> (x, z, -y), and back.
_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def conversion_matrix(src: StageUnits, dst: StageUnits) -> np.ndarray:
    """3x3 matrix taking row-vector points in ``src`` units/axis to ``dst``.

    Use as ``points @ M``. Scale is ``src.meters_per_unit / dst.meters_per_unit``.

    Returns
    -------
    (3, 3) float64
    """
    m = np.eye(3) * (src.meters_per_unit / dst.meters_per_unit)
    if src.up_axis != dst.up_axis:
        # Row vectors: p_y = p_z @ R^T where R maps column vectors Z-up -> Y-up.
        rot = _Z_TO_Y.T if (src.up_axis, dst.up_axis) == ("Z", "Y") else _Z_TO_Y
        m = m @ rot
    return m


def units_differ(a: StageUnits, b: StageUnits) -> bool:
    """True when converting between ``a`` and ``b`` is not the identity."""
    return a.up_axis != b.up_axis or not np.isclose(a.meters_per_unit, b.meters_per_unit, rtol=1e-9)
