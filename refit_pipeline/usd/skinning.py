"""UsdSkel side of skinned refits: read a body's skin, author a garment's, read it back.

A skinned task file (``output.skinning: transfer``) holds, per garment mesh prim:

- ``points`` / ``extent`` as *default* values only: the garment's rest shape on the
  target in the skeleton's bind pose. A default in the (stronger) task layer hides the
  source garment's time samples, so UsdSkel skins the rest shape at every frame.
- ``refit:posedPoints`` (custom, time-sampled): the per-pose refits, what the point
  cache would have held; ``validate`` and the report read these to check the refit,
  and compare them with the skinned garment (posed agreement).
- ``UsdSkel.BindingAPI``: ``skel:skeleton``, ``primvars:skel:jointIndices`` /
  ``jointWeights`` (``vertex`` interpolation, explicit ``elementSize``) and
  ``primvars:skel:geomBindTransform``, and ``skel:joints`` (the skeleton's joint order,
  spelled out so the indices do not depend on a later edit of the skeleton).

The garment's root prim becomes a ``SkelRoot`` and gets a child ``Skeleton`` prim
(:data:`SKELETON_NAME`) that references the character's Skeleton (its SkelAnimation
comes along as its child, so ``skel:animationSource`` still resolves). A transform on it
puts it where the character's skeleton is in world space.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from refit_pipeline.errors import InputError
from refit_pipeline.geometry.skinning import BodySkin, SkinWeights
from refit_pipeline.usd.mesh import as_mesh, local_to_world, where
from refit_pipeline.usd.skel import bind_points_world, check_bind_transforms
from refit_pipeline.usd.specs import asset_path_from, extent

#: name of the Skeleton prim authored under the garment's root
SKELETON_NAME = "Skeleton"
#: the per-pose refits of a skinned garment (custom attribute, time-sampled)
POSED_POINTS = "refit:posedPoints"


@dataclass
class SkinnedBody:
    """A UsdSkel-skinned body mesh: its skin, skeleton and per-frame skinning transforms.

    Built with :func:`skinned_body`; None is returned there for a body that is not skinned.

    Attributes
    ----------
    skin : BodySkin
        (b, k) joint indices (skeleton order) and weights per body vertex.
    joints : list of str
        The skeleton's joint paths (skeleton order).
    skeleton_stage : str
        File of the character stage (its root layer).
    skeleton_path : str
        Prim path of the Skeleton in that stage.
    """

    skin: BodySkin
    joints: list[str]
    skeleton_stage: str
    skeleton_path: str
    _skel_query: object
    _skel_prim: Usd.Prim
    _skinning_query: object
    _mesh_prim: Usd.Prim

    def skinning_transforms(self, time: Usd.TimeCode) -> np.ndarray:
        """(J, 4, 4) skeleton-space skinning transforms (inverse bind × joint) at ``time``."""
        xf = self._skel_query.ComputeSkinningTransforms(time)
        if xf is None:
            raise InputError(f"{where(self._skel_prim)}: skinning transforms cannot be computed at {time}")
        return np.array(xf, dtype=np.float64).reshape(-1, 4, 4)

    def skeleton_to_world(self, time: Usd.TimeCode) -> np.ndarray:
        """(4, 4) the Skeleton prim's local-to-world (skinned points are in its space)."""
        return local_to_world(self._skel_prim, time)

    def bind_points_world(self) -> np.ndarray:
        """(b, 3) the body in the bind pose: rest points × geomBindTransform, in world space."""
        return bind_points_world(self._mesh_prim, self._skinning_query, self._skel_prim)


