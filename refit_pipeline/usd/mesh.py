"""Read Mesh prims into plain numpy arrays for the refit engine.

All functions take prims from stages opened with :func:`refit_pipeline.usd.stage.open_stage`
and return numpy arrays; nothing here returns pxr objects that would need pickling.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
from pxr import Usd, UsdGeom

from refit_pipeline.errors import InputError, TopologyError
from refit_pipeline.usd.stage import stage_file
from refit_pipeline.text import frame_label


@dataclass
class MeshTopology:
    """Connectivity of a mesh in USD layout.

    Attributes
    ----------
    counts : (f,) int32
        faceVertexCounts.
    indices : (k,) int32
        faceVertexIndices, ``k = counts.sum()``.
    num_points : int
        Point count at the first time sample (or default value).
    """

    counts: np.ndarray
    indices: np.ndarray
    num_points: int
    fingerprint: str = field(init=False)

    def __post_init__(self) -> None:
        self.fingerprint = connectivity_fingerprint(self.counts, self.indices)


def connectivity_fingerprint(counts: np.ndarray, indices: np.ndarray) -> str:
    """Short stable hash of a mesh's connectivity (counts and indices as int32)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(counts, dtype="<i4").tobytes())
    h.update(b"|")
    h.update(np.ascontiguousarray(indices, dtype="<i4").tobytes())
    return h.hexdigest()[:16]


def where(prim: Usd.Prim) -> str:
    """``file:/prim/path`` for error messages."""
    return f"{stage_file(prim.GetStage())}:{prim.GetPath()}"


def as_mesh(prim: Usd.Prim) -> UsdGeom.Mesh:
    """``prim`` as a UsdGeom.Mesh, or an :class:`InputError` naming it."""
    if not prim.IsA(UsdGeom.Mesh):
        raise InputError(f"{where(prim)}: is a {prim.GetTypeName() or 'typeless prim'}, expected a Mesh")
    return UsdGeom.Mesh(prim)


def mesh_prims_under(prim: Usd.Prim) -> list[Usd.Prim]:
    """``prim`` itself if it is a Mesh, else every Mesh below it in namespace order."""
    if prim.IsA(UsdGeom.Mesh):
        return [prim]
    return [p for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.Mesh)]


def read_topology(prim: Usd.Prim) -> MeshTopology:
    """Connectivity of a Mesh prim, validated with ``UsdGeom.Mesh.ValidateTopology``.

    Raises
    ------
    TopologyError
        Missing or malformed counts/indices.
    """
    mesh = as_mesh(prim)
    counts = mesh.GetFaceVertexCountsAttr().Get()
    indices = mesh.GetFaceVertexIndicesAttr().Get()
    if counts is None or indices is None or len(counts) == 0:
        raise TopologyError(f"{where(prim)}: mesh has no faceVertexCounts/faceVertexIndices")
    attr = mesh.GetPointsAttr()
    samples = attr.GetTimeSamples()
    points = attr.Get(samples[0] if samples else Usd.TimeCode.Default())
    if points is None or len(points) == 0:
        raise TopologyError(f"{where(prim)}: mesh has no points")
    ok, reason = UsdGeom.Mesh.ValidateTopology(indices, counts, len(points))
    if not ok:
        raise TopologyError(f"{where(prim)}: invalid topology: {reason}")
    return MeshTopology(np.asarray(counts, dtype=np.int32).copy(), np.asarray(indices, dtype=np.int32).copy(), len(points))


def points_time_samples(prim: Usd.Prim) -> list[float]:
    """Time codes at which the points or any ancestor transform are sampled, sorted.

    Empty when the mesh is static (points only have a default value).
    """
    times = set(UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples())
    p = prim
    while p and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable):
            for op in UsdGeom.Xformable(p).GetOrderedXformOps():
                times.update(op.GetAttr().GetTimeSamples())
        p = p.GetParent()
    return sorted(times)


def local_to_world(prim: Usd.Prim, time: Usd.TimeCode) -> np.ndarray:
    """(4, 4) float64 local-to-world matrix (USD row-vector convention)."""
    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time)
    return np.array(m, dtype=np.float64)


