"""The engine on the real sample assets: convergence, layers, and beating the warp.

These read the committed MakeHuman characters and garments (sample_assets/) through the
USD layer's readers; the engine itself sees only numpy arrays.
"""

from pathlib import Path

import numpy as np
import pytest

from refit_pipeline import GarmentRefitter, Mesh, RefitOptions
from refit_pipeline.geometry.affine import affine_residuals
from refit_pipeline.geometry.binding import closest_points
from refit_pipeline.geometry.metrics import laplacian_growth, signed_gaps, stacked_pairs
from refit_pipeline.geometry.stencils import one_ring_stencils

ASSETS = Path(__file__).resolve().parent.parent / "sample_assets"


def _read(path: Path, prim_path: str, frame: int, name: str) -> tuple[Mesh, np.ndarray | None]:
    from refit_pipeline.usd.mesh import load_mesh

    return load_mesh(path, prim_path, frame)


def _body(name: str, frame: int) -> Mesh:
    return _read(ASSETS / "characters" / f"{name}_baked.usdc", "/Character/Body", frame, name)[0]


def _garment(name: str, frame: int):
    return _read(ASSETS / "garments" / f"{name}.usdc", f"/Garment/{name.capitalize()}", frame, name)


def _assert_settled(r, what: str) -> None:
    """The refit ends at a fixed point: one more round without damping or annealing would move
    no point by more than 1.5 tolerances (the refits of this file measure 0.36-0.94; a margin so that
    round-off on another CPU cannot flip it). Refits that do not get there (loose hems and
    hood edges cycling between bindings) are measured by bench/bench_sample_refits.py."""
    assert np.isfinite(r.residual) and 0 <= r.residual < 1.5 * r.tolerance, f"{what}: {r.residual / r.tolerance:.2f} tol"


@pytest.mark.parametrize("garment, source, frame, targets", [
    ("jeans", "adult_male", 1, ["child", "heavy_adult"]),
    ("skirt", "adult_female", 2, ["elder", "teen_female"]),
])
def test_sample_refits_converge_and_beat_the_warp(garment, source, frame, targets):
    g, w = _garment(garment, frame)
    src = _body(source, frame)
    refitter = GarmentRefitter(g, src, RefitOptions(), tightness=w)
    ring = one_ring_stencils(g)
    gap_src = closest_points(src, g.points).distance
    for name in targets:
        tgt = _body(name, frame)
        r = refitter.refit(tgt)
        _assert_settled(r, f"{garment} -> {name}")
        assert np.all(np.isfinite(r.points))
        # the relaxation removes the warp's crumpling...
        full_res = affine_residuals(g.points, r.points, ring).mean()
        warp_res = affine_residuals(g.points, r.warp_points, ring).mean()
        assert full_res < 0.6 * warp_res
        # ...while the garment stays as close to the body as it was modelled (within 1 mm mean)
        gap = closest_points(tgt, r.points).distance
        assert np.abs(gap - gap_src).mean() < 0.1


def test_hoodie_stays_outside_the_tshirt_on_other_bodies():
    frame = 1
    shirt, w_shirt = _garment("tshirt", frame)
    hoodie, w_hoodie = _garment("hoodie", frame)
    src = _body("adult_male", frame)
    # the loop alone: its clusters keep the layers apart (the post-pass would mend crossings)
    refitter = GarmentRefitter([shirt, hoodie], src, RefitOptions(resolve_intersections=False),
                               tightness=[w_shirt, w_hoodie])
    from scipy.spatial import cKDTree

    for name in ("child", "heavy_adult"):
        tgt = _body(name, frame)
        r = refitter.refit(tgt)
        _assert_settled(r, 'refit')
        s_pts, h_pts = r.garment_points
        gs, ps = signed_gaps(tgt, s_pts)
        gh, ph = signed_gaps(tgt, h_pts)
        # compare each hoodie vertex with the shirt vertices bound near the same body point
        dist, nearest = cKDTree(ps).query(ph)
        over = dist < 1.0  # hoodie vertices that actually lie over the shirt (cm)
        assert over.sum() > 1000
        crossing = gh[over] < gs[nearest[over]]
        assert crossing.mean() < 0.005, f"{name}: {crossing.mean():.2%} of hoodie vertices under the shirt"


def test_jeans_cuffs_stay_folded_with_any_transport():
    from refit_pipeline.usd.mesh import subset_vertices
    from refit_pipeline.usd.stage import open_stage

    frame = 1
    jeans, w = _garment("jeans", frame)
    src = _body("adult_male", frame)
    stage = open_stage(ASSETS / "garments" / "jeans.usdc")
    subsets = subset_vertices(stage.GetPrimAtPath("/Garment/Jeans"))
    cuff = np.unique(np.concatenate([v for k, v in subsets.items() if k.startswith("cuff")]))
    # stacked pairs: bound within 5 mm on the body, >= 3 mm apart in height, and on
    # different sheets of the fold (more than 6 edges apart along the garment)
    pairs = stacked_pairs(jeans, src, cuff, radius=0.5, min_height=0.3, min_hops=6)
    assert len(pairs) > 200
    inner, outer = pairs.T
    tgt = _body("heavy_adult", frame)
    for field in ("normals", "source", "target"):
        r = GarmentRefitter(jeans, src, RefitOptions(frame_field=field, resolve_intersections=False),
                            tightness=w).refit(tgt)  # the loop's clusters keep the fold
        _assert_settled(r, 'refit')
        g1, _ = signed_gaps(tgt, r.points[cuff])
        assert np.all(g1[outer] > g1[inner]), f"{field}: the cuff unfolded"


def test_layered_tops_on_the_elder_have_no_spikes_at_the_seams():
    """tshirt + hoodie to the elder, arms raised: no vertex juts out of the surface.

    Found in the visual report: side-seam and hem vertices that were in every seam
    stencil stood up to 4.75 edge lengths out of the tshirt (12 vertices over 1)."""
    f = 3
    (shirt, ws), (hood, wh) = _garment("tshirt", f), _garment("hoodie", f)
    r = GarmentRefitter([shirt, hood], _body("adult_male", f), RefitOptions(), tightness=[ws, wh])
    out = r.refit(_body("elder", f))
    for g, pts in zip((shirt, hood), r.split(out.points)):
        growth = laplacian_growth(g, pts)
        assert growth.max() < 1.0, (g.name, int(np.argmax(growth)), float(growth.max()))


def test_the_refit_does_not_depend_on_the_solver_beyond_round_off():
    """CHOLMOD and SuperLU differ at round-off; so may two farm machines' BLAS. The loop's
    discrete decisions (which targets reversed, which vertices lock) must not amplify that:
    the seated hoodie on the heavy body locked 1,731 vertices with one solver and 1,747 with
    the other before round-off-sized reversals stopped counting (6.7e-4 of its size apart)."""
    hoodie, tightness = _garment("hoodie", 4)
    source, target = _body("adult_male", 4), _body("heavy_adult", 4)
    refits = [GarmentRefitter(hoodie, source, RefitOptions(solver=backend), tightness=tightness).refit(target)
              for backend in ("cvxopt", "scipy")]
    assert refits[0].locked == refits[1].locked > 0
    assert np.abs(refits[0].points - refits[1].points).max() < 1e-9 * hoodie.bbox_diagonal()