def skinned_body(prim: Usd.Prim) -> SkinnedBody | None:
    """The UsdSkel skin of a body Mesh prim, or None when it is not skinned.

    Raises
    ------
    InputError
        A skinned body whose skeleton has no (or the wrong number of) bind transforms,
        joint indices out of range, NaN / negative / all-zero weights, or influences
        that are neither ``vertex`` nor ``constant``; the message names the file and prim.
    """
    skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    root = UsdSkel.Root.Find(prim)
    if not skel or not root:
        return None
    name = where(prim)
    joints = list(skel.GetJointsAttr().Get() or [])
    check_bind_transforms(skel)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkinningQuery(prim)
    if not query or not query.HasJointInfluences():
        return None
    skel_query = cache.GetSkelQuery(skel)
    if not skel_query:
        raise InputError(f"{where(skel.GetPrim())}: skeleton cannot be evaluated")
    binding = UsdSkel.BindingAPI(prim)
    idx_pv, w_pv = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
    k = query.GetNumInfluencesPerComponent()
    indices = np.asarray(idx_pv.Get() or [], dtype=np.int64)
    weights = np.asarray(w_pv.Get() or [], dtype=np.float64)
    if k <= 0 or indices.size != weights.size or indices.size % k:
        raise InputError(f"{name}: {indices.size} joint indices and {weights.size} weights do not fit "
                         f"elementSize {k}")
    n = len(as_mesh(prim).GetPointsAttr().Get(Usd.TimeCode.EarliestTime()) or [])
    indices, weights = indices.reshape(-1, k), weights.reshape(-1, k)
    interp = query.GetInterpolation()
    if interp == UsdGeom.Tokens.constant and len(indices) == 1:
        indices, weights = np.repeat(indices, n, 0), np.repeat(weights, n, 0)
    elif interp != UsdGeom.Tokens.vertex or len(indices) != n:
        raise InputError(f"{name}: joint influences have {interp} interpolation for {len(indices)} elements; "
                         f"skinning needs vertex ({n}) or constant (1)")
    mesh_joints = list(query.GetJointOrder() or [])
    if mesh_joints:  # indices refer to the mesh's skel:joints: map them to skeleton order
        if indices.size and (indices.min() < 0 or indices.max() >= len(mesh_joints)):
            bad = int(indices.max() if indices.max() >= len(mesh_joints) else indices.min())
            raise InputError(f"{name}: joint index {bad} is out of range 0..{len(mesh_joints) - 1} (skel:joints)")
        pos = {j: i for i, j in enumerate(joints)}
        missing = [j for j in mesh_joints if j not in pos]
        if missing:
            raise InputError(f"{name}: skel:joints names {missing[0]!r}, which the skeleton does not have")
        indices = np.asarray([pos[j] for j in mesh_joints])[indices]
    skin = BodySkin(indices, weights, len(joints), name=name)
    stage_file = prim.GetStage().GetRootLayer().realPath or prim.GetStage().GetRootLayer().identifier
    return SkinnedBody(skin, [str(j) for j in joints], stage_file, str(skel.GetPath()), skel_query,
                       skel.GetPrim(), query, prim)


def read_body_skin(stage_file: str, prim_path: str) -> tuple[BodySkin, list[str]]:
    """(skin, joint names) of a skinned body mesh in a file (for scripts and tests)."""
    from refit_pipeline.usd.stage import get_prim, open_stage

    stage = open_stage(stage_file)  # held: prims do not keep their stage alive
    body = skinned_body(get_prim(stage, prim_path))
    if body is None:
        raise InputError(f"{stage_file}:{prim_path}: body is not skinned (no UsdSkel binding)")
    return body.skin, body.joints


_SIDE = re.compile(r"(?:^|[_.\-])([LR])$|(?:^|[_.\-])(left|right)$", re.IGNORECASE)


def joint_sides(joints: list[str]) -> np.ndarray:
    """(J,) int: +1 left, -1 right, 0 centre, from the last path element's suffix
    (``_L`` / ``_R``, ``.l`` / ``.r``, ``_left`` / ``_right``)."""
    out = np.zeros(len(joints), dtype=np.int64)
    for i, j in enumerate(joints):
        m = _SIDE.search(str(j).rsplit("/", 1)[-1])
        if m:
            s = (m.group(1) or m.group(2)).lower()
            out[i] = 1 if s in ("l", "left") else -1
    return out


@dataclass
class GarmentSkin:
    """What a skinned task file holds for one garment mesh prim (picklable).

    Attributes
    ----------
    skin : SkinWeights, (n, k)
    rest_points : (n, 3) float32
        Rest shape in the prim's local space (bind pose of the target).
    geom_bind : (4, 4) float64
        Prim local space -> skeleton space.
    skeleton_stage, skeleton_path : str
        The character's Skeleton (file, prim path).
    skeleton_placement : (4, 4) float64
        Local transform of the authored Skeleton prim under the garment root.
    joints : list of str
    info : dict
        Recorded as customData["refit"]["skinning"]: rest frame, matched fraction, ...
    """

    skin: SkinWeights
    rest_points: np.ndarray
    geom_bind: np.ndarray
    skeleton_stage: str
    skeleton_path: str
    skeleton_placement: np.ndarray
    joints: list
    info: dict


