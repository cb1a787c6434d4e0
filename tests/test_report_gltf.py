"""The report's 3D meshes: binary glTF that round-trips, and the payload scripts that carry it."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from refit_pipeline.report.gltf import Shape, glb, payload_script, read_glb, read_payload


def _doc(data: bytes) -> dict:
    (jlen,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + jlen])


def test_a_glb_round_trips_its_triangles_exactly_and_its_points_within_the_quantisation():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 3)) * [40.0, 90.0, 20.0]
    triangles = rng.integers(0, 200, size=(300, 3))
    colors = rng.uniform(size=(200, 3))
    data = glb(triangles, [Shape("frame 1", points, colors), Shape("frame 2", points * 1.1)])
    back_tri, shapes = read_glb(data)
    assert np.array_equal(back_tri, triangles)
    span = np.ptp(np.concatenate([points, points * 1.1]), axis=0)
    for name, expect in (("frame 1", points), ("frame 2", points * 1.1)):
        assert np.all(np.abs(shapes[name].points - expect) <= span / 131070 * 1.0001)
    assert np.abs(shapes["frame 1"].colors - colors).max() <= 0.5 / 255 + 1e-12
    assert shapes["frame 2"].colors is None


def test_a_glb_is_glTF_2_with_quantised_positions_declared_and_4_byte_aligned_views():
    data = glb(np.array([[0, 1, 2]]), [Shape("a", np.eye(3), np.eye(3))])
    assert data[:4] == b"glTF" and struct.unpack_from("<II", data, 4) == (2, len(data))
    doc = _doc(data)
    assert doc["asset"]["version"] == "2.0"
    assert doc["extensionsRequired"] == ["KHR_mesh_quantization"]
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and view.get("byteStride", 4) % 4 == 0
    position = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert position["componentType"] == 5123 and position["normalized"] and position["min"] == [0, 0, 0]
    assert position["max"] == [65535, 65535, 65535]


def test_a_mesh_of_more_than_65535_vertices_gets_32_bit_indices():
    n = 70_000
    points = np.stack([np.arange(n), np.zeros(n), np.zeros(n)], 1).astype(float)
    triangles = np.array([[0, n // 2, n - 1]])
    data = glb(triangles, [Shape("big", points)])
    assert _doc(data)["accessors"][0]["componentType"] == 5125
    assert np.array_equal(read_glb(data)[0], triangles)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="same number of points"):
        glb(np.array([[0, 1, 2]]), [Shape("a", np.zeros((3, 3))), Shape("b", np.zeros((4, 3)))])
    with pytest.raises(ValueError, match="out of range"):
        glb(np.array([[0, 1, 3]]), [Shape("a", np.zeros((3, 3)))])


def test_a_payload_script_carries_the_glb_and_is_the_same_bytes_every_time():
    data = glb(np.array([[0, 1, 2]]), [Shape("a", np.eye(3))])
    script = payload_script("3d/shirt/wide.js", data)
    assert script == payload_script("3d/shirt/wide.js", data)  # gzip without a timestamp
    assert script.startswith('refitViewer.receive("3d/shirt/wide.js",')
    assert read_payload(script) == ("3d/shirt/wide.js", data)
    with pytest.raises(ValueError):
        read_payload("alert(1)")
