"""Checks of the committed sample assets (sample_assets/): files, topology, poses, garments, layers."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdSkel  # noqa: E402

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sample_assets")
CHARACTERS = ["adult_male", "adult_female", "teen_male", "teen_female", "child", "heavy_adult", "elder"]
GARMENTS = {"tshirt": ("Tshirt", "adult_male"), "hoodie": ("Hoodie", "adult_male"),
            "jeans": ("Jeans", "adult_male"), "skirt": ("Skirt", "adult_female"),
            "tshirt_lowpoly": ("Tshirt_lowpoly", "adult_male"), "skirt_lowpoly": ("Skirt_lowpoly", "adult_female")}
# low-poly garments: their dense sibling and the vertex cap (character-creator proxies, game assets)
LOWPOLY = {"tshirt_lowpoly": ("tshirt", 3000), "skirt_lowpoly": ("skirt", 1000)}


_STAGES = {}


def _open(rel):
    """Open (and keep alive: prims of a collected stage turn invalid) a stage under sample_assets/."""
    if rel not in _STAGES:
        path = os.path.join(ROOT, rel)
        assert os.path.exists(path), path
        stage = Usd.Stage.Open(path)
        assert stage is not None
        _STAGES[rel] = stage
    return _STAGES[rel]


@pytest.fixture(scope="module")
def manifest():
    with open(os.path.join(ROOT, "manifest.json")) as f:
        return json.load(f)


@pytest.fixture(scope="module")
def n_poses(manifest):
    return int(manifest["timeCodes"]["end"])


def _tris(counts, idx):
    counts = np.asarray(counts)
    idx = np.asarray(idx)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = []
    for k in range(1, counts.max() - 1):
        s = starts[counts > k + 1]
        out.append(np.stack([idx[s], idx[s + k], idx[s + k + 1]], 1))
    return np.concatenate(out)


def _mesh_arrays(mesh, t=Usd.TimeCode.Default()):
    return (np.asarray(mesh.GetPointsAttr().Get(t), dtype=np.float64),
            np.asarray(mesh.GetFaceVertexCountsAttr().Get()),
            np.asarray(mesh.GetFaceVertexIndicesAttr().Get()))


def _inside(points, tris, queries):
    """Ray-parity inside test (majority of 3 directions) with embreex."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, points[tris].astype(np.float32))
    votes = np.zeros(len(queries), dtype=int)
    for d in ([0.577, 0.577, 0.577], [-0.7, 0.1, 0.7], [0.1, -0.95, -0.3]):
        d = np.asarray(d, dtype=np.float64)
        d /= np.linalg.norm(d)
        cnt = np.zeros(len(queries), dtype=int)
        org = queries.astype(np.float64).copy()
        alive = np.ones(len(queries), bool)
        for _ in range(16):
            if not alive.any():
                break
            res = scene.run(org[alive].astype(np.float32), np.tile(d.astype(np.float32), (int(alive.sum()), 1)),
                            output=1)
            hit = np.asarray(res["geomID"]) >= 0
            tf = np.asarray(res["tfar"])
            ids = np.nonzero(alive)[0]
            cnt[ids[hit]] += 1
            org[ids[hit]] += (tf[hit] + 1e-3)[:, None] * d
            alive[ids[~hit]] = False
        votes += cnt % 2
    return votes >= 2


@pytest.mark.parametrize("name", CHARACTERS)
def test_character_files(name, n_poses):
    stage = _open(f"characters/{name}.usdc")
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert stage.GetStartTimeCode() == 1 and stage.GetEndTimeCode() == n_poses >= 4
    root = stage.GetDefaultPrim()
    assert root.GetPath() == "/Character" and root.IsA(UsdSkel.Root)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    assert skel
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Character/Skeleton/Anim"))
    assert anim
    times = anim.GetRotationsAttr().GetTimeSamples()
    assert [int(t) for t in times] == list(range(1, n_poses + 1))
    body = stage.GetPrimAtPath("/Character/Body")
    binding = UsdSkel.BindingAPI(body)
    assert binding.GetJointIndicesPrimvar().IsDefined() and binding.GetJointWeightsPrimvar().IsDefined()
    assert binding.GetSkeletonRel().GetTargets() == [skel.GetPath()]
    baked = _open(f"characters/{name}_baked.usdc")
    assert baked.GetDefaultPrim().GetPath() == "/Character"
    bm = UsdGeom.Mesh(baked.GetPrimAtPath("/Character/Body"))
    assert [int(t) for t in bm.GetPointsAttr().GetTimeSamples()] == list(range(1, n_poses + 1))
    assert [int(t) for t in bm.GetExtentAttr().GetTimeSamples()] == list(range(1, n_poses + 1))


