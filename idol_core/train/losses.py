"""The training objective (IDOL-FACTS "Training"), on images mapped to [-1, 1]:

    total = w_mse * MSE + w_lpips * LPIPS-VGG + w_offset * mean(offset^2) [+ w_ssim * (1 - SSIM)]

(defaults 20 / 10 / 1 / 0; the paper's text says MSE : perceptual = 1 : 1, its code 20 : 10).
Also the eval metrics: MSE and PSNR on [0, 1], SSIM (11x11 Gaussian window, sigma 1.5, valid
region, as pytorch-msssim / skimage with gaussian_weights), LPIPS-VGG.
"""
from __future__ import annotations

import math
from typing import Optional

import torch
import torch.nn.functional as F
from torch import Tensor

from .config import LossConfig


def to_nchw(images: Tensor) -> Tensor:
    """[..., H, W, 3] -> [M, 3, H, W]."""
    return images.reshape(-1, *images.shape[-3:]).permute(0, 3, 1, 2)


def box_down(x: Tensor, factor: int) -> Tensor:
    """[M, C, H, W] box filter by an integer factor."""
    return x if factor == 1 else F.avg_pool2d(x, factor, factor)


def _gaussian_window(size: int = 11, sigma: float = 1.5, device=None, dtype=torch.float32) -> Tensor:
    x = torch.arange(size, device=device, dtype=dtype) - (size - 1) / 2
    g = torch.exp(-x * x / (2 * sigma * sigma))
    return g / g.sum()


def ssim(x: Tensor, y: Tensor, data_range: float = 1.0, size: int = 11, sigma: float = 1.5) -> Tensor:
    """x, y [M, C, H, W] -> [M] mean SSIM (separable Gaussian window, valid region)."""
    assert x.shape == y.shape and x.ndim == 4
    c = x.shape[1]
    g = _gaussian_window(size, sigma, x.device, x.dtype)
    gx, gy = g.view(1, 1, 1, -1).expand(c, 1, 1, size), g.view(1, 1, -1, 1).expand(c, 1, size, 1)
    blur = lambda t: F.conv2d(F.conv2d(t, gx, groups=c), gy, groups=c)  # noqa: E731
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return s.mean((1, 2, 3))


def psnr(mse: Tensor, data_range: float = 1.0) -> Tensor:
    return 10 * torch.log10(data_range ** 2 / mse.clamp_min(1e-12))


def mv_color_active(cfg: LossConfig, step: int) -> bool:
    return cfg.mv_color > 0 and (cfg.mv_color_until == 0 or step < cfg.mv_color_until)


def training_loss(pred: Tensor, target: Tensor, offsets: Tensor, cfg: LossConfig, step: int = 0,
                  lpips_net: Optional[torch.nn.Module] = None, colors: Optional[Tensor] = None,
                  color_targets: Optional[Tensor] = None) -> dict[str, Tensor]:
    """pred, target [B, V, H, W, 3] in [0, 1]; offsets [B, N, 3] (raw predictions); colors,
    color_targets [B, N, 3] in [0, 1] (only for the optional mv_color term).
    Returns {"total", "mse", "offset", and "lpips" / "ssim" / "mv_color" when used} (scalars;
    mse on [-1, 1])."""
    assert pred.shape == target.shape and pred.shape[-1] == 3, (tuple(pred.shape), tuple(target.shape))
    p, t = pred * 2 - 1, target * 2 - 1
    out = {"mse": (p - t).square().mean(), "offset": offsets.square().mean()}
    total = cfg.mse * out["mse"] + cfg.offset * out["offset"]
    if cfg.lpips > 0 and step % cfg.lpips_every == 0:
        if lpips_net is None:
            from .lpips import load_lpips

            lpips_net = load_lpips(device=pred.device)
        out["lpips"] = lpips_net(box_down(to_nchw(p), cfg.lpips_factor), box_down(to_nchw(t), cfg.lpips_factor)).mean()
        total = total + cfg.lpips * out["lpips"]
    if cfg.ssim > 0:
        out["ssim"] = ssim(to_nchw(p), to_nchw(t), data_range=2.0).mean()
        total = total + cfg.ssim * (1 - out["ssim"])
    if mv_color_active(cfg, step) and colors is not None and color_targets is not None:
        out["mv_color"] = (2 * (colors - color_targets)).square().mean()
        total = total + cfg.mv_color * out["mv_color"]
    out["total"] = total
    return out


def image_metrics(pred: Tensor, target: Tensor, lpips_net: Optional[torch.nn.Module] = None) -> dict[str, list[float]]:
    """pred, target [M, H, W, 3] in [0, 1] -> per-image MSE, PSNR, SSIM (and LPIPS if a net is given)."""
    with torch.no_grad():
        p, t = pred.clamp(0, 1).float(), target.float()
        mse = (p - t).square().mean((1, 2, 3))
        out = {"mse": mse.tolist(), "psnr": psnr(mse).tolist(), "ssim": ssim(to_nchw(p), to_nchw(t)).tolist()}
        if lpips_net is not None:
            out["lpips"] = torch.cat([lpips_net(to_nchw(p[i:i + 4]) * 2 - 1, to_nchw(t[i:i + 4]) * 2 - 1)
                                      for i in range(0, len(p), 4)]).tolist()
    return out


def mean(values: list[float]) -> float:
    return float(sum(values) / len(values)) if values else math.nan
