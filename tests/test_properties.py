"""Property-based tests (hypothesis) for the config loader, the frame parser and the mesh checks,
and numerical stress of the geometry core (coincident vertices, flat and sliver stencils,
huge and tiny coordinates).

``max_examples`` is kept modest and ``deadline=None`` (a shared 2-core CI box): together
these take a few seconds.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from refit_pipeline import RefitOptions, refit
from refit_pipeline.errors import ConfigError, InputError
from refit_pipeline.geometry.affine import affine_projectors
from refit_pipeline.pipeline.config import load_config
from refit_pipeline.pipeline.frame_ranges import MAX_FRAMES, format_frames, parse_frames
from refit_pipeline.validate.checks import (
    degenerate_faces,
    edge_face_counts,
    face_areas,
    nonfinite_points,
    nonmanifold_edges,
    topology_problems,
)

from geometry_fixtures import band_garment, body_sphere

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
SLOWER = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

# -- frame expressions ----------------------------------------------------------------------------

frame = st.integers(-500, 500)


@st.composite
def frame_items(draw):
    """One item of a frame expression and the frames it means (the oracle)."""
    a = draw(frame)
    kind = draw(st.sampled_from(["single", "range", "step"]))
    if kind == "single":
        return str(a), {a}
    b = draw(st.integers(a, a + 300))
    if kind == "range":
        return f"{a}-{b}", set(range(a, b + 1))
    s = draw(st.integers(1, 50))
    return f"{a}-{b}:{s}", set(range(a, b + 1, s))


@FAST
@given(st.lists(frame_items(), min_size=1, max_size=8), st.sampled_from(["", " "]))
def test_frame_expressions_mean_what_they_say(items, pad):
    expr = ",".join(f"{pad}{text}{pad}" for text, _ in items)
    frames = parse_frames(expr)
    expected = set().union(*(f for _, f in items))
    assert frames == tuple(sorted(expected))  # sorted, unique, exactly the frames meant
    assert min(frames) >= min(min(f) for _, f in items) and max(frames) <= max(max(f) for _, f in items)
    assert parse_frames(format_frames(frames)) == frames  # format is the inverse, for logs and farm ids


@FAST
@given(st.text(max_size=30))
def test_garbage_frame_expressions_are_config_errors(text):
    try:
        frames = parse_frames(text)
    except ConfigError as exc:
        assert str(exc).startswith("frames: ")
        assert "\n" not in str(exc)
        return
    assert frames is None or (list(frames) == sorted(set(frames)) and len(frames) <= MAX_FRAMES)


@FAST
@given(frame, st.integers(MAX_FRAMES, 10 * MAX_FRAMES))
def test_frame_selections_are_bounded(a, span):
    with pytest.raises(ConfigError, match="more than"):
        parse_frames(f"{a}-{a + span}")


# -- config loader --------------------------------------------------------------------------------

name = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True)
positive = st.floats(0.01, 100, allow_nan=False)


@st.composite
def valid_configs(draw):
    """A config dict that must load, plus the stage files it names."""
    chars = draw(st.lists(name, min_size=2, max_size=4, unique=True))
    garments = draw(st.lists(name.filter(lambda n: n not in chars), min_size=1, max_size=3, unique=True))
    cfg = {"version": 1, "characters": {}, "garments": {}}
    for c in chars:
        spec = {"stage": f"chars/{c}.usda"}
        if draw(st.booleans()):
            spec["prim"] = "/" + draw(name)
        cfg["characters"][c] = spec
    for g in garments:
        source = draw(st.sampled_from(chars))
        spec = {"stage": f"garments/{g}.usdc", "source": source}
        others = [c for c in chars if c != source]
        if draw(st.booleans()):
            spec["targets"] = draw(st.lists(st.sampled_from(others), min_size=1, unique=True))
        if draw(st.booleans()):
            spec["tightness"] = draw(positive) if draw(st.booleans()) else {
                "default": draw(positive), "subsets": draw(st.dictionaries(name, positive, max_size=2))}
        if draw(st.booleans()):
            spec["seams"] = draw(st.booleans())
        cfg["garments"][g] = spec
    if draw(st.booleans()):
        cfg["frames"] = draw(st.sampled_from(["all", 3, [1, 5, 9], "1-10,20,30-40:2"]))
    if draw(st.booleans()):
        cfg["solver"] = {"mode": draw(st.sampled_from(["full", "warp", "relax"])),
                         "max_iterations": draw(st.integers(1, 1000)),
                         "tolerance": draw(st.floats(1e-9, 0.5))}
    if draw(st.booleans()):
        cfg["output"] = {"directory": draw(name), "task_format": draw(st.sampled_from(["usdc", "usda"]))}
    return cfg


def _write(tmp_path: Path, cfg: dict) -> Path:
    for c in cfg["characters"].values():
        (tmp_path / c["stage"]).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / c["stage"]).touch()
    for g in cfg["garments"].values():
        (tmp_path / g["stage"]).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / g["stage"]).touch()
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    return path


@FAST
@given(valid_configs())
def test_generated_valid_configs_load_and_round_trip(tmp_path, cfg):
    loaded = load_config(_write(tmp_path, cfg)).model
    dumped = loaded.model_dump()
    for key in ("version", "frames"):
        if key in cfg:
            assert dumped[key] == cfg[key]
    assert list(dumped["characters"]) == list(cfg["characters"])
    for g, spec in cfg["garments"].items():
        got = dumped["garments"][g]
        assert got["source"] == spec["source"] and got["targets"] == spec.get("targets", "all")
        tightness = spec.get("tightness", {})
        if isinstance(tightness, float):
            assert got["tightness"]["default"] == tightness
        else:
            assert got["tightness"]["subsets"] == tightness.get("subsets", {})
    for section in ("solver", "output"):
        for key, value in cfg.get(section, {}).items():
            assert dumped[section][key] == value


LOCATED = re.compile(r"^.+config\.yaml:\d+(:\d+)?: \S")

#: (path into the config, wrong value) pairs; None as a path end means "an unknown key here"
BREAKAGES = st.sampled_from([
    (("solver", "max_iterations"), "many"), (("solver", "max_iterations"), 0), (("solver", "tolerance"), 5),
    (("solver", "mode"), "magic"), (("output", "task_format"), "abc"), (("units",), "metres"),
    (("frames",), "1-x"), (("frames",), "9-1"), (("version",), 3), (("output", None), 1), ((None,), 1),
    (("solver", None), True),
])


@FAST
@given(valid_configs(), BREAKAGES, name)
def test_generated_invalid_configs_raise_config_errors_with_a_location(tmp_path, cfg, breakage, extra_key):
    path, value = breakage
    node = cfg
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node["zz_" + extra_key if path[-1] is None else path[-1]] = value
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, cfg))
    lines = str(info.value).splitlines()
    assert lines and all(LOCATED.match(line) for line in lines), str(info.value)
    wrong = ".".join(k if k is not None else "zz_" + extra_key for k in path)
    assert any(wrong in line for line in lines), str(info.value)


@FAST
@given(st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_arbitrary_text_never_escapes_as_another_exception(tmp_path, data):
    path = tmp_path / "config.yaml"
    if isinstance(data, bytes):
        path.write_bytes(data)
    else:
        path.write_text(data, encoding="utf-8")
    with pytest.raises(ConfigError):
        load_config(path)


# -- mesh checks ----------------------------------------------------------------------------------

@st.composite
def polygon_meshes(draw, valid=True):
    """(points, counts, indices) with random polygon sizes; valid topology unless asked otherwise."""
    n = draw(st.integers(3, 30))
    counts = draw(st.lists(st.integers(3, 6), min_size=1, max_size=20))
    indices = [i for c in counts for i in draw(st.lists(st.integers(0, n - 1), min_size=c, max_size=c,
                                                            unique=c <= n))]
    if not valid:
        counts = draw(st.lists(st.integers(-1, 7), max_size=10))
        indices = draw(st.lists(st.integers(-5, n + 5), max_size=40))
    scale = draw(st.sampled_from([1e-6, 1.0, 1e6]))
    seed = draw(st.integers(0, 2**31 - 1))
    points = np.random.default_rng(seed).normal(size=(n, 3)) * scale
    return points, np.asarray(counts, dtype=np.int64), np.asarray(indices, dtype=np.int64)


@FAST
@given(polygon_meshes(valid=False))
def test_topology_check_never_crashes_on_garbage(mesh):
    points, counts, indices = mesh
    problems = topology_problems(counts, indices, len(points))
    assert all(isinstance(p, str) and "\n" not in p for p in problems)
    valid = counts.size > 0 and (counts >= 3).all() and counts.sum() == indices.size and \
        ((indices >= 0) & (indices < len(points))).all()
    assert (problems == []) == bool(valid)


@FAST
@given(polygon_meshes(), st.data())
def test_mesh_checks_never_crash_and_find_planted_faults(mesh, data):
    points, counts, indices = mesh
    assert topology_problems(counts, indices, len(points)) == []
    areas = face_areas(points, counts, indices)
    assert areas.shape == counts.shape and np.isfinite(areas).all() and (areas >= 0).all()
    edges, uses = edge_face_counts(counts, indices)
    assert uses.sum() == counts.sum() and nonmanifold_edges(counts, indices).shape[1] == 2
    # a planted NaN is found, and only it
    bad = points.copy()
    v = data.draw(st.integers(0, len(points) - 1))
    bad[v, data.draw(st.integers(0, 2))] = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    assert nonfinite_points(bad).tolist() == [v]
    # a face collapsed onto one point is degenerate (zero area, or a repeated vertex)
    f = data.draw(st.integers(0, len(counts) - 1))
    start = int(counts[:f].sum())
    corners = indices[start:start + counts[f]]
    collapsed = points.copy()
    collapsed[corners] = collapsed[corners[0]]
    assert f in degenerate_faces(collapsed, counts, indices)
    repeated = indices.copy()
    repeated[start + 1] = repeated[start]
    assert f in degenerate_faces(points, counts, repeated)


# -- numerical stress on the geometry core -------------------------------------------------------

@SLOWER
@given(st.integers(1, 12), st.sampled_from([1e-6, 1.0, 1e6]), st.integers(0, 2**31 - 1),
       st.sampled_from(["generic", "coincident", "flat", "sliver", "line"]))
def test_affine_projectors_on_hard_stencils(size, scale, seed, shape):
    rng = np.random.default_rng(seed)
    edges = rng.normal(size=(3, size, 3))
    if shape == "coincident":
        edges[:] = 0.0  # every neighbour on top of the centre vertex
    elif shape == "flat":
        edges[..., 2] = 0.0
    elif shape == "sliver":
        edges[..., 2] *= 1e-9
    elif shape == "line":
        edges = rng.normal(size=(3, size, 1)) * np.array([1.0, 2.0, -0.5])
    edges *= scale
    w = affine_projectors(edges)
    assert np.isfinite(w).all()
    np.testing.assert_allclose(w, np.transpose(w, (0, 2, 1)), atol=1e-9)
    np.testing.assert_allclose(np.einsum("gst,gtu->gsu", w, w), w, atol=1e-6)  # still a projector
    # it annihilates the rest edges (relative to their size: scale-free)
    residual = np.einsum("gst,gti->gsi", w, edges)
    assert np.abs(residual).max() <= 1e-6 * max(np.abs(edges).max(), 1e-300)


BODY = body_sphere()
TARGET = BODY.with_points(BODY.points * [1.2, 0.9, 1.1])
GARMENT = band_garment(n_around=24, n_down=6)
BASELINE = refit(GARMENT, BODY, TARGET, RefitOptions(max_iterations=8))


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 1e3, 1e6])
def test_scaling_the_whole_scene_scales_the_refit(scale):
    """Huge and tiny coordinates: finite, and the same refit scaled (the engine is scale-free)."""
    result = refit(GARMENT.with_points(GARMENT.points * scale), BODY.with_points(BODY.points * scale),
                   TARGET.with_points(TARGET.points * scale), RefitOptions(max_iterations=8))
    assert np.isfinite(result.points).all()
    # float32 closest-point candidates and the tolerance give ~5e-4 of the body size
    np.testing.assert_allclose(result.points / scale, BASELINE.points, atol=2e-3 * BODY.bbox_diagonal())


def _with_slivers_and_coincident_vertices(mesh):
    """Collapse one row of the band onto the next (coincident vertices: zero-area sliver faces)
    and flatten a strip to a hair's width."""
    pts = mesh.points.copy()
    n_around = 24
    pts[n_around:2 * n_around] = pts[:n_around]  # row 1 on top of row 0: coincident vertices
    mid = pts[3 * n_around:4 * n_around]
    pts[4 * n_around:5 * n_around] = mid + 1e-9 * (pts[4 * n_around:5 * n_around] - mid)  # slivers
    return mesh.with_points(pts)


