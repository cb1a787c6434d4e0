"""Builders for small synthetic USD stages used by the USD and pipeline tests.

Everything is written with the real ``pxr`` API to real files so the code under test
opens, composes and locks genuine layers. Meshes are tiny (about a hundred vertices)
to keep the suite fast.

Characters are "cube spheres" (a subdivided cube pushed onto an ellipsoid: all quads,
closed, genus 0) that share connectivity and differ in shape. Garments are open
tubes around the body's middle with an indexed faceVarying ``st`` (one seam), a
``region`` GeomSubset family and a vertex ``primvars:refit:tightness``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt


def cube_sphere(n: int = 4, radii=(10.0, 18.0, 8.0)):
    """Quad cube-sphere.

    Returns
    -------
    points : (v, 3) float64
    counts : (f,) int32, all 4
    indices : (4 f,) int32
    """
    verts: dict[tuple[int, int, int], int] = {}
    pts = []
    faces = []

    def vid(key):
        if key not in verts:
            verts[key] = len(pts)
            pts.append(key)
        return verts[key]

    # integer lattice on the cube surface [-n, n]^3 with step 2, so shared edges dedupe
    for axis in range(3):
        for sign in (-1, 1):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            for i in range(n):
                for j in range(n):
                    quad = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        c = [0, 0, 0]
                        c[axis] = sign * n
                        c[u_ax] = -n + 2 * (i + di)
                        c[v_ax] = -n + 2 * (j + dj)
                        quad.append(vid(tuple(c)))
                    # orient outward
                    if (sign > 0) == (axis == 1):
                        quad = quad[::-1]
                    faces.append(quad)
    p = np.asarray(pts, dtype=np.float64)
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    p *= np.asarray(radii, dtype=np.float64)
    counts = np.full(len(faces), 4, dtype=np.int32)
    indices = np.asarray(faces, dtype=np.int32).ravel()
    return p, counts, indices


def tube(radius=(12.0, 10.0), height=(-5.0, 5.0), around: int = 12, rows: int = 3):
    """Open quad tube around the Y axis with a UV seam at angle 0.

    Returns
    -------
    points : (v, 3) float64
    counts : (f,) int32
    indices : (4 f,) int32
    uv : (m, 2) float32, m = (around + 1) * (rows + 1)
    uv_indices : (4 f,) int32
    """
    pts = []
    for r in range(rows + 1):
        y = height[0] + (height[1] - height[0]) * r / rows
        for a in range(around):
            t = 2 * np.pi * a / around
            pts.append((radius[0] * np.cos(t), y, radius[1] * np.sin(t)))
    uv = [(a / around, r / rows) for r in range(rows + 1) for a in range(around + 1)]
    faces, uvf = [], []
    for r in range(rows):
        for a in range(around):
            a1 = (a + 1) % around
            faces.append([r * around + a, r * around + a1, (r + 1) * around + a1, (r + 1) * around + a])
            w = around + 1
            uvf.append([r * w + a, r * w + a + 1, (r + 1) * w + a + 1, (r + 1) * w + a])
    return (
        np.asarray(pts, dtype=np.float64),
        np.full(len(faces), 4, dtype=np.int32),
        np.asarray(faces, dtype=np.int32).ravel(),
        np.asarray(uv, dtype=np.float32),
        np.asarray(uvf, dtype=np.int32).ravel(),
    )


def frame_offset(frame: float) -> np.ndarray:
    """Rigid per-frame motion of every synthetic character (a walk along +X)."""
    return np.array([0.5 * frame, 0.0, 0.0])


def _new_stage(path: Path, *, meters_per_unit=0.01, up_axis="Y", frames=None):
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    UsdGeom.SetStageUpAxis(stage, up_axis)
    if frames:
        stage.SetStartTimeCode(min(frames))
        stage.SetEndTimeCode(max(frames))
        stage.SetTimeCodesPerSecond(24)
    return stage


def _set_points(mesh: UsdGeom.Mesh, per_frame: dict[float, np.ndarray] | None, rest: np.ndarray,
                default: bool = False):
    attr = mesh.CreatePointsAttr()
    if per_frame is None or default:
        attr.Set(Vt.Vec3fArray.FromNumpy(rest.astype(np.float32)))
    if per_frame is None:
        return
    for t, p in per_frame.items():
        attr.Set(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)), t)
        lo, hi = p.min(axis=0), p.max(axis=0)
        mesh.CreateExtentAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)]), t)


def body_points(scale=(1.0, 1.0, 1.0), frame: float | None = None, n: int = 4) -> np.ndarray:
    """World points of a synthetic character body, (v, 3)."""
    p, _, _ = cube_sphere(n)
    p = p * np.asarray(scale)
    if frame is not None:
        p = p + frame_offset(frame)
    return p


def write_baked_character(path: Path, scale=(1.0, 1.0, 1.0), frames=(1, 2, 3), *, n: int = 4,
                          prim_path="/Character/Body", meters_per_unit=0.01, up_axis="Y",
                          break_topology=False) -> Path:
    """A character whose body Mesh carries baked points time samples."""
    stage = _new_stage(path, meters_per_unit=meters_per_unit, up_axis=up_axis, frames=frames)
    root = UsdGeom.Xform.Define(stage, Sdf.Path(prim_path).GetParentPath())
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, prim_path)
    _, counts, indices = cube_sphere(n)
    if break_topology:
        # same point count, different connectivity: flip one quad's winding
        indices = indices.copy()
        indices[:4] = indices[:4][::-1]
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
    per_frame = {float(f): body_points(scale, f, n) for f in frames} if frames else None
    _set_points(mesh, per_frame, body_points(scale, None, n))
    stage.GetRootLayer().Save()
    return path


def write_skel_character(path: Path, scale=(1.0, 1.0, 1.0), frames=(1, 2, 3), *, n: int = 4,
                         with_blendshape=False, rigid=False) -> Path:
    """A character whose body is skinned to a 1-joint skeleton that walks along +X.

    The joint's translation per frame equals :func:`frame_offset`, so the skinned world
    points equal :func:`body_points` (plus the blend shape offset if requested), and
    the skeleton prim carries an extra parent transform to exercise skeleton-space to
    world conversion.
    """
    stage = _new_stage(path, frames=frames)
    root = UsdSkel.Root.Define(stage, "/Character")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Character/Skeleton")
    # The skeleton lives 3 cm up; its joint rest pose moves it 3 cm down again.
    UsdGeom.Xformable(skel).AddTranslateOp().Set(Gf.Vec3d(0, 3, 0))
    skel.CreateJointsAttr(["root"])
    ident = Gf.Matrix4d(1)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, -3, 0))]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, -3, 0))]))
    anim = UsdSkel.Animation.Define(stage, "/Character/Skeleton/Anim")
    anim.CreateJointsAttr(["root"])
    for f in frames:
        off = frame_offset(f)
        anim.CreateTranslationsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(off[0], off[1] - 3, off[2])]), float(f))
    anim.CreateRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0)]))
    anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)]))
    skel_binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    skel_binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    mesh = UsdGeom.Mesh.Define(stage, "/Character/Body")
    p, counts, indices = cube_sphere(n)
    p = p * np.asarray(scale)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
    # Skinned points are in skeleton space, which sits 3 cm up in world space.
    p = p - np.array([0.0, 3.0, 0.0])
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    if rigid:  # constant influences: UsdSkel treats the mesh as rigidly deformed
        binding.CreateJointIndicesPrimvar(constant=True, elementSize=1).Set(Vt.IntArray([0]))
        binding.CreateJointWeightsPrimvar(constant=True, elementSize=1).Set(Vt.FloatArray([1.0]))
    else:  # vertex-varying influences, all on the single joint
        binding.CreateJointIndicesPrimvar(constant=False, elementSize=1).Set(Vt.IntArray([0] * len(p)))
        binding.CreateJointWeightsPrimvar(constant=False, elementSize=1).Set(Vt.FloatArray([1.0] * len(p)))
    binding.CreateGeomBindTransformAttr(ident)
    if with_blendshape:
        bs = UsdSkel.BlendShape.Define(stage, "/Character/Body/Belly")
        # push the first 3 points outwards by 1 cm at full weight
        bs.CreateOffsetsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 1)] * 3))
        bs.CreatePointIndicesAttr(Vt.IntArray([0, 1, 2]))
        binding.CreateBlendShapesAttr(["belly"])
        binding.CreateBlendShapeTargetsRel().SetTargets([bs.GetPath()])
        anim.CreateBlendShapesAttr(["belly"])
        anim.CreateBlendShapeWeightsAttr().Set(Vt.FloatArray([1.0]))
    stage.GetRootLayer().Save()
    return path


def garment_points(frame: float | None, around=12, rows=3) -> np.ndarray:
    p, *_ = tube(around=around, rows=rows)
    if frame is not None:
        p = p + frame_offset(frame)
    return p


def write_garment(path: Path, frames=(1, 2, 3), *, name="Tshirt", root="Garment",
                  meters_per_unit=0.01, up_axis="Y", radius=(12.0, 10.0), height=(-5.0, 5.0),
                  tightness=True, root_translate=None, default=False) -> Path:
    """A tube garment at ``/<root>/<name>`` posed on the scale-1 character.

    ``root_translate`` adds a transform on the root Xform (points are then authored
    in local space so that world space is unchanged).
    """
    stage = _new_stage(path, meters_per_unit=meters_per_unit, up_axis=up_axis, frames=frames)
    xf = UsdGeom.Xform.Define(stage, f"/{root}")
    stage.SetDefaultPrim(xf.GetPrim())
    shift = np.zeros(3)
    if root_translate is not None:
        xf.AddTranslateOp().Set(Gf.Vec3d(*root_translate))
        shift = np.asarray(root_translate, dtype=np.float64)
    mesh = UsdGeom.Mesh.Define(stage, f"/{root}/{name}")
    p, counts, indices, uv, uvi = tube(radius=radius, height=height)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
    per_frame = {float(f): p + frame_offset(f) - shift for f in frames} if frames else None
    _set_points(mesh, per_frame, p - shift, default)
    pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                 UsdGeom.Tokens.faceVarying)
    pv.Set(Vt.Vec2fArray.FromNumpy(uv))
    pv.SetIndices(Vt.IntArray.FromNumpy(uvi))
    if tightness:
        tp = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("refit:tightness", Sdf.ValueTypeNames.FloatArray,
                                                     UsdGeom.Tokens.vertex)
        tp.Set(Vt.FloatArray.FromNumpy(np.linspace(0.5, 1.5, len(p)).astype(np.float32)))
    nf = len(counts)
    UsdGeom.Subset.CreateGeomSubset(mesh, "collar", UsdGeom.Tokens.face,
                                    Vt.IntArray(list(range(nf - 12, nf))), "region")
    UsdGeom.Subset.CreateGeomSubset(mesh, "body", UsdGeom.Tokens.face,
                                    Vt.IntArray(list(range(nf - 12))), "region")
    stage.GetRootLayer().Save()
    return path


def write_sample_like_set(root: Path, frames=(1, 2, 3)) -> dict[str, Path]:
    """Three baked characters, one skinned character and two garments, like sample_assets."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "characters").mkdir(exist_ok=True)
    (root / "garments").mkdir(exist_ok=True)
    out = {
        "base": write_baked_character(root / "characters/base.usdc", (1.0, 1.0, 1.0), frames),
        "wide": write_baked_character(root / "characters/wide.usdc", (1.2, 1.0, 1.1), frames),
        "tall": write_skel_character(root / "characters/tall.usda", (0.95, 1.15, 1.0), frames),
        "shirt": write_garment(root / "garments/shirt.usdc", frames, name="Shirt"),
        "jacket": write_garment(root / "garments/jacket.usda", frames, name="Jacket",
                                radius=(13.0, 11.0), height=(-4.0, 4.0)),
    }
    return out
