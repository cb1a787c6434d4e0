"""Summaries of a stage for ``refit-pipeline inspect``."""

from __future__ import annotations

from typing import Any

from pxr import Usd, UsdGeom, UsdSkel

from refit_pipeline.errors import InputError
from refit_pipeline.usd.mesh import points_time_samples, read_topology
from refit_pipeline.usd.stage import open_stage, stage_units


def format_frames(times: list[float]) -> str:
    """``first-last`` of a sorted list of time codes."""
    return f"{times[0]:g}" if len(times) == 1 else f"{times[0]:g}-{times[-1]:g}"


def inspect_stage(path: str) -> dict[str, Any]:
    """Stage metadata, Mesh prims (points, connectivity fingerprint, time samples, primvars,
    subsets, skel binding), skeletons and animations, and variant sets (e.g. of an
    assembly layer written by ``run``).
    """
    stage = open_stage(path)
    units = stage_units(stage)
    info: dict[str, Any] = {
        "stage": path,
        "defaultPrim": str(stage.GetDefaultPrim().GetPath()) if stage.GetDefaultPrim() else None,
        "metersPerUnit": units.meters_per_unit,
        "upAxis": units.up_axis,
        "timeCodesPerSecond": stage.GetTimeCodesPerSecond(),
        "timeCodeRange": [stage.GetStartTimeCode(), stage.GetEndTimeCode()] if stage.HasAuthoredTimeCodeRange() else None,
        "compositionErrors": [str(e) for e in stage.GetCompositionErrors()],
        "meshes": [],
        "skeletons": [],
        "variantSets": [],
    }
    for prim in stage.Traverse():
        vsets = prim.GetVariantSets()
        for name in vsets.GetNames():
            vset = vsets.GetVariantSet(name)
            info["variantSets"].append({"prim": str(prim.GetPath()), "name": name,
                                        "variants": list(vset.GetVariantNames()),
                                        "selection": vset.GetVariantSelection()})
        if prim.IsA(UsdGeom.Mesh):
            info["meshes"].append(_mesh_info(prim))
        elif prim.IsA(UsdSkel.Skeleton):
            skel = UsdSkel.Skeleton(prim)
            anim_rel = UsdSkel.BindingAPI(prim).GetAnimationSourceRel()
            anim_targets = anim_rel.GetTargets() if anim_rel else []
            anim_times: list[float] = []
            if anim_targets:
                anim_prim = stage.GetPrimAtPath(anim_targets[0])
                if anim_prim and anim_prim.IsA(UsdSkel.Animation):
                    cache = UsdSkel.Cache()
                    aq = cache.GetAnimQuery(UsdSkel.Animation(anim_prim))
                    anim_times = list(aq.GetJointTransformTimeSamples()) if aq else []
            info["skeletons"].append({
                "path": str(prim.GetPath()),
                "joints": len(skel.GetJointsAttr().Get() or []),
                "animation": str(anim_targets[0]) if anim_targets else None,
                "animationTimeSamples": len(anim_times),
                "animationFrames": format_frames(anim_times) if anim_times else None,
            })
    return info


def _mesh_info(prim: Usd.Prim) -> dict[str, Any]:
    mesh = UsdGeom.Mesh(prim)
    entry: dict[str, Any] = {"path": str(prim.GetPath())}
    try:
        topo = read_topology(prim)
        entry.update(points=topo.num_points, faces=int(len(topo.counts)), fingerprint=topo.fingerprint,
                     faceSizes=sorted({int(c) for c in set(topo.counts.tolist())}))
    except InputError as exc:
        entry["error"] = str(exc)
    times = points_time_samples(prim)
    entry["timeSamples"] = len(times)
    entry["frames"] = format_frames(times) if times else None
    entry["primvars"] = sorted(
        f"{pv.GetPrimvarName()} ({pv.GetInterpolation()}{', indexed' if pv.IsIndexed() else ''})"
        for pv in UsdGeom.PrimvarsAPI(prim).GetPrimvarsWithAuthoredValues())
    subsets = UsdGeom.Subset.GetAllGeomSubsets(UsdGeom.Imageable(prim))
    entry["subsets"] = sorted(
        f"{s.GetPrim().GetName()} ({s.GetFamilyNameAttr().Get() or 'no family'}, "
        f"{len(s.GetIndicesAttr().Get() or [])} {s.GetElementTypeAttr().Get()}s)" for s in subsets)
    skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    if skel:
        binding = UsdSkel.BindingAPI(prim)
        entry["skel"] = {
            "skeleton": str(skel.GetPath()),
            "skelRoot": str(UsdSkel.Root.Find(prim).GetPath()) if UsdSkel.Root.Find(prim) else None,
            "blendShapes": list(binding.GetBlendShapesAttr().Get() or []),
        }
    del mesh
    return entry


def format_inspect(info: dict[str, Any]) -> str:
    """Human-readable text of :func:`inspect_stage`'s result."""
    lines = [
        f"stage: {info['stage']}",
        f"  defaultPrim: {info['defaultPrim']}  metersPerUnit: {info['metersPerUnit']:g}  upAxis: {info['upAxis']}  "
        f"timeCodesPerSecond: {info['timeCodesPerSecond']:g}"
        + (f"  range: {info['timeCodeRange'][0]:g}-{info['timeCodeRange'][1]:g}" if info["timeCodeRange"] else ""),
    ]
    for e in info["compositionErrors"]:
        lines.append(f"  composition error: {e}")
    for m in info["meshes"]:
        lines.append(f"mesh {m['path']}")
        if "error" in m:
            lines.append(f"  ERROR: {m['error']}")
        else:
            lines.append(f"  points: {m['points']}  faces: {m['faces']} (sizes {m['faceSizes']})  "
                         f"connectivity: {m['fingerprint']}")
        if m["frames"]:
            frames = f" (frames {m['frames']})"
        elif "skel" in m:
            frames = f" (skinned: animated by {m['skel']['skeleton']})"
        else:
            frames = " (static)"
        lines.append(f"  points time samples: {m['timeSamples']}{frames}")
        if m["primvars"]:
            lines.append(f"  primvars: {', '.join(m['primvars'])}")
        if m["subsets"]:
            lines.append(f"  subsets: {', '.join(m['subsets'])}")
        if "skel" in m:
            s = m["skel"]
            lines.append(f"  skel: skeleton {s['skeleton']} under {s['skelRoot']}"
                         + (f", blend shapes {', '.join(s['blendShapes'])}" if s["blendShapes"] else ""))
    for v in info["variantSets"]:
        lines.append(f"variant set {v['prim']}{{{v['name']}}}: {', '.join(v['variants'])} "
                     f"(selected: {v['selection'] or 'none'})")
    for s in info["skeletons"]:
        lines.append(f"skeleton {s['path']}: {s['joints']} joints, animation {s['animation']} "
                     f"({s['animationTimeSamples']} time samples"
                     + (f", frames {s['animationFrames']})" if s["animationFrames"] else ")"))
    return "\n".join(lines)
