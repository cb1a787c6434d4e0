"""Garments as studios ship them (issue #17, item 2, first part): unused points, mixed
polygons, several pieces, non-manifold flaps, inconsistent winding, slivers.

Each edit of the sample tshirt (UVs dropped, so the baseline is the clean tshirt refit
without seams too) is refit adult_male → child with the post-pass on and compared, on the
tshirt's own vertices, with the clean refit. "Close", set before measuring: the mean gap
error within 10 % of the clean refit's and 99 % of the vertices within 0.25 % of the
garment's bbox diagonal; the refit converges in no more rounds than the clean one + 3.
"""

from __future__ import annotations


import numpy as np
import pytest

import odd_bodies as ob
from odd_bodies import ASSETS
from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.geometry.metrics import gap_change

OPTS = RefitOptions(resolve_intersections=True)


@pytest.fixture(scope="module")
def sample():
    return ob.tshirt_on_child(OPTS, uv=False)  # no UV panels


def _pad(w, n):
    return np.concatenate([w, np.ones(n - w.size)])


def _edits(g):
    stray, _ = ob.stray_points(g, g)
    far, _ = ob.stray_points(g, g, far=5.0)
    mixed, _ = ob.mixed_polygons(g, g)
    flipped, _ = ob.flipped_faces(g, g)
    pieces, _ = ob.garment_pieces(g)
    return {"stray_points": stray, "stray_points_far": far, "mixed_polygons": mixed, "flipped_faces": flipped,
            "pieces": pieces, "fins": ob.garment_fins(g)}


@pytest.mark.parametrize("edit", ["stray_points", "stray_points_far", "mixed_polygons", "flipped_faces", "pieces",
                                  "fins"])
def test_odd_garment_refits_close_to_the_clean_garment(sample, edit):
    src, tgt, g, w, clean = sample
    gg = _edits(g)[edit]
    r = GarmentRefitter(gg, src, OPTS, tightness=_pad(w, gg.n_vertices)).refit(tgt)
    assert np.all(np.isfinite(r.points))
    p = r.points[:g.n_vertices]
    gap = np.mean(np.abs(gap_change(g, p, src, tgt)))
    gap0 = np.mean(np.abs(gap_change(g, clean.points, src, tgt)))
    assert gap <= 1.10 * gap0, (gap, gap0)
    dev = np.linalg.norm(p - clean.points, axis=1)
    assert np.percentile(dev, 99) <= 2.5e-3 * g.bbox_diagonal()
    assert r.iterations <= clean.iterations + 3
    if edit == "pieces":  # the cut's two copies of each seam point stay together
        _, shared = ob.garment_pieces(g)
        copies = r.points[g.n_vertices:]
        assert np.percentile(np.linalg.norm(copies - r.points[shared], axis=1), 99) <= 2.5e-3 * g.bbox_diagonal()


def test_unused_garment_points_do_not_hold_up_the_loop(sample):
    # 40 points no face uses, 5 bbox diagonals away: before, they swung on their long lever
    # every round and the refit ran to the 25-round cap (measured: 25 rounds vs 5)
    src, tgt, g, w, clean = sample
    gg, _ = ob.stray_points(g, g, far=5.0)
    r = GarmentRefitter(gg, src, OPTS, tightness=_pad(w, gg.n_vertices)).refit(tgt)
    assert np.all(np.isfinite(r.points))
    assert r.converged == clean.converged and r.iterations <= clean.iterations + 3
    assert r.convergence()["locked_vertices"] == clean.convergence()["locked_vertices"]  # not reported as locked


@pytest.mark.parametrize("jitter", [0.0, 1e-12])
def test_unused_garment_points_stay_out_of_the_system(sample, jitter):
    # points no face uses (here 40 on a line, 5 diagonals away, all bound to one body face)
    # join no seam set or layer cluster: such a set's affine fit is degenerate and its weight
    # ~1/R^4 huge (1e13 here), which left the factorisation to round-off (it failed on one
    # CPU). Their rows hold only their tightness, so they follow their targets exactly;
    # the same with every input jittered by 1e-12 relative
    src, tgt, g, w, clean = sample
    gg, _ = ob.stray_points(g, g, far=5.0)
    rng = np.random.default_rng(1)
    gg = type(gg)(gg.points * (1 + jitter * rng.standard_normal(gg.points.shape)), gg.face_vertex_counts,
                  gg.face_vertex_indices, name=gg.name)
    rf = GarmentRefitter(gg, src, OPTS, tightness=_pad(w, gg.n_vertices))
    n = g.n_vertices
    assert all(np.all(members < n) for members, _ in rf.sets)
    rows = rf.system[n:gg.n_vertices].tocsr()
    rows.eliminate_zeros()
    assert np.array_equal(np.diff(rows.indptr), np.ones(gg.n_vertices - n, dtype=int))
    assert np.array_equal(rows.indices, np.arange(n, gg.n_vertices))
    np.testing.assert_array_equal(rows.data, rf.mass[n:])
    r = rf.refit(tgt)
    dev = np.linalg.norm(r.points[:n] - clean.points, axis=1)
    assert np.percentile(dev, 99) <= 2.5e-3 * g.bbox_diagonal()


