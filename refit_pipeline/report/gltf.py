"""Meshes for the report's 3D views: binary glTF 2.0, and the script files that carry them.

One glb holds one topology (a body's or a garment's) in several shapes (the frames), which
share one index accessor: ``mesh i`` / ``node i`` is shape i, named as given. Positions are
quantised to 16 bits per axis over the shapes' common box (``KHR_mesh_quantization``; the
node's translation and scale undo it, so any glTF reader places them right): the error is
at most 1/131070 of the box per axis (0.02 mm on a 2 m body). Colours, where given, are
``COLOR_0`` as normalised bytes.

A page opened from disk (``file://``) may not fetch files, but it may load scripts: a
payload is a script that hands ``refitViewer.receive`` the gzipped glb in base64, so the
viewer loads each mesh on demand and the folder still works offline
(:func:`payload_script`, :func:`read_payload`). No pxr here.
"""

from __future__ import annotations

import base64
import gzip
import json
import re
import struct
from dataclasses import dataclass

import numpy as np

__all__ = ["Shape", "glb", "read_glb", "payload_script", "read_payload"]

_UNSIGNED_BYTE, _UNSIGNED_SHORT, _UNSIGNED_INT, _FLOAT = 5121, 5123, 5125, 5126
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_QUANT = 65535.0


@dataclass
class Shape:
    """One shape of a topology.

    Attributes
    ----------
    name : str
        Node and mesh name (the viewer looks shapes up by it: ``"frame 1"``).
    points : (n, 3) float
    colors : (n, 3) float in [0, 1], optional
        Per-vertex colours (a heat map).
    """

    name: str
    points: np.ndarray
    colors: np.ndarray | None = None


def _pad4(b: bytes, fill: bytes = b"\0") -> bytes:
    return b + fill * (-len(b) % 4)


def glb(triangles: np.ndarray, shapes: list[Shape], *, generator: str = "refit_pipeline report") -> bytes:
    """Binary glTF of ``shapes`` sharing ``triangles``.

    Parameters
    ----------
    triangles : (m, 3) int
        Vertex indices, shared by every shape.
    shapes : list of Shape
        Each with (n, 3) points for the same n vertices.

    Returns
    -------
    bytes: a valid glb (JSON chunk + one BIN chunk), deterministic for the same input.
    """
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = len(shapes[0].points)
    if any(len(s.points) != n for s in shapes):
        raise ValueError("every shape needs the same number of points")
    tri_min, tri_max = (int(tri.min()), int(tri.max())) if tri.size else (0, 0)
    if tri.size and (tri_min < 0 or tri_max >= n):
        raise ValueError("triangle index out of range")
    points = [np.asarray(s.points, dtype=np.float64).reshape(-1, 3) for s in shapes]
    allp = np.concatenate(points)
    lo, hi = allp.min(0), allp.max(0)
    span = np.where(hi > lo, hi - lo, 1.0)
    blobs, views, accessors = [], [], []

    def add_view(data: bytes, target: int, stride: int | None = None) -> int:
        offset = sum(len(b) for b in blobs)
        blobs.append(_pad4(data))
        view = {"buffer": 0, "byteOffset": offset, "byteLength": len(data), "target": target}
        if stride:
            view["byteStride"] = stride
        views.append(view)
        return len(views) - 1

    index_type, index_dtype = (_UNSIGNED_SHORT, "<u2") if n <= 65535 else (_UNSIGNED_INT, "<u4")
    idx_view = add_view(tri.astype(index_dtype).tobytes(), _ELEMENT_ARRAY_BUFFER)
    accessors.append({"bufferView": idx_view, "componentType": index_type, "count": int(tri.size), "type": "SCALAR",
                      "min": [tri_min], "max": [tri_max]})
    meshes, nodes = [], []
    for s, pts in zip(shapes, points):
        q = np.rint((pts - lo) / span * _QUANT).astype("<u2")
        padded = np.zeros((n, 4), dtype="<u2")  # 8-byte stride: vertex attributes align to 4 bytes
        padded[:, :3] = q
        view = add_view(padded.tobytes(), _ARRAY_BUFFER, stride=8)
        accessors.append({"bufferView": view, "componentType": _UNSIGNED_SHORT, "normalized": True, "count": n,
                          "type": "VEC3", "min": [int(v) for v in q.min(0)], "max": [int(v) for v in q.max(0)]})
        attributes = {"POSITION": len(accessors) - 1}
        if s.colors is not None:
            rgb = np.clip(np.rint(np.asarray(s.colors, dtype=np.float64).reshape(n, 3) * 255), 0, 255)
            rgba = np.full((n, 4), 255, dtype=np.uint8)
            rgba[:, :3] = rgb
            view = add_view(rgba.tobytes(), _ARRAY_BUFFER, stride=4)
            accessors.append({"bufferView": view, "componentType": _UNSIGNED_BYTE, "normalized": True, "count": n,
                              "type": "VEC4"})
            attributes["COLOR_0"] = len(accessors) - 1
        meshes.append({"name": s.name, "primitives": [{"attributes": attributes, "indices": 0, "mode": 4}]})
        nodes.append({"name": s.name, "mesh": len(meshes) - 1, "translation": [float(v) for v in lo],
                      "scale": [float(v) for v in span]})
    binary = b"".join(blobs)
    doc = {"asset": {"version": "2.0", "generator": generator},
           "extensionsUsed": ["KHR_mesh_quantization"], "extensionsRequired": ["KHR_mesh_quantization"],
           "scene": 0, "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes, "meshes": meshes,
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(binary)}]}
    js = _pad4(json.dumps(doc, separators=(",", ":"), sort_keys=True).encode(), b" ")
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(binary), b"BIN\0") + binary)