@pytest.mark.parametrize("mode", ["full", "warp", "relax"])
def test_coincident_vertices_and_sliver_faces_stay_finite(mode):
    garment = _with_slivers_and_coincident_vertices(GARMENT)
    result = refit(garment, BODY, TARGET, RefitOptions(mode=mode, max_iterations=8))
    assert np.isfinite(result.points).all()
    # the rest of the garment still follows the body like the clean one does
    assert np.abs(result.points[-24:] - BASELINE.points[-24:]).max() < 0.1 * BODY.bbox_diagonal()


@SLOWER
@given(st.integers(0, 2**31 - 1), st.sampled_from([1e-6, 1.0, 1e6]))
def test_random_garment_noise_never_gives_non_finite_points(seed, scale):
    rng = np.random.default_rng(seed)
    pts = GARMENT.points + rng.normal(scale=0.02, size=GARMENT.points.shape)
    k = rng.integers(0, GARMENT.n_vertices, size=5)
    pts[k] = pts[rng.integers(0, GARMENT.n_vertices, size=5)]  # a few vertices on top of others
    try:
        result = refit(GARMENT.with_points(pts * scale), BODY.with_points(BODY.points * scale),
                       TARGET.with_points(TARGET.points * scale), RefitOptions(max_iterations=5))
    except InputError:
        return  # refusing clearly is allowed; a NaN is not
    assert np.isfinite(result.points).all()


def test_collapsed_garment_is_refused_clearly():
    flat = GARMENT.with_points(np.zeros_like(GARMENT.points) + GARMENT.points.mean(0))
    with pytest.raises(InputError, match="zero area"):
        refit(flat, BODY, TARGET)