def test_damaged_garment_values_are_bad_input(tmp_path):
    # values a damaged file still parses as finite numbers: the sample skirt with 500 bytes of
    # its point data flipped reads at frame 3 as points up to 1.4e23. Refused by their
    # distance to the body, before any system is built: whether such a system factors is
    # round-off (it did on one CPU and not on another); one line naming the garment
    from refit_pipeline.errors import InputError
    from refit_pipeline.usd.mesh import load_mesh

    data = bytearray((ASSETS / "garments" / "skirt.usdc").read_bytes())
    start = int(len(data) * 0.7)
    data[start:start + 500] = bytes(b ^ 0x5A for b in data[start:start + 500])
    (tmp_path / "skirt.usdc").write_bytes(data)
    g, w = load_mesh(tmp_path / "skirt.usdc", "/Garment/Skirt", 3)
    assert np.all(np.isfinite(g.points)) and np.abs(g.points).max() > 1e20
    src = load_mesh(ASSETS / "characters" / "adult_female_baked.usdc", "/Character/Body", 3)[0]
    for mode in ("full", "warp"):  # the warp alone would carry them too
        with pytest.raises(InputError, match=r"skirt\.usdc:/Garment/Skirt: points lie up to 1\.\d+e\+23 from the "
                                             r"source body's bounding box, more than 1000 times the body's size"):
            GarmentRefitter(g, src, RefitOptions(mode=mode), tightness=w)


def test_garment_reach_limit_is_a_margin_not_round_off():
    # the limit sits many orders of magnitude from both a real garment and damaged values:
    # the sample skirt passes with its farthest point at most 1 body size out, a point moved
    # to 1e4 body sizes out is refused, and jittering either by 1e-12 changes nothing
    from refit_pipeline.errors import InputError
    from refit_pipeline.geometry.bodies import MAX_GARMENT_REACH, check_garment_reach
    from refit_pipeline.geometry.mesh import Mesh
    from refit_pipeline.usd.mesh import load_mesh

    g, _ = load_mesh(ASSETS / "garments" / "skirt.usdc", "/Garment/Skirt", 1)
    src = load_mesh(ASSETS / "characters" / "adult_female_baked.usdc", "/Character/Body", 1)[0]
    size = src.bbox_diagonal()
    rng = np.random.default_rng(0)
    for jitter in (0.0, 1e-12):
        pts = g.points * (1 + jitter * rng.standard_normal(g.points.shape))
        check_garment_reach(Mesh(pts, g.face_vertex_counts, g.face_vertex_indices, name="skirt"), src)
        far = pts.copy()
        far[0] = src.points.max(0) + 10 * MAX_GARMENT_REACH * size
        with pytest.raises(InputError, match="skirt: points lie up to"):
            check_garment_reach(Mesh(far, g.face_vertex_counts, g.face_vertex_indices, name="skirt"), src)
    lo, hi = src.points.min(0), src.points.max(0)
    gap = np.linalg.norm(np.maximum(np.maximum(lo - g.points, g.points - hi), 0), axis=1).max()
    assert gap < 1.0 * size < MAX_GARMENT_REACH * size  # a margin of 1000x


@pytest.fixture(scope="module")
def sample_uv():
    return ob.tshirt_on_child(OPTS)  # with its UV panels: the seam terms


def test_garment_slivers_refit_close_to_the_clean_garment(sample_uv):
    # 100 vertices moved 99.9 % onto a neighbour: near-zero-area faces and one-rings
    src, tgt, g, w, clean = sample_uv
    gg, moved = ob.garment_slivers(g)
    r = GarmentRefitter(gg, src, OPTS, tightness=w).refit(tgt)
    assert np.all(np.isfinite(r.points))
    keep = np.setdiff1d(np.arange(g.n_vertices), moved)
    dev = np.linalg.norm(r.points[keep] - clean.points[keep], axis=1)
    assert np.percentile(dev, 99) <= 2.5e-3 * g.bbox_diagonal()
    gap = np.mean(np.abs(gap_change(gg, r.points, src, tgt)))
    gap0 = np.mean(np.abs(gap_change(g, clean.points, src, tgt)))
    assert gap <= 1.10 * gap0, (gap, gap0)
    assert r.iterations <= clean.iterations + 3


@pytest.mark.parametrize("kind", ["flipped", "overlapping", "collapsed"])
def test_uv_defects_refit_close_to_the_clean_garment(sample_uv, kind):
    src, tgt, g, w, clean = sample_uv
    gg = ob.uv_defect(g, kind)
    r = GarmentRefitter(gg, src, OPTS, tightness=w).refit(tgt)
    assert np.all(np.isfinite(r.points))
    if kind != "collapsed":  # mirrored or stacked panels are still the same panels: the same refit
        assert np.array_equal(gg.uv_islands(), g.uv_islands())
        np.testing.assert_array_equal(r.points, clean.points)
        return
    # 100 faces with no UV area become one-face islands, too small for a seam set (measured:
    # 105 islands, the refit 5e-5 of the bbox diagonal from the clean one at p99)
    dev = np.linalg.norm(r.points - clean.points, axis=1)
    assert np.percentile(dev, 99) <= 2.5e-3 * g.bbox_diagonal()
    gap = np.mean(np.abs(gap_change(g, r.points, src, tgt)))
    gap0 = np.mean(np.abs(gap_change(g, clean.points, src, tgt)))
    assert gap <= 1.10 * gap0, (gap, gap0)
