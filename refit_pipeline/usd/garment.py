"""Read garments and bodies from USD into the engine's :class:`refit_pipeline.Mesh`."""

from __future__ import annotations

import logging

import numpy as np
from pxr import Usd

from refit_pipeline.errors import InputError
from refit_pipeline.usd.mesh import (
    MeshTopology,
    local_points,
    local_to_world,
    mesh_prims_under,
    points_time_samples,
    read_topology,
    read_uv,
    read_vertex_float_primvar,
    subset_vertices,
    where,
)
from refit_pipeline.usd.stage import get_prim, stage_file

log = logging.getLogger(__name__)


def default_prim(stage: Usd.Stage) -> Usd.Prim:
    prim = stage.GetDefaultPrim()
    if not prim:
        raise InputError(f"{stage_file(stage)}: no defaultPrim; name the prim explicitly")
    return prim


def garment_mesh_prims(stage: Usd.Stage, prims: list[str] | tuple[str, ...] | None) -> tuple[str, list[Usd.Prim]]:
    """The Mesh prims of a garment and the root prim they share.

    Parameters
    ----------
    prims : prim paths from the config (Mesh prims, or prims with Mesh descendants);
        None means the stage's defaultPrim.

    Returns
    -------
    (root prim path such as "/Garment", mesh prims in namespace order)
    """
    roots = [default_prim(stage)] if not prims else [get_prim(stage, p) for p in prims]
    meshes: list[Usd.Prim] = []
    for r in roots:
        found = mesh_prims_under(r)
        if not found:
            raise InputError(f"{where(r)}: no Mesh at or under this prim")
        meshes.extend(m for m in found if m not in meshes)
    tops = {m.GetPath().GetPrefixes()[0] for m in meshes}
    if len(tops) != 1:
        raise InputError(f"{stage_file(stage)}: garment prims must share one root prim, got "
                         f"{', '.join(sorted(map(str, tops)))}")
    return str(tops.pop()), meshes


class GarmentPiece:
    """One garment Mesh prim: connectivity, UVs and tightness read once.

    Attributes
    ----------
    prim : Usd.Prim
    topology : MeshTopology
    uv : (m, 2) float64 or None; uv_indices : (k,) int32 or None
    tightness : (n,) float64 user weights
    times : sorted time codes of points / ancestor transforms (empty if static)
    """

    def __init__(self, prim: Usd.Prim, *, seams: bool | str, uv_name: str, tightness_default: float,
                 tightness_primvar: str | None, tightness_family: str | None,
                 tightness_subsets: dict[str, float]):
        self.prim = prim
        self.path = str(prim.GetPath())
        self.name = where(prim)
        self.topology: MeshTopology = read_topology(prim)
        self.uv = self.uv_indices = None
        if seams:
            uv = read_uv(prim, uv_name)
            if uv is None and seams == "auto":
                pass  # one-off refits use seams only where UVs exist
            elif uv is None:
                raise InputError(f"{self.name}: seams are on but primvar {uv_name!r} is missing "
                                 "(set seams: false or name the UV primvar with seams.uv)")
            else:
                self.uv, self.uv_indices = uv
        n = self.topology.num_points
        weights = None
        if tightness_primvar:
            weights = read_vertex_float_primvar(prim, tightness_primvar, n)
            if weights is None:
                log.warning("%s: no primvar %r; using tightness %g", self.name, tightness_primvar,
                            tightness_default)
        if weights is None:
            weights = np.full(n, float(tightness_default))
        self.matched_subsets: set[str] = set()
        if tightness_subsets:
            subsets = subset_vertices(prim, tightness_family)
            mult = np.ones(n)
            touched = np.zeros(n, dtype=bool)
            for name, factor in sorted(tightness_subsets.items()):
                if name not in subsets:
                    continue
                self.matched_subsets.add(name)
                v = subsets[name]
                # a vertex in several listed subsets takes the largest multiplier
                mult[v] = np.where(touched[v], np.maximum(mult[v], factor), factor)
                touched[v] = True
            weights = weights * mult
        self.tightness = weights
        self.times = points_time_samples(prim)
        self._mesh = None  # the first engine Mesh: later poses share its Topology (and what it caches)
        # an animated mesh may also carry a default value (read at Usd.TimeCode.Default())
        attr = prim.GetAttribute("points")
        self.has_default = bool(self.times) and attr.Get(Usd.TimeCode.Default()) is not None

    def world_points(self, time: Usd.TimeCode) -> np.ndarray:
        """(n, 3) world points; checks the count against the connectivity."""
        local = local_points(self.prim, time)
        if len(local) != self.topology.num_points:
            raise InputError(f"{self.name}: {len(local)} points at time {time} but "
                             f"{self.topology.num_points} at the first sample")
        m = local_to_world(self.prim, time)
        return local @ m[:3, :3] + m[3, :3]

    def written_points(self, world: np.ndarray, time: Usd.TimeCode) -> tuple[np.ndarray, np.ndarray]:
        """World points (n, 3) as a task file holds them, local float32, and those read back into
        world space (float64, as ``validate`` reads them); the prim's transform is read once."""
        m = local_to_world(self.prim, time)
        local = self.to_local(world, time, m).astype(np.float32)
        return local, local.astype(np.float64) @ m[:3, :3] + m[3, :3]

    def to_local(self, world: np.ndarray, time: Usd.TimeCode, matrix: np.ndarray | None = None) -> np.ndarray:
        """World points (n, 3) back into the prim's local space at ``time`` (``matrix``: its
        local-to-world there, if already read)."""
        m = local_to_world(self.prim, time) if matrix is None else matrix
        return np.linalg.solve(m[:3, :3].T, (world - m[3, :3]).T).T

    def engine_mesh(self, points: np.ndarray):
        """The engine Mesh of this piece with ``points`` (n, 3); every pose shares one Topology."""
        from refit_pipeline import Mesh

        if self._mesh is None:
            t = self.topology
            self._mesh = Mesh(points, t.counts, t.indices, uv=self.uv, uv_indices=self.uv_indices, name=self.name)
            return self._mesh
        return self._mesh.with_points(points)
