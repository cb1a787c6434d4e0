"""Skinned refits in a job: which frame gives the rest shape, and the garment skins.

Rest shape (our choice, the issue leaves it open): the garment's rest shape on a target
is its refit at the garment frame whose target pose is nearest the skeleton's bind pose
(smallest mean distance between the skinned body and the body in its bind pose),
*unposed* by inverting the linear blend skinning with the transferred weights. On the
sample characters frame 1 is the bind pose itself (3e-5 cm away), so the unposing is
the identity there to round-off; a garment modelled only in other poses still gets a
rest shape, exact at that frame by construction. Weights are transferred at that same
frame, from the body as posed there, so the match uses the pose the refit was made in.
Refitting to the bind-pose body directly was not chosen: it needs a garment pose on the
source in the bind pose, which a garment modelled only in, say, a walk does not have.
"""

from __future__ import annotations

import logging

import numpy as np

from refit_pipeline.errors import InputError

log = logging.getLogger(__name__)

_said: set = set()  # (stage, character, reason) already logged by this process


def _once(reason: str, body, message: str) -> None:
    key = (body.ref.stage, body.ref.name, reason)
    if key not in _said:  # one line per body, not per unit or frame chunk
        _said.add(key)
        log.info(message, body.ref.stage, body.ref.name)


def transfer_options(spec: dict):
    """TransferOptions from the ``skinning`` options (unset keys: the engine's defaults)."""
    from refit_pipeline.geometry.skinning import TransferOptions
    from refit_pipeline.pipeline.solver_defaults import options_from

    return options_from(TransferOptions, spec)


def skinning_target(body, times: list[float | None]):
    """(SkinnedBody, rest frame) for a job's target body, or None (point cache).

    ``body`` is the job's opened body (execute._Body). The rest frame is None for a static
    garment: it is refit on the body's bind pose (``_Body.mesh(None)``) and that refit is its
    rest shape. None is returned, with one log line, for a body without UsdSkel skinning or
    a body in other units than the garment (skeleton transforms are not converted).

    Raises
    ------
    InputError
        The body is skinned but its skin is unusable (see :func:`usd.skinning.skinned_body`).
    """
    from pxr import Usd

    from refit_pipeline.usd.skinning import skinned_body

    sb = skinned_body(body.evaluator.prim)
    if sb is None:
        _once("plain", body, "%s: body of %r is not UsdSkel-skinned; its refits stay point caches")
        return None
    timed = [t for t in times if t is not None]
    if not np.allclose(body.matrix, np.eye(3)):
        _once("units", body, "%s: body of %r is in other units or up axis than the garment; its refits stay "
              "point caches (skinning does not convert skeletons)")
        return None
    if not timed:  # a static garment, modelled on the bind pose: its refit there is the rest shape
        return sb, None
    bind = sb.bind_points_world()
    gaps = [float(np.linalg.norm(body.evaluator.points(Usd.TimeCode(t * body.time_scale)) - bind, axis=1).mean())
            for t in timed]
    return sb, timed[int(np.argmin(gaps))]


def garment_skins(pieces, tc, parts_world: list[np.ndarray], body_mesh, body, sb, rest_time: float,
                  spec: dict) -> dict[str, object]:
    """Transfer weights to the unit's pieces (one transfer for all: a layer group shares it),
    unpose them and return ``{prim path: GarmentSkin}``.

    Parameters
    ----------
    pieces : list of GarmentPiece (all garments of the unit)
    tc : the garment time code of ``rest_time``
    parts_world : per piece (n_i, 3) world refit points at ``rest_time``
    body_mesh : engine Mesh of the target at ``rest_time``
    rest_time : the garment frame of the rest shape; None: the bind pose (a static garment,
        whose refit needs no unposing)
    body : execute._Body of the target; sb : its SkinnedBody
    spec : the ``skinning`` options
    """
    from pxr import Usd

    from refit_pipeline.geometry.skinning import transfer_weights, unpose
    from refit_pipeline.usd.mesh import local_to_world
    from refit_pipeline.usd.skinning import GarmentSkin

    meshes = [p.engine_mesh(w) for p, w in zip(pieces, parts_world)]
    result = transfer_weights(meshes, body_mesh, sb.skin, transfer_options(spec))
    if rest_time is None:  # the bind pose: the refit is the rest shape, nothing to unpose
        skel_world, xforms = sb.skeleton_to_world(Usd.TimeCode.EarliestTime()), None
    else:
        btc = Usd.TimeCode(rest_time * body.time_scale)
        xforms = sb.skinning_transforms(btc)
        skel_world = sb.skeleton_to_world(btc)
    world_to_skel = np.linalg.inv(skel_world)
    offsets = np.cumsum([0] + [m.n_vertices for m in meshes])
    out = {}
    for i, (p, world) in enumerate(zip(pieces, parts_world)):
        skin = result.per_garment[i]
        posed_skel = world @ world_to_skel[:3, :3] + world_to_skel[3, :3]
        rest_skel = posed_skel if xforms is None else unpose(posed_skel, skin, xforms)
        rest_world = rest_skel @ skel_world[:3, :3] + skel_world[3, :3]
        if not np.isfinite(rest_world).all():
            raise InputError(f"{p.name}: unposing the refit at frame {rest_time} gave non-finite points")
        mesh_world = local_to_world(p.prim, tc)
        root_world = local_to_world(p.prim.GetStage().GetPrimAtPath(_root_of(p.prim)), tc)
        matched = result.matched[offsets[i]:offsets[i + 1]]
        filled = [f for f in result.filled_pieces if f["garment"] == i]
        for f in filled:
            log.warning("%s: a piece of %d vertices has no vertex near the body of %r; it copies the weights of "
                        "the nearest matched vertex (%.3g away)", p.name, f["vertices"], body.ref.name, f["distance"])
        info = {"restFrame": "bind pose" if rest_time is None else float(rest_time), "matchedPercent": round(float(matched.mean() * 100), 3),
                "filledPieces": len(filled), "maxInfluences": skin.element_size,
                "matchRadius": float(f"{result.max_distance:.6g}")}
        out[p.path] = GarmentSkin(
            skin=skin, rest_points=p.to_local(rest_world, tc).astype(np.float32),
            geom_bind=mesh_world @ world_to_skel, skeleton_stage=sb.skeleton_stage,
            skeleton_path=sb.skeleton_path, skeleton_placement=skel_world @ np.linalg.inv(root_world),
            joints=sb.joints, info=info)
    return out


def _root_of(prim) -> str:
    path = prim.GetPath()
    return str(path.GetPrefixes()[0])