def test_bodies_share_topology():
    ref = None
    for name in CHARACTERS:
        for rel in (f"characters/{name}.usdc", f"characters/{name}_baked.usdc"):
            mesh = UsdGeom.Mesh(_open(rel).GetPrimAtPath("/Character/Body"))
            counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
            idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
            n = len(mesh.GetPointsAttr().Get(1))
            assert n == 13380 and np.all(counts == 4)
            if ref is None:
                ref = (counts, idx)
            assert np.array_equal(counts, ref[0]) and np.array_equal(idx, ref[1])


def test_characters_differ():
    pts = {n: np.asarray(UsdGeom.Mesh(_open(f"characters/{n}.usdc").GetPrimAtPath("/Character/Body"))
                         .GetPointsAttr().Get()) for n in CHARACTERS}
    h = {n: np.ptp(p[:, 1]) for n, p in pts.items()}
    assert h["child"] < h["teen_female"] < h["adult_male"]
    assert 100 < h["child"] < 140 and 165 < h["adult_male"] < 195


def test_baked_matches_usdskel():
    stage = _open("characters/adult_male.usdc")
    baked = _open("characters/adult_male_baked.usdc")
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/Character"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    skel_prim = stage.GetPrimAtPath("/Character/Skeleton")
    sq = cache.GetSkelQuery(UsdSkel.Skeleton(skel_prim))
    body = stage.GetPrimAtPath("/Character/Body")
    skq = cache.GetSkinningQuery(body)
    rest = UsdGeom.Mesh(body).GetPointsAttr().Get()
    bm = UsdGeom.Mesh(baked.GetPrimAtPath("/Character/Body"))
    for t in range(1, int(stage.GetEndTimeCode()) + 1):
        pts = type(rest)(rest)
        assert skq.ComputeSkinnedPoints(sq.ComputeSkinningTransforms(t), pts, t)
        l2w = UsdGeom.Xformable(skel_prim).ComputeLocalToWorldTransform(t)
        P = np.array([l2w.Transform(p) for p in pts])
        B = np.asarray(bm.GetPointsAttr().Get(t))
        assert np.abs(P - B).max() < 1e-3, t
    # the poses really move the body
    assert np.abs(np.asarray(bm.GetPointsAttr().Get(4)) - np.asarray(bm.GetPointsAttr().Get(1))).max() > 20


@pytest.mark.parametrize("gname", list(GARMENTS))
def test_garment_file(gname, n_poses, manifest):
    prim_name, src = GARMENTS[gname]
    stage = _open(f"garments/{gname}.usdc")
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert stage.GetDefaultPrim().GetPath() == "/Garment"
    prim = stage.GetPrimAtPath(f"/Garment/{prim_name}")
    mesh = UsdGeom.Mesh(prim)
    assert mesh
    assert prim.GetCustomDataByKey("refit:sourceCharacter") == src
    pa = mesh.GetPointsAttr()
    assert [int(t) for t in pa.GetTimeSamples()] == list(range(1, n_poses + 1))
    rest = np.asarray(pa.Get(Usd.TimeCode.Default()))
    assert np.array_equal(rest, np.asarray(pa.Get(1)))
    if gname in LOWPOLY:
        assert 300 <= len(rest) < LOWPOLY[gname][1]
    else:
        assert 5000 <= len(rest) <= 40000
    assert manifest["garments"][gname]["vertex_count"] == len(rest)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
    assert set(np.unique(counts)) <= {3, 4} and (counts == 4).mean() > 0.9
    # never copies of body faces
    body = UsdGeom.Mesh(_open(f"characters/{src}.usdc").GetPrimAtPath("/Character/Body"))
    assert len(rest) != len(body.GetPointsAttr().Get())
    # st: indexed faceVarying, islands = panels (>1)
    st = UsdGeom.PrimvarsAPI(prim).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying and st.IsIndexed()
    assert st.GetTypeName() == pxr.Sdf.ValueTypeNames.TexCoord2fArray
    sti = np.asarray(st.GetIndices())
    assert len(sti) == counts.sum()
    assert _n_uv_islands(counts, np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), sti) > 1
    tight = UsdGeom.PrimvarsAPI(prim).GetPrimvar("refit:tightness")
    assert tight.GetInterpolation() == UsdGeom.Tokens.vertex
    tv = np.asarray(tight.Get())
    assert len(tv) == len(rest) and tv.max() == pytest.approx(1.0) and tv.min() <= 0.6
    subsets = UsdGeom.Subset.GetGeomSubsets(mesh, UsdGeom.Tokens.face, "region")
    names = {s.GetPrim().GetName() for s in subsets}
    assert len(names) >= 3
    expected = {"tshirt": {"collar", "hem"}, "hoodie": {"hem", "hood"}, "jeans": {"waistband", "cuff_L", "cuff_R"},
                "skirt": {"waistband", "hem"}}[LOWPOLY.get(gname, (gname,))[0]]
    assert expected <= names