def local_points(prim: Usd.Prim, time: Usd.TimeCode) -> np.ndarray:
    """Mesh points in the prim's local space at ``time``, (n, 3) float64."""
    pts = UsdGeom.Mesh(prim).GetPointsAttr().Get(time)
    if pts is None:
        raise InputError(f"{where(prim)}: no points at time {timecode_label(time)}")
    out = np.asarray(pts, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 3 or not np.isfinite(out).all():
        raise InputError(f"{where(prim)}: points at time {timecode_label(time)} are not finite 3-vectors")
    return out


def world_points(prim: Usd.Prim, time: Usd.TimeCode) -> np.ndarray:
    """Mesh points in world space at ``time``, (n, 3) float64."""
    return apply_matrix(local_points(prim, time), local_to_world(prim, time))


def apply_matrix(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Row-vector points (n, 3) times a (4, 4) USD matrix -> (n, 3)."""
    return points @ m[:3, :3] + m[3, :3]


def timecode_label(time: Usd.TimeCode) -> str:
    """A Usd time code as messages print it (:func:`refit_pipeline.text.frame_label`)."""
    return frame_label(None if time.IsDefault() else time.GetValue())


def read_uv(prim: Usd.Prim, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """A texture-coordinate primvar as faceVarying values and per-face-vertex indices.

    Vertex/varying primvars are expanded with faceVertexIndices so the engine always
    sees one layout.

    Returns
    -------
    (values (m, 2) float64, indices (k,) int32), or None when the primvar is absent.
    """
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasAuthoredValue():
        return None
    values = pv.Get()
    if values is None:
        return None
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[1] != 2:
        raise InputError(f"{where(prim)}: primvar {name!r} is not a 2-vector array")
    interp = pv.GetInterpolation()
    topo_idx = np.asarray(UsdGeom.Mesh(prim).GetFaceVertexIndicesAttr().Get(), dtype=np.int32)
    idx = pv.GetIndices() if pv.IsIndexed() else None
    if interp == UsdGeom.Tokens.faceVarying:
        indices = np.asarray(idx, dtype=np.int32) if idx is not None else np.arange(len(values), dtype=np.int32)
    elif interp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
        vert = np.asarray(idx, dtype=np.int32) if idx is not None else np.arange(len(values), dtype=np.int32)
        indices = vert[topo_idx]
    else:
        raise InputError(f"{where(prim)}: primvar {name!r} has {interp} interpolation; "
                         "seams need faceVarying or vertex")
    if len(indices) != len(topo_idx) or (len(indices) and (indices.min() < 0 or indices.max() >= len(values))):
        raise InputError(f"{where(prim)}: primvar {name!r} indices do not match the mesh")
    return values, indices


def read_vertex_float_primvar(prim: Usd.Prim, name: str, num_points: int) -> np.ndarray | None:
    """A float primvar as one value per point, (n,) float64; None when absent.

    Constant primvars are broadcast; vertex/varying primvars may be indexed.
    """
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasAuthoredValue():
        return None
    value = pv.ComputeFlattened()
    interp = pv.GetInterpolation()
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64)).ravel()
    if interp == UsdGeom.Tokens.constant:
        if arr.size != 1:
            raise InputError(f"{where(prim)}: constant primvar {name!r} must hold one value")
        return np.full(num_points, arr[0])
    if interp not in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
        raise InputError(f"{where(prim)}: primvar {name!r} has {interp} interpolation; expected vertex or constant")
    if arr.size != num_points:
        raise InputError(f"{where(prim)}: primvar {name!r} has {arr.size} values for {num_points} points")
    if not np.isfinite(arr).all() or (arr <= 0).any():
        raise InputError(f"{where(prim)}: primvar {name!r} must be finite and > 0")
    return arr


def subset_vertices(prim: Usd.Prim, family: str | None = None) -> dict[str, np.ndarray]:
    """GeomSubsets of the mesh as vertex index sets.

    Face subsets contribute every vertex of their faces, point subsets their points.

    Returns
    -------
    dict name -> (s,) int32 sorted unique vertex indices.
    """
    mesh = UsdGeom.Mesh(prim)
    imageable = UsdGeom.Imageable(prim)
    subsets = (UsdGeom.Subset.GetGeomSubsets(imageable, familyName=family) if family
               else UsdGeom.Subset.GetAllGeomSubsets(imageable))
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int32)
    starts = np.concatenate([[0], np.cumsum(counts)])
    out: dict[str, np.ndarray] = {}
    for s in subsets:
        elem = s.GetElementTypeAttr().Get()
        ids = np.asarray(s.GetIndicesAttr().Get() or [], dtype=np.int64)
        if elem == UsdGeom.Tokens.face:
            if len(ids) and (ids.min() < 0 or ids.max() >= len(counts)):
                raise InputError(f"{where(s.GetPrim())}: face indices out of range")
            verts = [indices[starts[f]:starts[f + 1]] for f in ids]
            v = np.unique(np.concatenate(verts)) if verts else np.zeros(0, np.int32)
        elif elem == UsdGeom.Tokens.point:
            v = np.unique(ids)
        else:
            continue  # edge subsets carry no per-vertex meaning here
        out[s.GetPrim().GetName()] = v.astype(np.int32)
    return out


def load_mesh(path, prim_path: str, time: float | None = None, *, uv: str | None = "st",
              tightness: str | None = "refit:tightness"):
    """Read one Mesh prim of a stage into an engine :class:`~refit_pipeline.Mesh` (for scripts).

    Parameters
    ----------
    path : str or os.PathLike
        The stage file (opened read-only, layers locked).
    prim_path : str
        The Mesh prim.
    time : float, optional
        Time code; None reads the default value.
    uv : str, optional
        Texture-coordinate primvar giving the sewing panels (None: no UVs).
    tightness : str, optional
        Vertex float primvar of tightness weights (None: not read).

    Returns
    -------
    mesh : Mesh
        World-space points at ``time``.
    weights : (n,) float or None
        The tightness primvar, when present.
    """
    from refit_pipeline import Mesh
    from refit_pipeline.usd.stage import get_prim, open_stage

    stage = open_stage(path)
    prim = get_prim(stage, prim_path)
    as_mesh(prim)
    topo = read_topology(prim)
    pts = world_points(prim, Usd.TimeCode.Default() if time is None else Usd.TimeCode(time))
    st = read_uv(prim, uv) if uv else None
    weights = read_vertex_float_primvar(prim, tightness, len(pts)) if tightness else None
    mesh = Mesh(pts, topo.counts, topo.indices, uv=None if st is None else st[0],
                uv_indices=None if st is None else st[1], name=f"{path}:{prim_path}")
    return mesh, weights
