"""`--refine-steps N`: test-time optimisation of an avatar against its input photo.

The avatar, posed as in the photo, is rendered with the fitted camera for IDOL's 640x896
crop (at most 448 pixels tall: half resolution for the product's crop) and its colours and
small position offsets are optimised with Adam on the MSE to the matted crop inside the person
matte (pixels outside it would drag the colours of silhouette-edge Gaussians towards the white
background), with L2 penalties on the offsets and on the colour change. Only what the photo
sees (avatar.baseline's visibility rule) changes; hidden points keep their colours."""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from .avatar import Avatar
from .deform import AvatarDeformer
from ..body import BodyModel
from ..body.model import BodyModelData
from ..body.params import BodyFit
from ..render import Camera, render

OFFSET_WEIGHT = 10.0
# L2 pull of the seen colours to their start: Adam moves every colour at the same pace, so
# without it barely-covered Gaussians drift to extremes (white seams at the silhouette).
COLOR_ANCHOR = 10.0
MAX_HEIGHT = 448  # render the crop at most this tall (half of IDOL's 896)


def render_factor(fit: BodyFit) -> int:
    """Integer downsampling of the crop for the refine renders."""
    return max(1, round(fit.crop.image.shape[0] / MAX_HEIGHT))


def crop_camera(fit: BodyFit, scale: float = 0.5) -> Camera:
    from ..fit.framing import crop_intrinsics

    k = crop_intrinsics(fit.intrinsics, fit.crop.affine)
    k[:2] *= scale
    h, w = fit.crop.image.shape[:2]
    return Camera(torch.as_tensor(k), torch.as_tensor(fit.world_to_camera), round(w * scale), round(h * scale))


def _downsample(img: np.ndarray, f: int) -> np.ndarray:
    h, w = img.shape[0] // f * f, img.shape[1] // f * f
    return img[:h, :w].reshape(h // f, f, w // f, f, -1).mean((1, 3))


def _seen_by_camera(d: AvatarDeformer, pose, transl, cam: Camera, mask: np.ndarray) -> np.ndarray:
    """[N] bool: Gaussians the photo sees (avatar.baseline's rule; normal = each Gaussian's local z)."""
    from .baseline import visible_points
    from ..rotations import quat_to_matrix

    with torch.no_grad():
        out = d(pose, transl=transl)
        normals = quat_to_matrix(out.quats[0])[..., :, 2]
    vis, _ = visible_points(out.means[0].double().numpy(), normals.double().numpy(), cam.K.double().numpy(),
                            cam.world_to_camera.double().numpy(), mask)
    return vis


def refine_avatar(avatar: Avatar, body: BodyModelData, fit: BodyFit, photo: np.ndarray, steps: int, lr: float = 0.02) -> Avatar:
    f = render_factor(fit)
    cam = crop_camera(fit, 1.0 / f)
    target = torch.as_tensor(_downsample(fit.crop.image, f), dtype=torch.float32)[: cam.height, : cam.width]
    matte = torch.as_tensor(_downsample(np.asarray(fit.crop.alpha, np.float32)[..., None], f),
                            dtype=torch.float32)[: cam.height, : cam.width]
    matte_sum = matte.sum().clamp_min(1.0) * 3
    d = AvatarDeformer(avatar, BodyModel(body))
    pose = fit.params.pose_tensor()
    transl = fit.params.transl_tensor()
    seen = torch.as_tensor(_seen_by_camera(d, pose, transl, cam, matte[..., 0].numpy()))[:, None]
    c0 = torch.as_tensor(avatar.colors, dtype=torch.float32)
    logit = torch.logit(c0.clamp(0.01, 0.99)).requires_grad_()
    offset = torch.zeros(avatar.num_gaussians, 3, requires_grad=True)
    base = d.means.clone()
    opt = torch.optim.Adam([{"params": [logit], "lr": lr}, {"params": [offset], "lr": lr * 0.01}])
    losses = []
    for _ in range(steps):
        d.means = base + offset
        out = d(pose, transl=transl)
        g = dataclasses.replace(out.frame(0), colors=torch.where(seen, torch.sigmoid(logit), c0))
        img = render(g, cam).image
        anchor = (torch.sigmoid(logit) - c0).square().sum(1)[seen[:, 0]].sum() / len(c0)
        loss = ((img - target) ** 2 * matte).sum() / matte_sum + OFFSET_WEIGHT * offset.square().sum(1).mean() \
            + COLOR_ANCHOR * anchor
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    d.means = base
    meta = {**avatar.meta, "refine": {"steps": steps, "loss_first": losses[0], "loss_last": losses[-1],
                                      "seen_fraction": float(seen.float().mean())}}
    colors = torch.where(seen, torch.sigmoid(logit), c0).detach()
    return Avatar(**{**vars(avatar), "colors": colors.double().numpy(),
                     "means": (base + offset).detach().double().numpy(), "meta": meta})