def _median_edge(points, counts, idx):
    """Median length of a polygon mesh's (unique) edges."""
    counts, idx = np.asarray(counts), np.asarray(idx)
    starts = np.repeat(np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    nxt = np.arange(len(idx)) + 1
    nxt = np.where(nxt == starts + np.repeat(counts, counts), starts, nxt)  # last corner -> first
    e = np.unique(np.sort(np.stack([idx, idx[nxt]], 1), 1), axis=0)
    return float(np.median(np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)))


@pytest.mark.parametrize("gname", list(LOWPOLY))
def test_lowpoly_garment_is_a_coarse_sibling(gname, manifest):
    """A low-poly garment is its dense sibling on a coarser mesh: same source, poses (time samples),
    panels (one UV island each), regions and tightness range; edges about the refit's relaxation
    length (0.015 x the source body's bounding-box diagonal), several times the sibling's."""
    dense, cap = LOWPOLY[gname]
    meshes = {}
    for n in (gname, dense):
        prim = _open(f"garments/{n}.usdc").GetPrimAtPath(f"/Garment/{GARMENTS[n][0]}")
        meshes[n] = (prim, UsdGeom.Mesh(prim))
    (lp, lm), (dp, dm) = meshes[gname], meshes[dense]
    assert lp.GetCustomDataByKey("refit:sourceCharacter") == dp.GetCustomDataByKey("refit:sourceCharacter")
    assert lp.GetCustomDataByKey("refit:poses") == dp.GetCustomDataByKey("refit:poses")
    assert lm.GetPointsAttr().GetTimeSamples() == dm.GetPointsAttr().GetTimeSamples()
    counts = np.asarray(lm.GetFaceVertexCountsAttr().Get())
    idx = np.asarray(lm.GetFaceVertexIndicesAttr().Get())
    rest = np.asarray(lm.GetPointsAttr().Get(1), dtype=np.float64)
    assert len(rest) < cap and np.all(counts == 4)
    entry = manifest["garments"][gname]
    assert entry["prim"] == f"/Garment/{gname.capitalize()}" and entry["face_count"] == len(counts)
    # the poses move it as they move the sibling (not a frozen rest shape)
    for t in lm.GetPointsAttr().GetTimeSamples()[1:]:
        moved = np.abs(np.asarray(lm.GetPointsAttr().Get(t)) - rest).max()
        dense_moved = np.abs(np.asarray(dm.GetPointsAttr().Get(t)) - np.asarray(dm.GetPointsAttr().Get(1))).max()
        assert abs(moved - dense_moved) <= 0.25 * dense_moved + 1.0, (t, moved, dense_moved)

    def family(mesh, fam):
        return {s.GetPrim().GetName() for s in UsdGeom.Subset.GetGeomSubsets(mesh, UsdGeom.Tokens.face, fam)}

    assert family(lm, "panel") == family(dm, "panel") and family(lm, "region") == family(dm, "region")
    st = UsdGeom.PrimvarsAPI(lp).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying and st.IsIndexed()
    uv = np.asarray(st.Get())
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    assert _n_uv_islands(counts, idx, np.asarray(st.GetIndices())) == len(family(lm, "panel"))
    tl = np.asarray(UsdGeom.PrimvarsAPI(lp).GetPrimvar("refit:tightness").Get())
    td = np.asarray(UsdGeom.PrimvarsAPI(dp).GetPrimvar("refit:tightness").Get())
    assert tl.max() == pytest.approx(td.max()) and abs(float(tl.min()) - float(td.min())) < 0.05
    body = np.asarray(UsdGeom.Mesh(_open(f"characters/{GARMENTS[gname][1]}.usdc").GetPrimAtPath("/Character/Body"))
                      .GetPointsAttr().Get(), dtype=np.float64)
    diag = float(np.linalg.norm(np.ptp(body, axis=0)))
    med = _median_edge(rest, counts, idx)
    dense_med = _median_edge(np.asarray(dm.GetPointsAttr().Get(1), dtype=np.float64),
                             np.asarray(dm.GetFaceVertexCountsAttr().Get()), np.asarray(dm.GetFaceVertexIndicesAttr().Get()))
    assert med > 2.0 * dense_med and 0.0075 <= med / diag <= 0.02, (med, dense_med, diag)
    assert entry["median_edge_cm"] == pytest.approx(med, abs=0.006)


def _n_uv_islands(counts, fvi, sti):
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    F = len(counts)
    face = np.repeat(np.arange(F), counts)
    n = sti.max() + 1
    A = sp.csr_matrix((np.ones(len(sti)), (face, sti)), shape=(F, n))
    ncomp, _ = connected_components(A @ A.T, directed=False)
    return ncomp