def _matrix(m: np.ndarray) -> Gf.Matrix4d:
    return Gf.Matrix4d(*[float(x) for x in np.asarray(m, dtype=np.float64).reshape(-1)])


def author_skinned_overs(layer: Sdf.Layer, root_path: str, skins: dict[str, GarmentSkin], task_file: Path,
                         posed: dict[str, dict]) -> None:
    """Author skinned garment prims into a task layer (inside an ``Sdf.ChangeBlock``).

    Parameters
    ----------
    root_path : the garment's root prim (becomes a SkelRoot with a Skeleton child).
    skins : {mesh prim path: GarmentSkin}
    task_file : the final path of the layer (the Skeleton reference is relative to it).
    posed : {mesh prim path: {time: (n, 3) local points}}, the per-pose refits.
    """
    root = Sdf.CreatePrimInLayer(layer, Sdf.Path(root_path))
    root.typeName = "SkelRoot"
    first = skins[sorted(skins)[0]]
    skel_path = Sdf.Path(root_path).AppendChild(SKELETON_NAME)
    skel = Sdf.CreatePrimInLayer(layer, skel_path)
    skel.specifier = Sdf.SpecifierDef
    skel.typeName = "Skeleton"
    skel.referenceList.Prepend(Sdf.Reference(asset_path_from(task_file, Path(first.skeleton_stage)),
                                             Sdf.Path(first.skeleton_path)))
    if not np.allclose(first.skeleton_placement, np.eye(4)):
        op = Sdf.AttributeSpec(skel, "xformOp:transform:refitPlacement", Sdf.ValueTypeNames.Matrix4d)
        op.default = _matrix(first.skeleton_placement)
        order = Sdf.AttributeSpec(skel, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, variability=Sdf.VariabilityUniform)
        order.default = Vt.TokenArray(["xformOp:transform:refitPlacement"])
    for prim_path in sorted(skins):
        gs = skins[prim_path]
        spec = Sdf.CreatePrimInLayer(layer, Sdf.Path(prim_path))
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["SkelBindingAPI"]))
        custom = dict(spec.customData)
        custom.setdefault("refit", {})
        refit = dict(custom["refit"])
        refit["skinning"] = gs.info
        custom["refit"] = refit
        spec.SetInfo("customData", custom)
        rest = np.ascontiguousarray(gs.rest_points, dtype=np.float32)
        pts = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray)
        pts.default = Vt.Vec3fArray.FromNumpy(rest)
        ext = Sdf.AttributeSpec(spec, "extent", Sdf.ValueTypeNames.Float3Array)
        ext.default = extent(rest)
        posed_attr = Sdf.AttributeSpec(spec, POSED_POINTS, Sdf.ValueTypeNames.Point3fArray)
        posed_attr.custom = True
        if posed.get(prim_path, {}).get(None) is not None:  # a static garment: its refit in the bind pose
            posed_attr.default = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(posed[prim_path][None], dtype=np.float32))
        for t in sorted(t for t in posed.get(prim_path, {}) if t is not None):
            layer.SetTimeSample(posed_attr.path, float(t),
                                Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(posed[prim_path][t], dtype=np.float32)))
        rel = Sdf.RelationshipSpec(spec, "skel:skeleton", custom=False)
        rel.targetPathList.Prepend(skel_path)
        k = gs.skin.element_size
        for name, type_name, values in (
                ("primvars:skel:jointIndices", Sdf.ValueTypeNames.IntArray,
                 Vt.IntArray.FromNumpy(np.ascontiguousarray(gs.skin.indices.reshape(-1), dtype=np.int32))),
                ("primvars:skel:jointWeights", Sdf.ValueTypeNames.FloatArray,
                 Vt.FloatArray.FromNumpy(np.ascontiguousarray(gs.skin.weights.reshape(-1), dtype=np.float32)))):
            a = Sdf.AttributeSpec(spec, name, type_name)
            a.default = values
            a.SetInfo("interpolation", UsdGeom.Tokens.vertex)
            a.SetInfo("elementSize", k)
        gb = Sdf.AttributeSpec(spec, "primvars:skel:geomBindTransform", Sdf.ValueTypeNames.Matrix4d)
        gb.default = _matrix(gs.geom_bind)
        jt = Sdf.AttributeSpec(spec, "skel:joints", Sdf.ValueTypeNames.TokenArray, variability=Sdf.VariabilityUniform)
        jt.default = Vt.TokenArray(list(gs.joints))


