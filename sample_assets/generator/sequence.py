"""The sample animation: the characters' four key poses played as one sequence, and garments
posed through it by a rig (issue #27's sample and bench).

- :func:`key_time` maps a sequence frame (1..N) to the sample's key-pose time code (1..4);
  the skeleton animation is interpolated there by USD (rotations slerped).
- :class:`Character` evaluates a sample character's body at any time code with UsdSkel.
- :func:`rigged_sequence` poses a garment modelled on the source character as a rig would:
  weights transferred from the body at the first frame, then linear blend skinning; a
  layered outfit's outer layer is then pushed outside the inner one per frame, as the
  generator does for the authored poses.
- :func:`write_character_layer` and :func:`write_garment_sequence` write the sequence as USD:
  a layer per character that sublayers its stage and holds the animation resampled at every
  frame, and the garment's points at every frame (a point cache, what an animation
  department hands over).

Needs refit_pipeline (for the skinning maths and the USD readers) besides the generator's own
modules; nothing here needs the MakeHuman data.
"""

from __future__ import annotations

import os

import numpy as np

FRAMES = 48  # frames of the sample sequence
KEY_TIMES = (1.0, 4.0)  # the key poses' time codes (rest, walk, arms raised, seated)


def key_time(frame: float, frames: int = FRAMES) -> float:
    """The key-pose time code a sequence frame (1..``frames``) plays."""
    a, b = KEY_TIMES
    return a + (b - a) * (frame - 1.0) / (frames - 1.0)


class Character:
    """One sample character's body at any time code, skinned by its rig (UsdSkel).

    Parameters
    ----------
    name : str
        A sample character (``sample_assets/characters/<name>.usdc``).
    stage : path, optional
        Another stage with that character's body at /Character/Body (a sequence layer).
    """

    def __init__(self, name: str, stage: str | os.PathLike | None = None):
        from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415
        from refit_pipeline.usd.skel import BodyEvaluator  # noqa: PLC0415
        from refit_pipeline.usd.skinning import skinned_body  # noqa: PLC0415
        from refit_pipeline.usd.stage import get_prim, open_stage  # noqa: PLC0415

        characters = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "characters")
        self.name = name
        self.stage = open_stage(stage or os.path.join(characters, f"{name}.usdc"))
        prim = get_prim(self.stage, "/Character/Body")
        self.evaluator = BodyEvaluator(prim)
        self.skinned = skinned_body(prim)
        self.mesh = load_mesh(os.path.join(characters, f"{name}_baked.usdc"), "/Character/Body", 1)[0]

    def body(self, t: float):
        """The body Mesh at time code ``t``."""
        from pxr import Usd  # noqa: PLC0415

        return self.mesh.with_points(self.evaluator.points(Usd.TimeCode(t)))

    def world_transforms(self, t: float) -> np.ndarray:
        """(J,4,4) skinning transforms composed with the skeleton's local-to-world."""
        from pxr import Usd  # noqa: PLC0415

        tc = Usd.TimeCode(t)
        return self.skinned.skinning_transforms(tc) @ self.skinned.skeleton_to_world(tc)


def rigged_sequence(meshes: list, source: Character, times: list[float]) -> list[list]:
    """The garment(s) posed by a rig: weights transferred at ``times[0]``, then LBS.

    Parameters
    ----------
    meshes : list of Mesh
        The garment(s) on ``source`` at ``times[0]`` (a layered outfit inner first).

    Returns
    -------
    list of list of Mesh: one list (one mesh per garment) per time
    """
    from refit_pipeline.geometry.skinning import (  # noqa: PLC0415
        TransferOptions,
        linear_blend_skinning,
        transfer_weights,
        unpose,
    )

    # the rig of the committed sample animation: the transfer without the distance smoothing,
    # so that rebuilding reproduces sequences/ and bench_sequence's figures stay comparable
    rig = TransferOptions(smoothing_ratio=0.0)
    skin = transfer_weights(meshes, source.body(times[0]), source.skinned.skin, rig).skin
    rest = unpose(np.concatenate([m.points for m in meshes]), skin, source.world_transforms(times[0]))
    cuts = np.cumsum([0] + [m.n_vertices for m in meshes])
    poses = []
    for t in times:
        pts = linear_blend_skinning(rest, skin, source.world_transforms(t))
        pose = [m.with_points(pts[a:b]) for m, a, b in zip(meshes, cuts[:-1], cuts[1:])]
        poses.append(layers_in_order(pose) if len(pose) > 1 else pose)
    return poses


