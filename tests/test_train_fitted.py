"""Training on estimated fits (train/fitted.py, `data.fit = "estimated"`): the record seen through
its fit, the clothing layer in the training chain as in the product's avatar, the fit cache."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from idol_core.errors import IdolError


@pytest.fixture(scope="module")
def rec(free_body):
    from idol_core.train.synthetic import make_subject

    return make_subject(free_body, 2, width=64, height=96, num_points=2000, num_views=4)


def _with_layer(rec, metres: float, n: int):
    return dataclasses.replace(rec, name=rec.name + "_clothed", clothing=np.full(n, metres, np.float32))


def test_the_truth_as_an_estimated_fit_gives_back_the_record(rec, free_body):
    """A fit that is the truth re-expresses the record as itself: the same body, the input view
    seen by the same camera, every other view by the same camera."""
    from idol_core.train.fitted import EstimatedFit, with_estimated_fit
    from idol_core.train.records import known_fit

    again = with_estimated_fit(rec, EstimatedFit.of(known_fit(rec)), free_body)
    for a, b in zip(again.cameras, rec.cameras):
        np.testing.assert_allclose(a.world_to_camera.double().numpy(), b.world_to_camera.double().numpy(), atol=1e-6)
        np.testing.assert_allclose(a.K.double().numpy(), b.K.double().numpy(), atol=1e-9)
        assert (a.width, a.height) == (b.width, b.height)
    np.testing.assert_allclose(again.full_pose, rec.full_pose, atol=1e-6)
    np.testing.assert_allclose(again.betas, rec.betas, atol=1e-6)
    np.testing.assert_allclose(again.transl, rec.transl, atol=1e-6)
    assert again.clothing is None and again.name == rec.name


def test_training_puts_the_gaussians_on_the_clothing_layer_as_the_product_does(rec, free_body):
    """The training chain's canonical Gaussians (network offsets + the fit's clothing layer, the
    hands' total clamped) are the product's avatar means (avatar.photo / build_avatar), and the
    layer moves them off the body by the layer less its margin."""
    from idol_core.avatar.build import build_avatar
    from idol_core.avatar.photo import CLOTHING_MARGIN
    from idol_core.model.heads import GaussianAttributes
    from idol_core.train.forward import ClothingLayers, GaussianTemplate

    t = GaussianTemplate(free_body, 1500)
    clothed = _with_layer(rec, 0.05, free_body.num_vertices)
    layer = ClothingLayers(t)([rec, clothed])
    assert float(layer[0].abs().max()) == 0.0
    depth = layer[1].norm(dim=-1)
    np.testing.assert_allclose(depth.numpy(), 0.05 - CLOTHING_MARGIN, atol=1e-4)
    g = torch.Generator().manual_seed(0)
    off = 0.03 * torch.randn(1, t.num_points, 3, generator=g)
    attrs = GaussianAttributes(off, torch.rand(1, t.num_points, 3, generator=g), torch.zeros(1, t.num_points, 3),
                               torch.zeros(1, t.num_points, 3))
    canon = t.canonical(attrs, layer[1:])
    av = build_avatar(free_body, t.samples, colors=attrs.colors[0].double().numpy(), betas=rec.betas,
                      offsets=(off[0] + layer[1]).double().numpy())
    np.testing.assert_allclose(canon.means[0].double().numpy(), av.means, atol=1e-5)
    assert torch.equal(canon.offsets, off)  # the regulariser sees the network's own offsets only


def test_estimated_fits_are_cached_and_a_failed_fit_leaves_its_subject_out(rec, free_body, tmp_path, monkeypatch):
    """The photo fit runs once per subject (the cache answers the next run); a subject without a
    person is left out, once, with a line saying so; a damaged cache file is a one-line error."""
    from idol_core.fit import api
    from idol_core.train.fitted import estimate_fits, estimated_records
    from idol_core.train.records import known_fit

    calls = []
    b = dataclasses.replace(rec, name="syn_b")
    clothing = np.full(free_body.num_vertices, 0.04)

    def fake_fit(photo, body, focal_px=None, threads=None):
        calls.append(photo.shape)
        if len(calls) == 2:
            raise IdolError("no person found in the photo")
        k = known_fit(rec)
        return dataclasses.replace(k, params=dataclasses.replace(k.params, clothing=clothing))

    monkeypatch.setattr(api, "fit_image", fake_fit)
    lines = []
    out = estimated_records([rec, b], free_body, tmp_path / "fits", log=lines.append)
    assert [r.name for r in out] == [rec.name] and len(calls) == 2
    assert any("syn_b" in x and "left out" in x for x in lines)
    np.testing.assert_allclose(out[0].clothing, clothing, atol=1e-6)
    again = estimate_fits([rec, b], free_body, tmp_path / "fits", log=lines.append)
    assert len(calls) == 2 and again["syn_b"] is None
    np.testing.assert_allclose(again[rec.name].params.full_pose, rec.full_pose, atol=1e-6)
    (tmp_path / "fits" / f"{rec.name}.json").write_text(json.dumps({"format": "idol-estimated-fit", "K": []}))
    with pytest.raises(IdolError, match="delete it to refit") as e:
        estimate_fits([rec], free_body, tmp_path / "fits")
    assert "\n" not in str(e.value)
    (tmp_path / "fits" / f"{rec.name}.json").write_text("[1, 2]")
    with pytest.raises(IdolError, match="delete it to refit"):
        estimate_fits([rec], free_body, tmp_path / "fits")


def test_data_fit_is_checked():
    from idol_core.model.config import ConfigError
    from idol_core.train.config import DataConfig

    assert DataConfig(fit="estimated").fit == "estimated"
    with pytest.raises(ConfigError, match="data.fit"):
        DataConfig(fit="guessed")
