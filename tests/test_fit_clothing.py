"""The clothing / hair layer of `idol fit` (idol_core/fit/clothing.py): per-vertex outward
offsets on the frozen fitted body."""
from __future__ import annotations

import json

import numpy as np
import pytest

from idol_core.errors import FitFileError


@pytest.fixture(scope="module")
def case(free_body):
    from idol_core.body.params import body_vertices
    from idol_core.fit.synthetic import make_case

    c = make_case(free_body, seed=3, width=360, height=480)
    verts, _ = body_vertices(free_body, c.params)
    return c, verts


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    import cv2

    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(mask.astype(np.uint8), k) > 0


def _fit(body, case, mask, **cfg):
    from idol_core.fit.clothing import ClothingConfig, fit_clothing
    from idol_core.fit.smplify import CAM_R

    c, verts = case
    d, info = fit_clothing(body, verts, c.k, CAM_R, np.zeros(3), mask, ClothingConfig(**cfg))
    return d


def _iou(body, case, d, mask):
    from idol_core.fit import render
    from idol_core.fit.clothing import clothed_vertices
    from idol_core.fit.smplify import CAM_R

    c, verts = case
    cam = clothed_vertices(verts, body.faces, d) @ CAM_R.T
    h, w = mask.shape
    return render.iou(render.rasterize_silhouette(render.project(cam, c.k), body.faces, w, h, cam[:, 2]), mask)


def test_layer_stays_near_zero_on_a_tight_silhouette(free_body, case):
    c, _ = case
    d = _fit(free_body, case, c.mask)
    assert (d >= 0).all() and d.mean() < 1.5e-3 and np.percentile(d, 95) < 5e-3
    assert _iou(free_body, case, d, c.mask) > 0.98


def test_layer_grows_where_the_mask_is_dilated(free_body, case):
    """Mask dilated by ~3 cm above the middle of the person only (a loose shirt): the layer fills
    it (IoU up) and grows there, not on the legs."""
    from idol_core.fit import render
    from idol_core.fit.smplify import CAM_R

    c, verts = case
    ys = np.nonzero(c.mask)[0]
    mid = 0.5 * (ys.min() + ys.max())
    loose = c.mask | (_dilate(c.mask, 8) & (np.arange(c.mask.shape[0]) < mid)[:, None])
    d = _fit(free_body, case, loose)
    iou0, iou1 = _iou(free_body, case, np.zeros_like(d), loose), _iou(free_body, case, d, loose)
    assert iou1 > iou0 + 0.1 and iou1 > 0.9
    y = render.project(verts @ CAM_R.T, c.k)[:, 1]
    span = ys.max() - ys.min()
    upper, lower = d[y < mid - 0.1 * span], d[y > mid + 0.1 * span]
    assert upper.mean() > 0.004 and upper.mean() > 4.0 * lower.mean()


def test_layer_respects_the_cap_and_damps_hands_and_face(free_body, case):
    from idol_core.body import joints as J
    from idol_core.fit.clothing import damping

    c, _ = case
    d = _fit(free_body, case, _dilate(c.mask, 60), cap=0.03, iters=30)
    assert d.max() <= 0.03 + 1e-6 and d.max() > 0.02
    damp = damping(free_body)
    w = free_body.lbs_weights
    hand = w[:, list(J.HAND_JOINTS)].sum(1) > 0.5
    assert np.all(damp[hand] == 0.0) and np.all(d[hand] == 0.0)
    from idol_core.fit.landmarks import vertex_landmarks

    v, lm = free_body.v_template, vertex_landmarks(free_body)
    face = np.zeros(len(v), bool)
    for n in ("nose", "mouth_left", "mouth_right"):
        face |= np.linalg.norm(v - v[lm[n]], axis=1) < 0.025
    head = w[:, J.JOINT_INDEX["head"]] > 0.9
    scalp = head & (v[:, 1] > v[head, 1].max() - 0.03)  # where hair is: free
    assert face.sum() > 50 and np.all(damp[face] == 0.0) and np.all(d[face] == 0.0)
    assert damp[scalp].min() > 0.99
    torso = w[:, J.JOINT_INDEX["spine2"]] > 0.9
    assert np.all(damp[torso] == 1.0)