def layers_in_order(pose: list) -> list:
    """Each outer layer pushed outside the ones under it, as the generator does for the authored
    poses (``posing.push_outside_layer``, 0.8 cm): skinning alone crushes layered garments at the
    shoulders, and a source out of layer order is not what a rig hands over."""
    from geom import adjacency  # noqa: PLC0415
    from posing import push_outside_layer  # noqa: PLC0415

    def quads(m) -> np.ndarray:
        t = m.topology
        assert np.all(t.face_vertex_counts == 4), f"{m.name}: the generator's layer push takes quads"
        return t.face_vertex_indices.reshape(-1, 4)

    out = [pose[0]]
    for m in pose[1:]:
        pts = m.points
        for inner in out:
            pts = push_outside_layer(pts, inner.points, quads(inner), 0.8, adjacency(quads(m), m.n_vertices))
        out.append(m.with_points(pts))
    return out


def write_character_layer(character_usdc: str, out_path: str, frames: int = FRAMES,
                          anim_prim: str = "/Character/Skeleton/Anim") -> None:
    """A layer playing a character's key poses over ``frames`` frames.

    It sublayers ``character_usdc`` (path written relative to the layer) and holds the
    SkelAnimation's animated attributes resampled at every frame 1..``frames`` (USD's
    interpolation between the key poses, read at :func:`key_time`), so every frame is a time
    sample of the body, as the pipeline requires.
    """
    from pxr import Sdf, Usd  # noqa: PLC0415

    source = Usd.Stage.Open(character_usdc)
    anim = source.GetPrimAtPath(anim_prim)
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    layer.defaultPrim = source.GetDefaultPrim().GetName()
    layer.startTimeCode, layer.endTimeCode = 1, frames
    layer.framesPerSecond = layer.timeCodesPerSecond = source.GetTimeCodesPerSecond()
    layer.documentation = (f"The key poses of {os.path.basename(character_usdc)} played over {frames} frames "
                           "(sample_assets/generator/sequence.py)")
    stage = Usd.Stage.Open(layer)
    over = stage.OverridePrim(anim_prim)
    for attr in anim.GetAttributes():
        if attr.GetNumTimeSamples() < 2:
            continue
        dst = over.CreateAttribute(attr.GetName(), attr.GetTypeName())
        for f in range(1, frames + 1):
            dst.Set(attr.Get(Usd.TimeCode(key_time(f, frames))), Usd.TimeCode(f))
    del stage  # the sublayer is added last: relative to out_path, it resolves only once exported
    layer.subLayerPaths.append(os.path.relpath(character_usdc, os.path.dirname(out_path)).replace(os.sep, "/"))
    layer.Export(out_path)


def write_garment_sequence(garment_usdc: str, prims: list[str], poses: list[list], out_path: str) -> None:
    """The garment stage with its points replaced by ``poses`` (frame k+1 = ``poses[k]``).

    Everything else (connectivity, UVs, primvars, subsets, the source character) is copied.
    The garment prims must have no transform of their own (world = local points).
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: PLC0415

    layer = Sdf.Layer.CreateAnonymous(".usdc")
    layer.TransferContent(Sdf.Layer.FindOrOpen(garment_usdc))
    stage = Usd.Stage.Open(layer)
    frames = len(poses)
    for i, path in enumerate(prims):
        prim = stage.GetPrimAtPath(path)
        assert UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(1) == Gf.Matrix4d(1), path
        attr = UsdGeom.Mesh(prim).GetPointsAttr()
        attr.Clear()
        extent = UsdGeom.Mesh(prim).GetExtentAttr()
        extent.Clear()
        for f, pose in enumerate(poses, start=1):
            pts = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pose[i].points, dtype=np.float32))
            attr.Set(pts, Usd.TimeCode(f))
            extent.Set(UsdGeom.PointBased.ComputeExtent(pts), Usd.TimeCode(f))
    layer.startTimeCode, layer.endTimeCode = 1, frames
    layer.documentation = (f"{os.path.basename(garment_usdc)} posed by its rig over {frames} frames "
                           "(sample_assets/generator/sequence.py)")
    layer.Export(out_path)
