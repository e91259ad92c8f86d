"""Colours from several photos of one person (issue 16): the front photo and extra photos, each
with its own fit of the same body (fit/multi.py: one shape and clothing layer, a pose and camera
per photo).

Rule, stated: every photo i looks at the Gaussians' canonical positions posed by ITS fit (the
samples on the body posed as in photo i), with the single-photo rules of avatar/baseline.py
(photo_depth: facing, z-buffer, person mask) and avatar/complete.py (seen_confidence: the
grazing ramp, the occluder and frame margins). Its blend weight at a Gaussian is

    w_i = (FLOOR x ramp_i x visible_i + (1 - FLOOR) x confidence_i)
          x cos_i ^ FACING_POWER x (res_i / max_j res_j) x interior_i

with ramp_i the smoothstep of the facing cosine over complete.GRAZING_COS (0 at the visibility
limit, so w_i falls to 0 continuously towards each photo's silhouette: no step at the seams),
res_i = focal_i / depth_i the photo's pixels per metre there (a sharper or closer photo
counts more) and interior_i ramping from 0 at the person mask's edge to 1 EDGE_MARGIN inside
(mask_interior: the soft edge mixes in the background). Colour = sum_i w_i c_i / sum_i w_i,
c_i the photo's colour (bilinear) where the Gaussian projects. A Gaussian no photo sees (all
w_i = 0) takes the baseline's fill (nearest seen Gaussian of its part in the canonical x-y
plane); the network path then completes those (complete_colors with the best photo's
confidence), as for one photo.

`multi_photo_prior` gives the network's colour prior [N, 4]: the blended RGB + seen (0/1, by any
photo); docs/MODEL.md "Extra photos".
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from ..body.model import BodyModelData
from ..body.sampling import SurfaceSamples
from ..skinning import compute_skinning_weights
from .avatar import Avatar
from .baseline import bilinear, fill_hidden, photo_depth
from .build import build_avatar
from .complete import GRAZING_COS, part_labels, seen_confidence
from .photo import ColorPrior, clothing_offsets, network_avatar, posed_surface

FACING_POWER = 2  # cos^k: a photo facing a surface squarely beats one that sees it obliquely
FLOOR = 0.1  # share of the weight a visible but not well-seen Gaussian keeps (next to an occluder, the frame)
EDGE_MARGIN = 0.008  # of the person's height in the photo: colours this close to the mask's edge fade out


def _ramp(cos: np.ndarray) -> np.ndarray:
    lo, hi = GRAZING_COS
    t = np.clip((cos - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3 - 2 * t)


@dataclass(frozen=True)
class PhotoSight:
    """How one photo sees the N Gaussians (each posed by its own fit)."""

    colors: np.ndarray  # [N, 3] the photo's colour where each projects
    visible: np.ndarray  # [N] bool: photo_depth's visibility
    confidence: np.ndarray  # [N] seen_confidence in [0, 1]
    cos: np.ndarray  # [N] facing cosine
    px_per_m: np.ndarray  # [N] focal / depth (0 where it does not project)
    interior: np.ndarray  # [N] mask_interior where it projects (0: on the mask's edge)


def photo_sight(body: BodyModelData, samples: SurfaceSamples, fit, photo: np.ndarray, part: np.ndarray) -> PhotoSight:
    """One photo (its fit, [H, W, 3] image) seeing the samples with part labels [N]."""
    posed, normals = posed_surface(body, samples, fit)
    k, w2c = fit.intrinsics, fit.world_to_camera
    d = photo_depth(posed, normals, k, w2c, fit.mask)
    conf, cos = seen_confidence(posed, normals, part, k, w2c, fit.mask)
    colors = np.full((len(posed), 3), 0.5)
    colors[d.inside] = bilinear(photo, d.xy[d.inside])
    res = np.where(d.inside, float(k[0, 0]) / np.maximum(d.z, 1e-6), 0.0)
    edge = np.zeros(len(posed))
    edge[d.inside] = bilinear(mask_interior(fit.mask)[..., None], d.xy[d.inside])[:, 0]
    return PhotoSight(colors=colors, visible=d.visible, confidence=conf, cos=cos, px_per_m=res, interior=edge)


def mask_interior(mask: np.ndarray) -> np.ndarray:
    """[H, W] in [0, 1]: 0 on and outside the person mask's edge, rising (smoothstep) to 1 at
    EDGE_MARGIN of the person's height inside it (the soft mask's edge mixes in the background,
    and a fit a little off puts body points there)."""
    import cv2

    hard = (np.asarray(mask) > 0.5).astype(np.uint8)
    rows = np.nonzero(hard.any(1))[0]
    if not rows.size:
        return np.zeros(hard.shape, np.float32)
    margin = max(1.0, EDGE_MARGIN * (rows[-1] - rows[0] + 1))
    dist = cv2.distanceTransform(hard, cv2.DIST_L2, 3)
    t = np.clip((dist - 1.0) / margin, 0.0, 1.0)
    return (t * t * (3 - 2 * t)).astype(np.float32)


def blend_weights(sights: list[PhotoSight]) -> np.ndarray:
    """[P, N] the blend weights w_i (module doc) of P photos' sights, not normalised."""
    res = np.stack([s.px_per_m for s in sights])
    res = res / np.maximum(res.max(0, keepdims=True), 1e-12)
    w = []
    for s, r in zip(sights, res):
        base = FLOOR * _ramp(s.cos) * s.visible + (1.0 - FLOOR) * s.confidence
        w.append(base * np.clip(s.cos, 0.0, 1.0) ** FACING_POWER * r * s.interior)
    return np.stack(w)


