"""`--refine-steps N`: test-time optimisation of an avatar against its input photo.

The avatar, posed as in the photo, is rendered with the fitted camera for IDOL's 640x896
crop (at half resolution) and its colours and small position offsets are optimised with
Adam on the MSE to the matted crop (white background), with an L2 penalty on the offsets.
Only what the photo sees changes; hidden points keep their colours."""
from __future__ import annotations

import numpy as np
import torch

from ..avatar.avatar import Avatar
from ..avatar.deform import AvatarDeformer
from ..body import BodyModel
from ..body.model import BodyModelData
from ..render import Camera, GaussianSet, render

OFFSET_WEIGHT = 10.0
SCALE = 0.5  # render the crop at half resolution


def crop_camera(fit, scale: float = SCALE) -> Camera:
    from ..fit.framing import crop_intrinsics

    k = crop_intrinsics(fit.intrinsics, fit.crop.affine)
    k[:2] *= scale
    h, w = fit.crop.image.shape[:2]
    return Camera(torch.as_tensor(k), torch.as_tensor(fit.world_to_camera), round(w * scale), round(h * scale))


def _downsample(img: np.ndarray, f: int) -> np.ndarray:
    h, w = img.shape[0] // f * f, img.shape[1] // f * f
    return img[:h, :w].reshape(h // f, f, w // f, f, -1).mean((1, 3))


def refine_avatar(avatar: Avatar, body: BodyModelData, fit, photo: np.ndarray, steps: int, lr: float = 0.02) -> Avatar:
    from ..fit.api import full_pose_from_params

    cam = crop_camera(fit)
    target = torch.as_tensor(_downsample(fit.crop.image, round(1 / SCALE)), dtype=torch.float32)[: cam.height, : cam.width]
    d = AvatarDeformer(avatar, BodyModel(body))
    pose = full_pose_from_params(fit.params)
    transl = torch.as_tensor(np.asarray(fit.params["trans"], np.float32))[None]
    logit = torch.logit(torch.as_tensor(avatar.colors, dtype=torch.float32).clamp(0.01, 0.99)).requires_grad_()
    offset = torch.zeros(avatar.num_gaussians, 3, requires_grad=True)
    base = d.means.clone()
    opt = torch.optim.Adam([{"params": [logit], "lr": lr * 5}, {"params": [offset], "lr": lr * 0.01}])
    losses = []
    for _ in range(steps):
        d.means = base + offset
        out = d(pose, transl=transl)
        g = GaussianSet(means=out.means[0], quats=out.quats[0], scales=out.scales, opacities=out.opacities,
                        colors=torch.sigmoid(logit))
        img = render(g, cam).image
        loss = torch.mean((img - target) ** 2) + OFFSET_WEIGHT * offset.square().sum(1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    d.means = base
    meta = {**avatar.meta, "refine": {"steps": steps, "loss_first": losses[0], "loss_last": losses[-1]}}
    return Avatar(**{**vars(avatar), "colors": torch.sigmoid(logit).detach().double().numpy(),
                     "means": (base + offset).detach().double().numpy(), "meta": meta})
