"""Authoring: task files, assembly variant sets, atomic and reproducible writes."""

from __future__ import annotations

import os

import numpy as np
import pytest
from pxr import Sdf, Usd

from refit_pipeline.usd.layers import (
    LayerMetadata,
    Variant,
    asset_path_from,
    build_assembly_layer,
    build_refit_layer,
    build_task_layer,
    export_atomic,
)
from synthetic_stages import garment_points, write_garment
from usd_diagnostics import no_diagnostics

META = LayerMetadata(0.01, "Y", 24.0, 24.0, 1.0, 3.0)


def _samples(scale=1.1):
    return {"/Garment/Tshirt": {float(f): (garment_points(f) * scale).astype(np.float32) for f in (1, 2, 3)}}


def _points(stage, t):
    return np.asarray(stage.GetPrimAtPath("/Garment/Tshirt").GetAttribute("points").Get(t))


def test_task_layer_holds_only_overs_with_points_and_extent(tmp_path):
    path = export_atomic(build_task_layer(_samples(), META), tmp_path / "t.usdc")
    layer = Sdf.Layer.FindOrOpen(str(path))
    specs = []
    layer.Traverse("/", lambda p: specs.append(p))
    prims = [p for p in specs if p.IsPrimPath()]
    assert {str(p) for p in prims} == {"/Garment", "/Garment/Tshirt"}
    for p in prims:
        assert layer.GetPrimAtPath(p).specifier == Sdf.SpecifierOver
    assert set(layer.GetPrimAtPath("/Garment/Tshirt").properties.keys()) == {"points", "extent"}
    assert layer.ListTimeSamplesForPath("/Garment/Tshirt.points") == [1.0, 2.0, 3.0]
    ext = np.asarray(layer.QueryTimeSample("/Garment/Tshirt.extent", 2.0))
    pts = _samples()["/Garment/Tshirt"][2.0]
    np.testing.assert_allclose(ext, [pts.min(0), pts.max(0)])
    assert layer.pseudoRoot.GetInfo("metersPerUnit") == 0.01 and layer.timeCodesPerSecond == 24


def test_assembly_variants_switch_between_original_and_refit(tmp_path):
    garment = write_garment(tmp_path / "assets" / "shirt.usdc", name="Tshirt")
    task = export_atomic(build_task_layer(_samples(1.1), META), tmp_path / "out/tasks/shirt/wide.usdc")
    out = tmp_path / "out/garments/shirt.usda"
    layer = build_assembly_layer(out, root_path="/Garment", garment_file=garment, variant_set="fit",
                                 variants=[Variant("base", None), Variant("wide", task)],
                                 default_variant="base", meta=META)
    export_atomic(layer, out)
    text = out.read_text()
    assert "@../../assets/shirt.usdc@</Garment>" in text and "@../tasks/shirt/wide.usdc@</Garment>" in text
    with no_diagnostics():
        stage = Usd.Stage.Open(str(out))
    vset = stage.GetPrimAtPath("/Garment").GetVariantSets().GetVariantSet("fit")
    assert vset.GetVariantNames() == ["base", "wide"] and vset.GetVariantSelection() == "base"
    np.testing.assert_allclose(_points(stage, 2), garment_points(2), atol=1e-5)
    vset.SetVariantSelection("wide")
    np.testing.assert_allclose(_points(stage, 2), garment_points(2) * 1.1, atol=1e-4)
    mesh = stage.GetPrimAtPath("/Garment/Tshirt")
    assert mesh.GetTypeName() == "Mesh"  # the untouched asset still supplies everything else
    assert mesh.GetAttribute("primvars:st").HasValue()
    assert mesh.GetAttribute("points").GetTimeSamples() == [1.0, 2.0, 3.0]


def test_assembly_with_payload_arc(tmp_path):
    garment = write_garment(tmp_path / "shirt.usda", name="Tshirt")
    task = export_atomic(build_task_layer(_samples(0.9), META), tmp_path / "t.usdc")
    out = tmp_path / "a.usda"
    export_atomic(build_assembly_layer(out, root_path="/Garment", garment_file=garment, variant_set="fit",
                                       variants=[Variant("base", None), Variant("small", task)],
                                       default_variant="small", meta=META, arc="payload"), out)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath("/Garment").HasAuthoredPayloads()
    np.testing.assert_allclose(_points(stage, 3), garment_points(3) * 0.9, atol=1e-4)


def test_refit_layer_authors_points_over_referenced_asset(tmp_path):
    garment = write_garment(tmp_path / "shirt.usdc", name="Tshirt")
    out = tmp_path / "one.usda"
    export_atomic(build_refit_layer(out, root_path="/Garment", garment_file=garment, samples=_samples(1.2),
                                    meta=META), out)
    stage = Usd.Stage.Open(str(out))
    np.testing.assert_allclose(_points(stage, 1), garment_points(1) * 1.2, atol=1e-4)


def test_export_is_byte_identical_and_atomic(tmp_path):
    a = export_atomic(build_task_layer(_samples(), META), tmp_path / "a.usdc")
    b = export_atomic(build_task_layer(_samples(), META), tmp_path / "b.usdc")
    assert a.read_bytes() == b.read_bytes()
    # a failed replace (target is a directory) leaves no temporary file behind
    (tmp_path / "dir.usdc").mkdir()
    with pytest.raises(OSError):
        export_atomic(build_task_layer(_samples(), META), tmp_path / "dir.usdc")
    assert not [p for p in os.listdir(tmp_path) if ".tmp" in p]


def test_asset_paths_are_anchored(tmp_path):
    assert asset_path_from(tmp_path / "out/a.usda", tmp_path / "out/t/x.usdc") == "./t/x.usdc"
    assert asset_path_from(tmp_path / "out/a.usda", tmp_path / "g.usdc") == "../g.usdc"