def read_glb(data: bytes) -> tuple[np.ndarray, dict[str, Shape]]:
    """((m, 3) int triangles, {name: Shape}) of a glb written by :func:`glb` (positions dequantised)."""
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or total != len(data):
        raise ValueError("not a glTF 2.0 binary")
    jlen, _ = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20:20 + jlen])
    blen, _ = struct.unpack_from("<I4s", data, 20 + jlen)
    binary = data[28 + jlen:28 + jlen + blen]

    def array(i: int) -> np.ndarray:
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc["type"]]
        dtype = {_UNSIGNED_BYTE: "<u1", _UNSIGNED_SHORT: "<u2", _UNSIGNED_INT: "<u4", _FLOAT: "<f4"}[acc["componentType"]]
        item = np.dtype(dtype).itemsize
        stride = view.get("byteStride", item * width) // item
        raw = np.frombuffer(binary, dtype=dtype, count=acc["count"] * stride,
                            offset=view["byteOffset"] + acc.get("byteOffset", 0))
        return raw.reshape(acc["count"], stride)[:, :width] if width > 1 or stride > 1 else raw

    triangles, shapes = None, {}
    for node in doc["nodes"]:
        prim = doc["meshes"][node["mesh"]]["primitives"][0]
        if triangles is None:  # every shape shares the one index accessor
            triangles = array(prim["indices"]).reshape(-1, 3).astype(np.int64)
        q = array(prim["attributes"]["POSITION"]).astype(np.float64) / _QUANT
        points = q * np.asarray(node["scale"]) + np.asarray(node["translation"])
        colors = None
        if "COLOR_0" in prim["attributes"]:
            colors = array(prim["attributes"]["COLOR_0"])[:, :3].astype(np.float64) / 255.0
        shapes[node["name"]] = Shape(node["name"], points, colors)
    return triangles, shapes


def payload_script(key: str, data: bytes) -> str:
    """The script text that hands the viewer ``data`` (a glb) under ``key`` (its path in the report)."""
    packed = base64.b64encode(gzip.compress(data, compresslevel=9, mtime=0)).decode("ascii")
    return f"refitViewer.receive({json.dumps(key)},\"{packed}\");\n"


_PAYLOAD = re.compile(r'^refitViewer\.receive\(("(?:[^"\\]|\\.)*"),"([A-Za-z0-9+/=]*)"\);\s*$')


def read_payload(text: str) -> tuple[str, bytes]:
    """(key, glb bytes) of a payload script (to take a report's meshes into another glTF tool)."""
    m = _PAYLOAD.match(text)
    if not m:
        raise ValueError("not a refit report mesh payload")
    return json.loads(m.group(1)), gzip.decompress(base64.b64decode(m.group(2)))
