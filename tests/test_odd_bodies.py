"""Bodies as studios ship them (issue #17, item 1): open, in pieces, non-manifold, mixed
polygons, slivers, unused points.

Each edit of tests/odd_bodies.py is applied to the sample source and target bodies alike
and the sample tshirt is refit (intersection post-pass on); the result is compared with the
clean bodies' refit. "Close" means, set before measuring: the mean gap error within 10 % of
the clean refit's (both measured on the edited bodies), the mean edge distortion within 2 %, and 99 % of the vertices within
0.25 % of the garment's bounding-box diagonal (2 mm on the shirt) of the clean refit.
A body that cannot be refit (faces wound inconsistently) fails with one line naming it.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from odd_bodies import EDITS, flipped_faces, head_faces, open_neck, tshirt_on_child
from refit_pipeline import GarmentRefitter, RefitOptions
from refit_pipeline.errors import TopologyError
from refit_pipeline.geometry.metrics import edge_length_distortion, gap_change
from refit_pipeline.geometry.rays import BodyRays, _DIRECTIONS, _crossings, _solid_angles, is_closed, winding_numbers

OPTS = RefitOptions(resolve_intersections=True)


@pytest.fixture(scope="module")
def sample():
    return tshirt_on_child(OPTS)


def _quality(g, points, src, tgt):
    return (float(np.mean(np.abs(gap_change(g, points, src, tgt)))),
            float(np.mean(np.abs(edge_length_distortion(g, points)))))


@pytest.mark.parametrize("edit", [e for e in EDITS if e != "flipped_faces"])
def test_odd_body_refits_close_to_the_clean_body(sample, edit):
    src, tgt, g, w, clean = sample
    s, t = EDITS[edit](src, tgt)
    r = GarmentRefitter(g, s, OPTS, tightness=w).refit(t)
    assert np.all(np.isfinite(r.points))
    # the edit must not change the garment's fit: both refits' gaps are measured against the
    # edited bodies (triangulating quads the other way moves the body's surface itself, by
    # up to a tenth of a millimetre; measured on the clean bodies, that would count as the
    # refit's error)
    gap, edge = _quality(g, r.points, s, t)
    gap0, edge0 = _quality(g, clean.points, s, t)
    assert gap <= 1.10 * gap0, (edit, gap, gap0)
    assert edge <= 1.02 * edge0, (edit, edge, edge0)
    dev = np.linalg.norm(r.points - clean.points, axis=1)
    assert np.percentile(dev, 99) <= 2.5e-3 * g.bbox_diagonal(), edit
    assert r.intersections.inside_after <= max(clean.intersections.inside_after, 0) + 5, edit


@pytest.mark.parametrize("field", ["source", "target"])
def test_frame_fields_on_an_open_body(sample, field):
    # issue #17's crash: the field's eigen solve on a body whose removed faces' points remain
    src, tgt, g, w, _ = sample
    s, t = open_neck(src, tgt)
    r = GarmentRefitter(g, s, RefitOptions(frame_field=field), tightness=w).refit(t)
    assert np.all(np.isfinite(r.points)) and r.converged


def test_frame_field_failure_falls_back_to_normals_with_one_log_line(sample, caplog):
    src, tgt, g, w, clean = sample
    s, t = EDITS["collapsed_edges"](src, tgt)  # coincident points: the field's solve fails
    refitter = GarmentRefitter(g, s, RefitOptions(frame_field="target", resolve_intersections=True), tightness=w)
    with caplog.at_level(logging.WARNING, logger="refit_pipeline.geometry.frames"):
        first = refitter.refit(t)
        second = refitter.refit(t)
    lines = [r for r in caplog.records if "direction field" in r.getMessage()]
    assert len(lines) == 1 and t.name in lines[0].getMessage()
    np.testing.assert_array_equal(first.points, second.points)
    normals = GarmentRefitter(g, s, RefitOptions(resolve_intersections=True), tightness=w).refit(t)
    np.testing.assert_allclose(first.points, normals.points, atol=1e-9)  # it is the normals transport


def test_inconsistent_winding_is_refused_naming_the_body(sample):
    src, tgt, g, w, _ = sample
    s, _t = flipped_faces(src, tgt)
    with pytest.raises(TopologyError, match=r"adult_male_baked\.usdc:/Character/Body.*consistently oriented"):
        GarmentRefitter(g, s, OPTS, tightness=w)


def test_inside_test_on_an_open_neck(sample):
    src, tgt, *_ = sample
    body = src
    opened, _ = open_neck(src, tgt)
    assert is_closed(body) and not is_closed(opened)
    rays = BodyRays(opened)
    assert rays.method == "capped"
    # points just below the hole (below its lowest point, where the capped body is the clean one)
    t = opened.topology
    a = t.face_vertex_indices
    b = a[t.corner_next]
    n = opened.n_vertices
    ring = opened.points[np.unique(a[~np.isin(b * n + a, a * n + b)])]
    rng = np.random.default_rng(0)
    q = rng.uniform(ring.min(0), ring.max(0), (4000, 3))
    q[:, 1] = ring[:, 1].min() - rng.uniform(0.002, 0.015, 4000) * body.bbox_diagonal()  # 0.4-3 cm below
    truth = BodyRays(body).inside(q)
    assert truth.sum() > 500
    assert np.array_equal(rays.inside(q), truth)
    # ray parity on the open surface (today's test) is fooled there: rays leave through the neck
    pts = q - rays.centre
    votes = sum((_crossings(rays.scene, pts, d, rays.eps) % 2 == 1).astype(int) for d in _DIRECTIONS)
    assert np.sum((votes >= 2) != truth) > 20


def test_winding_number_matches_the_exact_sum_and_parity(sample):
    src, tgt, *_ = sample
    fins, _ = EDITS["fins"](src, tgt)
    rays = BodyRays(fins)
    assert rays.method == "winding"
    rng = np.random.default_rng(1)
    q = rng.uniform(src.points.min(0), src.points.max(0), (3000, 3))
    tri = src.points[src.triangles]
    exact = np.array([_solid_angles(p[None], tri[:, 0], tri[:, 1], tri[:, 2]).sum() for p in q[:300]]) / (4 * np.pi)
    np.testing.assert_allclose(winding_numbers(src, q[:300]), exact, atol=0.05)
    # fins point inward from the torso: away from them the answer is the closed body's
    d = np.min(np.linalg.norm(q[:, None] - fins.points[src.n_vertices:][None], axis=2), axis=1)
    far = d > 0.02 * src.bbox_diagonal()
    assert np.array_equal(rays.inside(q[far]), BodyRays(src).inside(q[far]))


def test_head_faces_select_the_head(sample):
    src, *_ = sample
    m = head_faces(src)
    assert 0.1 < m.mean() < 0.5  # the MakeHuman head is dense: about a third of the faces
