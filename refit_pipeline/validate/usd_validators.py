"""The project's single-stage checks as ``pxr.UsdValidation`` prim validators.

Registered from Python on import (no plugin needed), all with the keyword
``RefitPipeline``, so ``ValidationContext(keywords=["RefitPipeline"])`` runs them and
they compose with pxr's built-in validators in one context. Each returns
``ValidationError`` objects whose site is the Mesh prim.

Time-dependent validators read the points at the time range they are given: a single
time code (``context.Validate(stage, [Usd.TimeCode(f)])``, one frame) or, for a full
range, the default value and every sample inside it.
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdValidation

from refit_pipeline.usd.mesh import timecode_label
from refit_pipeline.validate import checks

KEYWORD = "RefitPipeline"
PREFIX = "refitPipeline:"

TOPOLOGY = PREFIX + "MeshTopology"
FINITE = PREFIX + "PointsFinite"
DEGENERATE = PREFIX + "DegenerateFaces"
NONMANIFOLD = PREFIX + "NonManifoldEdges"
PRIMVARS = PREFIX + "PrimvarSizes"
TIME_SAMPLES = PREFIX + "TimeSamples"

_ERR = UsdValidation.ValidationErrorType.Error
_WARN = UsdValidation.ValidationErrorType.Warn


def _error(prim: Usd.Prim, name: str, kind, message: str) -> UsdValidation.ValidationError:
    site = UsdValidation.ValidationErrorSite(prim.GetStage(), prim.GetPath())
    return UsdValidation.ValidationError(name, kind, [site], message)


def single_time(time_range: UsdValidation.ValidationTimeRange) -> float | None:
    """The time code of a one-frame range, else None."""
    iv = time_range.GetInterval()
    if iv.min == iv.max and np.isfinite(iv.min) and not time_range.IncludesTimeCodeDefault():
        return float(iv.min)
    return None


def _times(attr: Usd.Attribute, time_range: UsdValidation.ValidationTimeRange) -> list[Usd.TimeCode]:
    t = single_time(time_range)
    if t is not None:
        return [Usd.TimeCode(t)]
    out = [Usd.TimeCode.Default()] if time_range.IncludesTimeCodeDefault() else []
    out += [Usd.TimeCode(s) for s in attr.GetTimeSamplesInInterval(time_range.GetInterval())]
    return out


def _connectivity(mesh: UsdGeom.Mesh):
    counts = mesh.GetFaceVertexCountsAttr().Get()
    indices = mesh.GetFaceVertexIndicesAttr().Get()
    return (np.asarray(counts if counts is not None else [], dtype=np.int64),
            np.asarray(indices if indices is not None else [], dtype=np.int64))


def _num_points(mesh: UsdGeom.Mesh) -> int | None:
    attr = mesh.GetPointsAttr()
    samples = attr.GetTimeSamples()
    pts = attr.Get(samples[0] if samples else Usd.TimeCode.Default())
    return None if pts is None else len(pts)


def _topology_ok(mesh: UsdGeom.Mesh) -> bool:
    counts, indices = _connectivity(mesh)
    n = _num_points(mesh)
    return n is not None and not checks.topology_problems(counts, indices, n)


def mesh_topology(prim: Usd.Prim, time_range) -> list:
    """faceVertexCounts / faceVertexIndices valid for the points (UsdGeom + numpy checks)."""
    if not prim.IsA(UsdGeom.Mesh):
        return []
    mesh = UsdGeom.Mesh(prim)
    counts, indices = _connectivity(mesh)
    n = _num_points(mesh)
    if n is None:
        return [_error(prim, "NoPoints", _ERR, "mesh has no points")]
    problems = checks.topology_problems(counts, indices, n)
    if not problems and counts.size:
        ok, reason = UsdGeom.Mesh.ValidateTopology(mesh.GetFaceVertexIndicesAttr().Get(),
                                                   mesh.GetFaceVertexCountsAttr().Get(), n)
        if not ok:
            problems.append(reason)
    return [_error(prim, "InvalidTopology", _ERR, p) for p in problems]


def points_finite(prim: Usd.Prim, time_range) -> list:
    """Every point is a finite 3-vector, and the point count never changes."""
    if not prim.IsA(UsdGeom.Mesh):
        return []
    mesh = UsdGeom.Mesh(prim)
    attr = mesh.GetPointsAttr()
    n0 = _num_points(mesh)
    out = []
    for tc in _times(attr, time_range):
        pts = attr.Get(tc)
        if pts is None:
            continue  # TimeSamples reports missing poses
        bad = checks.nonfinite_points(np.asarray(pts))
        if bad.size:
            out.append(_error(prim, "NonFinitePoints", _ERR,
                              f"frame {timecode_label(tc)}: {bad.size} points are NaN or infinite (first: point {bad[0]})"))
        if n0 is not None and len(pts) != n0:
            out.append(_error(prim, "PointCountChanges", _ERR,
                              f"frame {timecode_label(tc)}: {len(pts)} points, {n0} at the first sample"))
    return out


def degenerate_faces(prim: Usd.Prim, time_range) -> list:
    """No face repeats a vertex or has (near) zero area (< 1e-6 of the median area); a warning."""
    if not prim.IsA(UsdGeom.Mesh):
        return []
    mesh = UsdGeom.Mesh(prim)
    if not _topology_ok(mesh):
        return []  # MeshTopology reports it; areas are meaningless
    counts, indices = _connectivity(mesh)
    attr = mesh.GetPointsAttr()
    out = []
    for tc in _times(attr, time_range):
        pts = attr.Get(tc)
        if pts is None:
            continue
        p = np.asarray(pts, dtype=np.float64)
        if len(p) != _num_points(mesh) or not np.isfinite(p).all():
            continue  # PointsFinite reports it
        bad = checks.degenerate_faces(p, counts, indices)
        if bad.size:
            out.append(_error(prim, "DegenerateFaces", _WARN,
                              f"frame {timecode_label(tc)}: {bad.size} degenerate or zero-area faces (first: face {bad[0]})"))
    return out


def nonmanifold_edges(prim: Usd.Prim, time_range) -> list:
    """No edge is shared by more than two faces or used twice in one direction (a warning)."""
    if not prim.IsA(UsdGeom.Mesh):
        return []
    mesh = UsdGeom.Mesh(prim)
    if not _topology_ok(mesh):
        return []
    counts, indices = _connectivity(mesh)
    bad = checks.nonmanifold_edges(counts, indices)
    if bad.size:
        return [_error(prim, "NonManifoldEdges", _WARN,
                       f"{len(bad)} non-manifold edges (first: {bad[0][0]}-{bad[0][1]})")]
    return []


_TEXCOORD_INTERPOLATIONS = {UsdGeom.Tokens.faceVarying, UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying}


def primvar_sizes(prim: Usd.Prim, time_range) -> list:
    """Primvar element counts match their interpolation; UVs are faceVarying or vertex."""
    if not prim.IsA(UsdGeom.Mesh):
        return []
    mesh = UsdGeom.Mesh(prim)
    counts, indices = _connectivity(mesh)
    n = _num_points(mesh)
    if n is None or checks.topology_problems(counts, indices, n):
        return []
    out = []
    for pv in UsdGeom.PrimvarsAPI(prim).GetPrimvars():
        if not pv.HasAuthoredValue() or pv.GetPrimvarName().startswith("skel:"):
            continue  # skel primvars follow UsdSkel's elementSize rules (its own validators)
        name = pv.GetPrimvarName()
        interp = pv.GetInterpolation()
        is_uv = pv.GetTypeName().role == "TextureCoordinate" or name == "st"
        if is_uv and interp not in _TEXCOORD_INTERPOLATIONS:
            out.append(_error(prim, "UvInterpolation", _ERR,
                              f"primvar {name!r} has {interp} interpolation; texture coordinates need "
                              "faceVarying or vertex"))
            continue
        expected = checks.primvar_expected_size(interp, n, counts.size, indices.size)
        value = pv.Get()
        if expected is None or value is None:
            continue
        size = len(value) if pv.GetTypeName().isArray else 1
        elem = max(pv.GetElementSize(), 1)
        if pv.IsIndexed():
            idx = np.asarray(pv.GetIndices(), dtype=np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= size):
                out.append(_error(prim, "PrimvarIndices", _ERR,
                                  f"primvar {name!r}: indices out of range [0, {size})"))
                continue
            size = idx.size
        if size != expected * elem:
            out.append(_error(prim, "PrimvarSize", _ERR,
                              f"primvar {name!r} ({interp}) has {size} elements, the mesh needs {expected * elem}"))
    return out


_TIMES_CACHE: dict[tuple[str, str], list[float]] = {}


def forget_time_samples() -> None:
    """Empty the animated-times cache: a worker calls it before each stage it validates,
    since a file may have changed since the last one."""
    _TIMES_CACHE.clear()


def _animated_times(prim: Usd.Prim) -> list[float]:
    """Time samples that pose the mesh: its points and transforms, or its skeleton animation.

    Cached per (root layer, prim) because the validator runs once per frame and
    populating a UsdSkel cache is the expensive part.
    """
    from refit_pipeline.usd.skel import BodyEvaluator

    key = (prim.GetStage().GetRootLayer().identifier, str(prim.GetPath()))
    if key not in _TIMES_CACHE:
        try:
            _TIMES_CACHE[key] = BodyEvaluator(prim).time_samples()
        except Exception:  # noqa: BLE001 - a broken skel binding: fall back to the points
            _TIMES_CACHE[key] = list(UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples())
    return _TIMES_CACHE[key]


def time_samples(prim: Usd.Prim, time_range) -> list:
    """An animated mesh has a pose (time sample) at every requested frame."""
    if not prim.IsA(UsdGeom.Mesh):
        return []
    t = single_time(time_range)
    if t is None:
        return []  # no frame requested: nothing can be missing
    times = _animated_times(prim)
    if times and not np.isclose(np.asarray(times), t).any():
        return [_error(prim, "MissingTimeSample", _ERR,
                       f"frame {t:g}: no time sample (the mesh is sampled at {len(times)} times, "
                       f"{times[0]:g}..{times[-1]:g}); USD would hold or interpolate")]
    return []


#: name -> (function, time dependent, doc)
VALIDATORS = {
    TOPOLOGY: (mesh_topology, False),
    FINITE: (points_finite, True),
    DEGENERATE: (degenerate_faces, True),
    NONMANIFOLD: (nonmanifold_edges, False),
    PRIMVARS: (primvar_sizes, False),
    TIME_SAMPLES: (time_samples, True),
}


def register() -> list[str]:
    """Register the project's validators once per process; returns their names."""
    registry = UsdValidation.ValidationRegistry()
    for name, (fn, timed) in VALIDATORS.items():
        if registry.HasValidator(name):
            continue
        md = UsdValidation.ValidatorMetadata(name=name, keywords=[KEYWORD], doc=(fn.__doc__ or "").strip(),
                                             schemaTypes=[], isTimeDependent=timed)
        registry.RegisterPrimValidator(md, fn)
    return list(VALIDATORS)


def project_validators(time_dependent: bool | None = None) -> list:
    """The registered project validators (optionally only the time-(in)dependent ones)."""
    register()
    registry = UsdValidation.ValidationRegistry()
    return [registry.GetOrLoadValidatorByName(n) for n, (_, timed) in VALIDATORS.items()
            if time_dependent is None or timed == time_dependent]


def builtin_validators() -> list:
    """pxr's own validators (everything registered that is not ours), by name: the registry
    hands them out in an order that changes from run to run, and reports should not."""
    registry = UsdValidation.ValidationRegistry()
    return sorted((v for v in registry.GetOrLoadAllValidators() if not v.GetMetadata().name.startswith(PREFIX)),
                  key=lambda v: v.GetMetadata().name)


register()
_ = Gf  # Gf.Interval is what time ranges carry; imported for callers building ranges
