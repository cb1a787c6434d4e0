"""Small helpers for authoring Sdf specs, shared by the layer writers (:mod:`.layers`,
:mod:`.skinning`): asset paths anchored to the layer that holds them, extents."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Vt


def asset_path_from(layer_file: Path, target: Path) -> str:
    """``target`` as an asset path relative to the directory of ``layer_file``.

    Always starts with ``./`` or ``../`` so Ar anchors it to the layer, never to a search path.
    """
    rel = os.path.relpath(Path(target).resolve(), Path(layer_file).resolve().parent).replace(os.sep, "/")
    return rel if rel.startswith("../") else f"./{rel}"


def extent(points: np.ndarray) -> Vt.Vec3fArray:
    """The ``extent`` of ``points`` ((n, 3)), as float32 (min, max) corners."""
    p = points.astype(np.float32)
    return Vt.Vec3fArray.FromNumpy(np.stack([p.min(axis=0), p.max(axis=0)]))