def posed_points_attr(prim: Usd.Prim) -> Usd.Attribute:
    """The attribute holding a refit's per-pose points: ``refit:posedPoints`` on a skinned
    refit, else ``points``."""
    attr = prim.GetAttribute(POSED_POINTS)
    return attr if attr and attr.HasAuthoredValue() else prim.GetAttribute("points")


def skinned_world_points(stage: Usd.Stage, mesh_path: str, times: list[float]) -> dict[float, np.ndarray]:
    """World points of a skinned mesh evaluated by UsdSkel (``ComputeSkinnedPoints``) per time.

    Raises
    ------
    InputError
        The prim is not under a SkelRoot, its skinning query is invalid or has no
        influences, or skinning fails at a time.
    """
    prim = stage.GetPrimAtPath(mesh_path)
    root = UsdSkel.Root.Find(prim) if prim else None
    if not prim or not root:
        raise InputError(f"{mesh_path}: not a mesh under a SkelRoot")
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkinningQuery(prim)
    if not query or not query.HasJointInfluences():
        raise InputError(f"{where(prim)}: UsdSkel finds no valid skinning query")
    skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    sq = cache.GetSkelQuery(skel)
    rest = as_mesh(prim).GetPointsAttr().Get(Usd.TimeCode.Default())
    out = {}
    for t in times:
        pts = Vt.Vec3fArray(rest)
        xf = sq.ComputeSkinningTransforms(t)
        if xf is None or not query.ComputeSkinnedPoints(xf, pts, t):
            raise InputError(f"{where(prim)}: UsdSkel skinning failed at time {t:g}")
        w = local_to_world(skel.GetPrim(), Usd.TimeCode(t))
        p = np.asarray(pts, dtype=np.float64)
        out[t] = p @ w[:3, :3] + w[3, :3]
    return out


#: pxr's own UsdSkel validators (usd-core 26.11)
SKEL_VALIDATORS = ("usdSkelValidators:SkelBindingApiValidator", "usdSkelValidators:SkelBindingApiAppliedValidator")


def skel_validator_errors(prim: Usd.Prim) -> list:
    """Errors of pxr's UsdSkel validators (:data:`SKEL_VALIDATORS`) on one prim."""
    from pxr import UsdValidation

    registry = UsdValidation.ValidationRegistry()
    errors = []
    for name in SKEL_VALIDATORS:
        validator = registry.GetOrLoadValidatorByName(name)
        if validator is not None:
            errors += [e for e in validator.Validate(prim) if e.GetType() == UsdValidation.ValidationErrorType.Error]
    return errors


def validate_joint_influences(prim: Usd.Prim) -> list[str]:
    """Problems of a mesh's authored skin (empty when clean): joint indices within the
    joint count (UsdSkel's ValidateJointIndices rule), pxr's UsdSkel validators, and
    weights finite, >= 0, summing to 1."""
    problems = []
    binding = UsdSkel.BindingAPI(prim)
    skel = binding.GetInheritedSkeleton()
    joints = binding.GetJointsAttr().Get() or (skel.GetJointsAttr().Get() if skel else None) or []
    idx = binding.GetJointIndicesPrimvar().Get()
    w = binding.GetJointWeightsPrimvar().Get()
    if idx is None or w is None:
        return [f"{where(prim)}: no joint indices / weights"]
    # UsdSkelValidateJointIndices is not wrapped in the usd-core wheel: the same test in numpy
    ia = np.asarray(idx, dtype=np.int64)
    if ia.size and (ia.min() < 0 or ia.max() >= len(joints)):
        bad = int(ia.max() if ia.max() >= len(joints) else ia.min())
        problems.append(f"{where(prim)}: joint index {bad} is out of range 0..{len(joints) - 1}")
    problems += [f"{where(prim)}: {e.GetMessage()}" for e in skel_validator_errors(prim)]
    k = binding.GetJointWeightsPrimvar().GetElementSize()
    wa = np.asarray(w, dtype=np.float64)
    if k <= 0 or wa.size % k:
        return problems + [f"{where(prim)}: {wa.size} weights for elementSize {k}"]
    wa = wa.reshape(-1, k)
    if not np.isfinite(wa).all() or (wa < 0).any():
        problems.append(f"{where(prim)}: joint weights are not all finite and >= 0")
    elif np.abs(wa.sum(axis=1) - 1).max() > 1e-4:
        problems.append(f"{where(prim)}: joint weights do not sum to 1 (off by up to "
                        f"{np.abs(wa.sum(axis=1) - 1).max():.3g})")
    return problems