@pytest.fixture(scope="module")
def quick_fit(free_body, case):
    from idol_core.fit import FitConfig, fit_image

    c, _ = case
    return fit_image(c.image, free_body, FitConfig(iters=(10, 10, 10)), detection=c.detection, make_crop=False)


def test_fit_metrics_and_json_round_trip_with_and_without_the_layer(tmp_path, free_body, quick_fit):
    from idol_core.fit import load_fit_json, save_fit_json

    res = quick_fit
    assert res.clothing is not None and res.clothing.shape == (free_body.num_vertices,)
    m = res.metrics
    assert {"mask_iou", "mask_iou_clothed", "clothing_mean_mm", "clothing_max_mm"} <= set(m)
    assert m["mask_iou_clothed"] >= m["mask_iou"] - 0.02 and m["clothing_max_mm"] <= 150.0
    d = json.loads(save_fit_json(res, tmp_path / "fit.json").read_text())
    assert d["clothing"]["num_vertices"] == free_body.num_vertices and d["clothing"]["body_model"] == "free"
    back = load_fit_json(tmp_path / "fit.json")
    assert np.allclose(back["clothing"]["vertex_offsets"], res.clothing, atol=6e-5)
    for k, v in res.params.to_idol_json().items():
        assert np.allclose(back[k], v)
    # older files have no layer
    del d["clothing"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    assert "clothing" not in load_fit_json(tmp_path / "old.json")
    d["clothing"] = {"vertex_offsets": [-0.1, 0.0], "num_vertices": 2}
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(FitFileError, match="clothing"):
        load_fit_json(tmp_path / "bad.json")


def test_fit_without_the_layer_gives_the_same_body(free_body, case, quick_fit):
    from idol_core.fit import FitConfig, fit_image

    c, _ = case
    res = fit_image(c.image, free_body, FitConfig(iters=(10, 10, 10)), detection=c.detection, make_crop=False,
                    clothing=False)
    assert res.clothing is None and "mask_iou_clothed" not in res.metrics
    for k, v in res.params.to_idol_json().items():
        assert np.allclose(quick_fit.params.to_idol_json()[k], v)


def test_reconstruct_puts_the_gaussians_on_the_layer(free_body):
    from types import SimpleNamespace

    from idol_core.avatar.photo import CLOTHING_MARGIN, clothing_offsets
    from idol_core.body import joints as J
    from idol_core.body.params import BodyParams
    from idol_core.body.sampling import sample_surface_by_uv

    def fit(clothing):  # the part of a BodyFit that clothing_offsets reads
        return SimpleNamespace(params=BodyParams(np.zeros((J.NUM_JOINTS, 3)), np.zeros(10), np.zeros(3), np.zeros(10),
                                                 clothing=clothing))

    samples = sample_surface_by_uv(free_body, 2000, 0)
    v = free_body.num_vertices
    off = clothing_offsets(free_body, samples, fit(np.full(v, CLOTHING_MARGIN + 0.03)))
    assert np.allclose(np.linalg.norm(off, axis=1), 0.03, atol=1e-6)
    tri = free_body.v_template[free_body.faces[samples.face]]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert ((off * fn).sum(1) > 0).mean() > 0.97  # outward
    loaded = {**fit(None).params.to_idol_json(), "clothing": {"vertex_offsets": np.full(v, CLOTHING_MARGIN + 0.03)}}
    assert np.allclose(clothing_offsets(free_body, samples, SimpleNamespace(params=BodyParams.from_idol_json(loaded))), off)
    assert clothing_offsets(free_body, samples, fit(np.full(v, 0.5 * CLOTHING_MARGIN))) is None
    assert clothing_offsets(free_body, samples, fit(None)) is None  # no layer (a dataset's known fit)