@dataclass(frozen=True)
class MultiPrior:
    color_prior: ColorPrior  # prior [N, 4] blended RGB + seen; weights, offsets; best confidence / facing
    share: np.ndarray  # [P, N] each photo's normalised share of each Gaussian's colour (0 where unseen)
    seconds: list[float]  # per photo: its sight of the Gaussians (photo_sight)


def multi_photo_prior(body: BodyModelData, samples: SurfaceSamples, fits: list, photos: list[np.ndarray],
                      volume) -> MultiPrior:
    """The colour prior of the samples from P photos (fits[0]: the front, the reference; its
    clothing layer, shared by all fits, places the Gaussians). photos[i]: [H, W, 3] of fits[i]."""
    canonical = samples.points(body.v_template, body.faces)
    off = clothing_offsets(body, samples, fits[0])
    if off is not None:
        canonical = canonical + off
    weights = compute_skinning_weights(body, samples, torch.as_tensor(canonical, dtype=torch.float32), volume).numpy()
    part = part_labels(weights)
    sights, seconds = [], []
    for f, p in zip(fits, photos):
        t = time.perf_counter()
        sights.append(photo_sight(body, samples, f, p, part))
        seconds.append(round(time.perf_counter() - t, 3))
    w = blend_weights(sights)
    total = w.sum(0)
    seen = total > 0
    share = np.where(seen, w / np.maximum(total, 1e-12), 0.0)
    colors = np.einsum("pn,pnc->nc", share, np.stack([s.colors for s in sights]))
    colors = fill_hidden(colors, seen, canonical, weights)
    conf = np.stack([s.confidence for s in sights])
    best = conf.argmax(0)
    idx = np.arange(len(canonical))
    facing = np.stack([s.cos for s in sights])[best, idx]
    prior = np.concatenate([colors, seen[:, None]], 1).astype(np.float32)
    ref = np.where(seen, share[0], 1.0)  # unseen: the completion decides
    return MultiPrior(ColorPrior(prior, weights, off, confidence=conf[best, idx], facing=facing, reference_share=ref),
                      share, seconds)


def _meta(mp: MultiPrior) -> dict:
    """avatar.meta: the seen fraction and, per photo (front first), its share of the colours and
    the seconds of its sight."""
    return {"visible_fraction": float(mp.color_prior.prior[:, 3].mean()),
            "multiview": {"photo_shares": [round(float(s.sum() / max(len(s), 1)), 4) for s in mp.share],
                          "colour_seconds": mp.seconds}}


def multi_baseline_avatar(body: BodyModelData, samples: SurfaceSamples, fits: list, photos: list[np.ndarray],
                          volume) -> Avatar:
    """baseline_avatar with the colours of several photos (the front fit: the avatar's shape)."""
    mp = multi_photo_prior(body, samples, fits, photos, volume)
    c = mp.color_prior
    return build_avatar(body, samples, colors=c.prior[:, :3].astype(np.float64), betas=np.asarray(fits[0].params.betas),
                        offsets=c.offsets, weights=c.weights, meta={"model": "baseline", **_meta(mp)})


def multi_network_avatar(model, body: BodyModelData, samples: SurfaceSamples, fits: list, photos: list[np.ndarray],
                         volume, device: str = "cpu", complete: bool = True) -> Avatar:
    """network_avatar reading the multi-photo colour prior; the completion fills only what no
    photo sees well (the best photo's confidence)."""
    mp = multi_photo_prior(body, samples, fits, photos, volume)
    av = network_avatar(model, body, samples, fits[0], photos[0], volume, device, complete=complete, prior=mp.color_prior)
    av.meta.update(_meta(mp))
    return av
