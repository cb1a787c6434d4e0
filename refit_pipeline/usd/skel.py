"""Evaluate bodies per frame: baked meshes or UsdSkel-skinned meshes.

A skinned mesh's ``ComputeSkinnedPoints`` result is in SKELETON space; world space is
that times the skeleton's local-to-world. Blend shapes are applied before skinning,
as UsdSkel specifies. ``UsdSkel.BakeSkinning`` is never used: it edits the stage.
"""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdSkel, Vt

from refit_pipeline.errors import InputError
from refit_pipeline.usd.mesh import (
    apply_matrix,
    as_mesh,
    local_to_world,
    mesh_prims_under,
    points_time_samples,
    where,
    world_points,
)


def resolve_body_prim(prim: Usd.Prim) -> Usd.Prim:
    """The body Mesh named by ``prim``: the prim itself, or the single Mesh under it.

    Raises
    ------
    InputError
        No mesh, or several meshes (the config must then name the mesh).
    """
    meshes = mesh_prims_under(prim)
    if not meshes:
        raise InputError(f"{where(prim)}: no Mesh at or under this prim")
    if len(meshes) > 1:
        names = ", ".join(str(m.GetPath()) for m in meshes[:4])
        raise InputError(f"{where(prim)}: {len(meshes)} meshes under this prim ({names}...); name the body Mesh")
    return meshes[0]


def check_bind_transforms(skel: UsdSkel.Skeleton) -> None:
    """Raise :class:`InputError` unless the skeleton has one bind transform per joint."""
    joints = skel.GetJointsAttr().Get() or []
    binds = skel.GetBindTransformsAttr().Get() or []
    if len(binds) != len(joints):
        raise InputError(f"{where(skel.GetPrim())}: skeleton has {len(binds)} bind transforms for "
                         f"{len(joints)} joints (skinning needs one per joint)")


def bind_points_world(mesh_prim: Usd.Prim, skinning_query, skel_prim: Usd.Prim) -> np.ndarray:
    """(n, 3) a skinned mesh in its bind pose, world space: its rest points × geomBindTransform
    (skeleton space) × the Skeleton prim's local-to-world, blend shapes not applied."""
    pts = np.asarray(as_mesh(mesh_prim).GetPointsAttr().Get(Usd.TimeCode.EarliestTime()), dtype=np.float64)
    g = np.array(skinning_query.GetGeomBindTransform(), dtype=np.float64)
    return apply_matrix(apply_matrix(pts, g), local_to_world(skel_prim, Usd.TimeCode.EarliestTime()))


class BodyEvaluator:
    """World-space points of a body Mesh at any time code.

    Parameters
    ----------
    prim : Usd.Prim
        A Mesh prim. When it has a UsdSkel skeleton binding under a SkelRoot it is
        skinned per frame; otherwise its authored points are used.
    """

    def __init__(self, prim: Usd.Prim):
        self.prim = prim
        self.mesh = as_mesh(prim)
        self.skinned = False
        # skel:skeleton may be bound on an ancestor; GetInheritedSkeleton walks up.
        skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
        root = UsdSkel.Root.Find(prim)
        if skel and root:
            check_bind_transforms(skel)  # before UsdSkel sees it: it would only warn, then skin nothing
            self._setup_skinning(root, skel)

    def _setup_skinning(self, root: UsdSkel.Root, skel: UsdSkel.Skeleton) -> None:
        self._cache = UsdSkel.Cache()
        self._cache.Populate(root, Usd.PrimDefaultPredicate)
        self._skinning = self._cache.GetSkinningQuery(self.prim)
        if not self._skinning or not self._skinning.HasJointInfluences():
            return  # bound but not actually skinned: use authored points
        self._skel_query = self._cache.GetSkelQuery(skel)
        if not self._skel_query:
            raise InputError(f"{where(self.prim)}: skeleton {skel.GetPath()} cannot be evaluated")
        self._skel_prim = skel.GetPrim()
        self._blend = None
        if self._skinning.HasBlendShapes():
            anim = self._skel_query.GetAnimQuery()
            self._blend = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(self.prim))
            if not anim:
                raise InputError(f"{where(self.prim)}: blend shapes cannot be evaluated "
                                 "(no SkelAnimation or invalid blend shape targets)")
            self._blend_point_indices = self._blend.ComputeBlendShapePointIndices()
            self._blend_offsets = self._blend.ComputeSubShapePointOffsets()
        self.skinned = True

    def time_samples(self) -> list[float]:
        """Time codes at which the body is sampled (animation or points), sorted."""
        if not self.skinned:
            return points_time_samples(self.prim)
        times = set(points_time_samples(self.prim))
        anim = self._skel_query.GetAnimQuery()
        if anim:
            times.update(anim.GetJointTransformTimeSamples())
            times.update(anim.GetBlendShapeWeightTimeSamples())
        times.update(points_time_samples(self._skel_prim))
        return sorted(times)

    def bind_points(self) -> np.ndarray:
        """World-space points of a skinned body in its bind pose, (n, 3) float64 (what a garment
        with no time samples is modelled on); a body that is not skinned: its earliest points."""
        if not self.skinned:
            return world_points(self.prim, Usd.TimeCode.EarliestTime())
        out = bind_points_world(self.prim, self._skinning, self._skel_prim)
        if not np.isfinite(out).all():
            raise InputError(f"{where(self.prim)}: bind-pose points are not finite")
        return out

    def points(self, time: Usd.TimeCode) -> np.ndarray:
        """World-space points at ``time``, (n, 3) float64."""
        if not self.skinned:
            return world_points(self.prim, time)
        pts = self.mesh.GetPointsAttr().Get(time)
        if pts is None:
            raise InputError(f"{where(self.prim)}: skinned mesh has no rest points")
        pts = Vt.Vec3fArray(pts)
        if self._blend is not None:
            self._apply_blend_shapes(pts, time)
        xforms = self._skel_query.ComputeSkinningTransforms(time)
        if xforms is None or not self._skinning.ComputeSkinnedPoints(xforms, pts, time):
            raise InputError(f"{where(self.prim)}: skinning failed at time {time}")
        skel_space = np.asarray(pts, dtype=np.float64)
        out = apply_matrix(skel_space, local_to_world(self._skel_prim, time))
        if not np.isfinite(out).all():
            raise InputError(f"{where(self.prim)}: skinned points are not finite at time {time}")
        return out

    def _apply_blend_shapes(self, pts: Vt.Vec3fArray, time: Usd.TimeCode) -> None:
        anim = self._skel_query.GetAnimQuery()
        weights = anim.ComputeBlendShapeWeights(time)
        if weights is None:
            return
        mapper = self._skinning.GetBlendShapeMapper()
        if mapper is not None and not mapper.IsNull():
            weights = mapper.Remap(weights)
        sub_w, bs_idx, sub_idx = self._blend.ComputeSubShapeWeights(weights)
        ok = self._blend.ComputeDeformedPoints(sub_w, bs_idx, sub_idx, self._blend_point_indices,
                                               self._blend_offsets, pts)
        if not ok:
            raise InputError(f"{where(self.prim)}: blend shapes could not be applied at time {time}")
