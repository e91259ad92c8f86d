"""Public functional API: render(gaussians, camera or cameras) -> RenderOutput."""
from __future__ import annotations

import contextlib
from typing import Sequence, Union

import torch
from torch import Tensor

from ..limits import MAX_GAUSSIANS, check_image_size
from .projection import Projected, project
from .types import Camera, GaussianSet, RenderOutput

BACKENDS = ("auto", "fast", "torch", "baseline", "reference", "gsplat")


def _compose(feat: Tensor, t_final: Tensor, bg: Tensor) -> RenderOutput:
    """feat [H, W, 4] = sum w (rgb, z), t_final [H, W] -> image, alpha, depth."""
    alpha = 1 - t_final
    image = feat[..., :3] + t_final[..., None] * bg
    depth = torch.where(alpha > 1e-6, feat[..., 3] / alpha.clamp_min(1e-6), torch.zeros_like(alpha))
    return RenderOutput(image, alpha, depth)


def _feats(proj: Projected) -> Tensor:
    return torch.cat([proj.colors, proj.depths[:, None]], -1)  # [N, 4]


def _resolve(backend: str, g: GaussianSet) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend != "auto":
        return backend
    if g.device.type == "cuda":
        from .gsplat_backend import gsplat_available
        return "gsplat" if gsplat_available() else "torch"
    return "fast" if g.device.type == "cpu" else "torch"


def render_one(g: GaussianSet, cam: Camera, bg: Tensor, antialias: bool, fov_quirk: bool,
               backend: str) -> RenderOutput:
    """One camera; `backend` already resolved. Returns image [H,W,3], alpha/depth [H,W]."""
    W, H = cam.width, cam.height
    if len(g) == 0:
        z = torch.zeros(H, W, dtype=g.dtype, device=g.device)
        return RenderOutput(bg.expand(H, W, 3).clone(), z, z.clone())
    if backend == "reference":
        from .reference import render_reference
        return render_reference(g, cam, bg, antialias, fov_quirk)
    if backend == "fast":
        from .fast_cpu import render_fast
        out = render_fast(g, cam, bg, antialias, fov_quirk)
        if out is not None:
            return out
        backend = "torch"  # no kernel (warned once) or not a CPU float tensor
    proj = project(g, cam, antialias, fov_quirk)
    if backend == "gsplat":
        from .gsplat_backend import rasterize_gsplat
        feat, t = rasterize_gsplat(proj, _feats(proj), W, H)
    elif backend == "baseline":
        from .baseline import render_pairs
        feat, t = render_pairs(proj, _feats(proj), W, H)
    else:  # "torch"
        from .baseline import render_pairs_banded
        feat, t = render_pairs_banded(proj, _feats(proj), W, H)
    return _compose(feat, t, bg)


def render(gaussians: GaussianSet, cameras: Union[Camera, Sequence[Camera]],
           background=(1.0, 1.0, 1.0), antialias: bool = False, fov_quirk: bool = False,
           backend: str = "auto") -> RenderOutput:
    """Render N Gaussians from one camera or a batch of C cameras (same width and height).

    gaussians: GaussianSet (means [N,3], quats [N,4] wxyz, scales [N,3], opacities [N],
        colors [N,3], optional sh [N,K,3]); world = SMPL-X frame.
    cameras: Camera or a sequence of C Cameras (OpenCV K and world_to_camera).
    background: RGB [3] (white by default, as IDOL).
    antialias: graphdeco's mip filter (opacity * sqrt(det / det_dilated)); without it the
        0.3 px^2 dilation is still applied, uncompensated (classic 3DGS).
    fov_quirk: reproduce the official IDOL code's covariance Jacobian focal W / (2 fovx)
        (see projection.jacobian_focals); the projected means are unchanged.
    backend: "auto" (CPU -> "fast", CUDA -> "gsplat" if available else "torch"), "fast"
        (C++ tiles, pure-torch fallback), "torch" (banded pair list), "baseline" (plain
        pair list), "reference" (dense, tests only), "gsplat" (CUDA).
    Returns RenderOutput: image [H,W,3], alpha [H,W], depth [H,W] for one camera, or
        [C,H,W,3], [C,H,W], [C,H,W] for a sequence, in the Gaussians' dtype (float32 for
        half/bfloat16 inputs; autocast is disabled inside). Differentiable w.r.t. the
        Gaussians (and the camera pose when world_to_camera requires grad).
    Raises ValueError on bad shapes, NaN/Inf inputs, mismatched camera sizes or sizes over the
    caps of idol_core.limits (MAX_RENDER_SIDE, MAX_RENDER_PIXELS, MAX_GAUSSIANS).
    """
    if not isinstance(gaussians, GaussianSet):
        raise TypeError(f"gaussians must be a GaussianSet, got {type(gaussians).__name__}")
    gaussians.validate()
    single = isinstance(cameras, Camera)
    cams = [cameras] if single else list(cameras)
    if not cams or not all(isinstance(c, Camera) for c in cams):
        raise ValueError("cameras must be a Camera or a non-empty sequence of Cameras")
    if len({(c.width, c.height) for c in cams}) != 1:
        raise ValueError("all cameras of a batch must share width and height")
    check_image_size(cams[0].width, cams[0].height, "render")  # before any image buffer is allocated
    if len(gaussians) > MAX_GAUSSIANS:
        raise ValueError(f"{len(gaussians):,} Gaussians is over the cap of {MAX_GAUSSIANS:,}")
    for c in cams:
        c.check_finite()
    bg = torch.as_tensor(background, dtype=gaussians.dtype, device=gaussians.device)
    if bg.shape != (3,):
        raise ValueError(f"background must have shape [3], got {tuple(bg.shape)}")
    if not bool(torch.isfinite(bg).all()):
        raise ValueError("background contains non-finite values (NaN/Inf)")
    if gaussians.dtype not in (torch.float32, torch.float64):  # half / bfloat16: float32 maths
        gaussians, bg = gaussians.to(dtype=torch.float32), bg.float()
    be = _resolve(backend, gaussians)
    from . import fast_cpu
    if be == "fast" and fast_cpu.kernel_usable(gaussians):
        fast_cpu.check_finite(gaussians)
    else:
        gaussians.check_finite()
    dev = gaussians.device.type
    with torch.autocast(dev, enabled=False) if dev in ("cpu", "cuda") else contextlib.nullcontext():
        outs = [render_one(gaussians, c, bg, antialias, fov_quirk, be) for c in cams]
    if single:
        return outs[0]
    return RenderOutput(torch.stack([o.image for o in outs]), torch.stack([o.alpha for o in outs]),
                        torch.stack([o.depth for o in outs]))