@pytest.fixture(scope="module")
def posed_bodies(n_poses):
    out = {}
    for src in {s for _, s in GARMENTS.values()}:
        bm = UsdGeom.Mesh(_open(f"characters/{src}_baked.usdc").GetPrimAtPath("/Character/Body"))
        tris = _tris(bm.GetFaceVertexCountsAttr().Get(), bm.GetFaceVertexIndicesAttr().Get())
        out[src] = (tris, [np.asarray(bm.GetPointsAttr().Get(t), dtype=np.float64) for t in range(1, n_poses + 1)])
    return out


@pytest.mark.parametrize("gname", list(GARMENTS))
def test_garment_not_inside_body(gname, posed_bodies, n_poses):
    prim_name, src = GARMENTS[gname]
    mesh = UsdGeom.Mesh(_open(f"garments/{gname}.usdc").GetPrimAtPath(f"/Garment/{prim_name}"))
    tris, frames = posed_bodies[src]
    for t in range(1, n_poses + 1):
        P = np.asarray(mesh.GetPointsAttr().Get(t), dtype=np.float64)
        pct = 100.0 * _inside(frames[t - 1], tris, P).mean()
        assert pct <= 0.5, (gname, t, pct)


def test_hoodie_outside_tshirt(n_poses):
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    ts = UsdGeom.Mesh(_open("garments/tshirt.usdc").GetPrimAtPath("/Garment/Tshirt"))
    ho = UsdGeom.Mesh(_open("garments/hoodie.usdc").GetPrimAtPath("/Garment/Hoodie"))
    tt = _tris(ts.GetFaceVertexCountsAttr().Get(), ts.GetFaceVertexIndicesAttr().Get())
    th = _tris(ho.GetFaceVertexCountsAttr().Get(), ho.GetFaceVertexIndicesAttr().Get())
    for t in range(1, n_poses + 1):
        Pt = np.asarray(ts.GetPointsAttr().Get(t), dtype=np.float64)
        Ph = np.asarray(ho.GetPointsAttr().Get(t), dtype=np.float64)
        # no tshirt edge pierces the hoodie
        scene = rtcs.EmbreeScene()
        TriangleMesh(scene, Ph[th].astype(np.float32))
        e = np.unique(np.sort(np.concatenate([tt[:, [0, 1]], tt[:, [1, 2]], tt[:, [2, 0]]]), 1), axis=0)
        o, d = Pt[e[:, 0]], Pt[e[:, 1]] - Pt[e[:, 0]]
        L = np.linalg.norm(d, axis=1)
        ok = L > 1e-6
        res = scene.run(o[ok].astype(np.float32), (d[ok] / L[ok, None]).astype(np.float32), output=1)
        hits = (np.asarray(res["geomID"]) >= 0) & (np.asarray(res["tfar"]) < L[ok])
        assert hits.sum() == 0, (t, int(hits.sum()))
        # and the tshirt stays inside the hoodie volume (rays outwards from tshirt points hit the hoodie)
        if t == 1:
            cen = Pt.mean(0)
            dirs = Pt - np.array([cen[0], Pt[:, 1].mean(), cen[2]])
            dirs[:, 1] = 0
            dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-9)
            res = scene.run(Pt.astype(np.float32), dirs.astype(np.float32), output=1)
            assert (np.asarray(res["geomID"]) >= 0).mean() > 0.95


def test_jeans_cuff_folds_back():
    mesh = UsdGeom.Mesh(_open("garments/jeans.usdc").GetPrimAtPath("/Garment/Jeans"))
    P = np.asarray(mesh.GetPointsAttr().Get(1))
    for side in ("cuff_L", "cuff_R"):
        sub = [s for s in UsdGeom.Subset.GetGeomSubsets(mesh, UsdGeom.Tokens.face, "region")
               if s.GetPrim().GetName() == side][0]
        faces = np.asarray(sub.GetIndicesAttr().Get())
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        vids = np.unique(np.concatenate([idx[starts[f]:starts[f] + counts[f]] for f in faces]))
        Q = P[vids]
        lowest = Q[:, 1].min()
        # the cuff band has two sheets over its height: a vertical line through it crosses cloth twice
        # on each side, i.e. points at the same height appear at two radii from the leg axis
        c = Q.mean(0)
        r = np.linalg.norm((Q - c)[:, [0, 2]], axis=1)
        band = Q[:, 1] > lowest + 2.0
        assert band.sum() > 50
        ang = np.arctan2(Q[:, 0] - c[0], Q[:, 2] - c[2])
        sel = band & (np.abs(ang) < 0.3)
        assert np.ptp(r[sel]) > 0.5  # inner and outer sheet
