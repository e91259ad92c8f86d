"""Fast CPU path: C++ projection + tile rasterizer, each a custom autograd.Function with a
hand-written backward (csrc/). Almost no torch ops run per call, so it stays fast when
the cores are oversubscribed (torch's intra-op threads are not, measured).

- Camera pose needing a gradient: the torch projection (projection.py) is used instead,
  followed by the same C++ rasterizer.
- No compiler / build failure: the banded pure-torch pair list (baseline.py), one warning.
"""
from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor

from . import _build
from .projection import JAC_CLAMP, TILE, gaussian_colors, jacobian_focals, project
from .types import Camera, GaussianSet, RenderOutput


def _ptr(t: Tensor) -> int:
    return t.data_ptr()


def _ok(status: int) -> None:
    """The kernels return 0, or 1 when they could not run (e.g. no memory for a thread)."""
    if status != 0:
        raise MemoryError("the C++ rasterizer could not run (out of memory or threads)")


def _suffix(dt: torch.dtype) -> str:
    return "f32" if dt == torch.float32 else "f64"


def camera_params(cam: Camera, fov_quirk: bool) -> Tensor:
    """float64 [24]: R (9), t (3), fx, fy, cx, cy, jfx, jfy, limx, limy, near, far, W, H."""
    w2c = cam.world_to_camera.detach().cpu().double()
    k = cam.K.detach().cpu().double()
    jfx, jfy, tanx, tany = jacobian_focals(cam, fov_quirk)
    tail = [k[0, 0], k[1, 1], k[0, 2], k[1, 2], jfx, jfy, JAC_CLAMP * tanx, JAC_CLAMP * tany,
            cam.near, cam.far, cam.width, cam.height]
    return torch.cat([w2c[:3, :3].reshape(-1), w2c[:3, 3],
                      torch.tensor([float(v) for v in tail], dtype=torch.float64)])


class _Project(torch.autograd.Function):
    """(means [N,3], quats [N,4], scales [N,3], opacities [N]) ->
    means2d [N,2], conics [N,3], opacities' [N], depths [N]; rects [N,4] int32 (no grad)."""

    @staticmethod
    def forward(ctx, means, quats, scales, opacities, cam, antialias):
        dt, n = means.dtype, means.shape[0]
        ins = [x.detach().contiguous() for x in (means, quats, scales, opacities)]
        m2d, con = torch.empty(n, 2, dtype=dt), torch.empty(n, 3, dtype=dt)
        op, dep = torch.empty(n, dtype=dt), torch.empty(n, dtype=dt)
        rects = torch.empty(n, 4, dtype=torch.int32)
        _ok(getattr(_build.kernel(), f"idol_project_fwd_{_suffix(dt)}")(
            n, *map(_ptr, ins), _ptr(cam), int(antialias), _ptr(m2d), _ptr(con), _ptr(op),
            _ptr(dep), _ptr(rects), torch.get_num_threads()))
        ctx.save_for_backward(*ins, cam, rects)
        ctx.antialias = antialias
        ctx.set_materialize_grads(False)  # unused outputs: None -> null pointer, no zero fill
        ctx.mark_non_differentiable(rects)
        return m2d, con, op, dep, rects

    @staticmethod
    def backward(ctx, g_m2d, g_con, g_op, g_dep, _g_rects):
        m, q, s, o, cam, rects = ctx.saved_tensors
        gs_in = [_opt_ptr(g, m.dtype) for g in (g_m2d, g_con, g_op, g_dep)]
        gm, gq, gs, go = (torch.empty_like(x) for x in (m, q, s, o))
        _ok(getattr(_build.kernel(), f"idol_project_bwd_{_suffix(m.dtype)}")(
            m.shape[0], _ptr(m), _ptr(q), _ptr(s), _ptr(o), _ptr(cam), int(ctx.antialias),
            _ptr(rects), *[p for _, p in gs_in], _ptr(gm), _ptr(gq), _ptr(gs), _ptr(go),
            torch.get_num_threads()))
        return gm, gq, gs, go, None, None


class _Rasterize(torch.autograd.Function):
    """(means2d [N,2], conics [N,3], opacities [N], colors [N,3], depths [N]) ->
    image [H,W,3] (background composited), alpha [H,W], depth [H,W]."""

    @staticmethod
    def forward(ctx, means2d, conics, opacities, colors, depths, rects, offsets, ids, bg, width,
                height):
        dt = means2d.dtype
        ins = [x.detach().to(dt).contiguous() for x in (means2d, conics, opacities, colors, depths)]
        img = torch.empty(height, width, 3, dtype=dt)
        alpha, depth, t_final = (torch.empty(height, width, dtype=dt) for _ in range(3))
        last = torch.empty(height, width, dtype=torch.int32)
        _ok(getattr(_build.kernel(), f"idol_raster_fwd_{_suffix(dt)}")(
            width, height, _ptr(offsets), _ptr(ids), *map(_ptr, ins), _ptr(rects), _ptr(bg),
            _ptr(img), _ptr(alpha), _ptr(depth), _ptr(t_final), _ptr(last), torch.get_num_threads()))
        ctx.save_for_backward(*ins, rects, offsets, ids, bg, depth, t_final, last)
        ctx.size = (width, height)
        ctx.set_materialize_grads(False)
        return img, alpha, depth

    @staticmethod
    def backward(ctx, g_img, g_alpha, g_depth):
        m, c, o, col, dep, rects, offsets, ids, bg, depth, t_final, last = ctx.saved_tensors
        (width, height), dt, n = ctx.size, m.dtype, m.shape[0]
        gs_in = [_opt_ptr(g, dt) for g in (g_img, g_alpha, g_depth)]  # None -> null = zeros
        outs = [torch.empty_like(x) for x in (m, c, o, col, dep)]
        _ok(getattr(_build.kernel(), f"idol_raster_bwd_{_suffix(dt)}")(
            width, height, n, _ptr(offsets), _ptr(ids), _ptr(m), _ptr(c), _ptr(o), _ptr(col),
            _ptr(dep), _ptr(rects), _ptr(bg), _ptr(depth), _ptr(t_final), _ptr(last),
            *[p for _, p in gs_in], *map(_ptr, outs), torch.get_num_threads()))
        return (*outs, None, None, None, None, None, None)


def _opt_ptr(g: Optional[Tensor], dt: torch.dtype) -> tuple[Optional[Tensor], Optional[int]]:
    """(tensor kept alive, pointer or None) for an optional incoming gradient."""
    if g is None:
        return None, None
    g = g.to(dt).contiguous()
    return g, _ptr(g)


def _bin(rects: Tensor, depths: Tensor, width: int, height: int) -> tuple[Tensor, Tensor]:
    """Depth-ordered per-tile Gaussian lists: offsets [ntiles+1] int32, ids [M] int32."""
    lib, n = _build.kernel(), rects.shape[0]
    ntiles = ((width + TILE - 1) // TILE) * ((height + TILE - 1) // TILE)
    if not (0 < width <= 1 << 16 and 0 < height <= 1 << 16) or n >= 1 << 28:  # int32 arguments, 64-bit strides
        raise ValueError(f"render size {width}x{height} or {n} Gaussians out of the kernel's range")
    m = lib.idol_raster_bin_count(n, width, height, _ptr(rects))
    if m < 0:
        raise ValueError(f"tile binning refused {width}x{height}")
    if m >= 2 ** 31:
        raise MemoryError(f"{m} tile entries exceed the int32 index range")
    offsets = torch.empty(ntiles + 1, dtype=torch.int32)
    ids = torch.empty(max(m, 1), dtype=torch.int32)
    dep = depths.detach().contiguous()
    got = getattr(lib, f"idol_raster_bin_{_suffix(dep.dtype)}")(
        n, width, height, _ptr(dep), _ptr(rects), _ptr(offsets), _ptr(ids), max(m, 1))
    if got != m:
        raise RuntimeError(f"tile binning mismatch ({got} != {m})")
    return offsets, ids


def kernel_usable(g: GaussianSet) -> bool:
    """True when render_fast will take the C++ path for these Gaussians."""
    return _usable(g) and _build.kernel() is not None


def check_finite(g: GaussianSet) -> None:
    """GaussianSet.check_finite in one C++ pass per tensor (no torch ops: see module doc)."""
    fn = getattr(_build.kernel(), f"idol_count_nonfinite_{_suffix(g.dtype)}")
    for name in ("means", "quats", "scales", "opacities", "colors", "sh"):
        t = getattr(g, name)
        if t is None or t.numel() == 0:
            continue
        t = t.detach().contiguous()
        bad = fn(_ptr(t), t.numel())
        if bad:
            raise ValueError(f"GaussianSet.{name} contains {bad} non-finite value(s) (NaN/Inf)")


def _usable(g: GaussianSet) -> bool:
    return g.device.type == "cpu" and g.dtype in (torch.float32, torch.float64)


def render_fast(g: GaussianSet, cam: Camera, bg: Tensor, antialias: bool = False,
                fov_quirk: bool = False) -> Optional[RenderOutput]:
    """One camera on the C++ path; None when the kernel is unavailable (caller falls back)."""
    if not _usable(g) or _build.kernel() is None:
        return None
    W, H = cam.width, cam.height
    if cam.world_to_camera.requires_grad or cam.K.requires_grad:
        p = project(g, cam, antialias, fov_quirk)  # torch: gradients reach the camera
        m2d, con, op, dep, rects = p.means2d, p.conics, p.opacities, p.depths, p.rects.contiguous()
    else:
        m2d, con, op, dep, rects = _Project.apply(g.means, g.quats, g.scales, g.opacities,
                                                  camera_params(cam, fov_quirk), antialias)
    colors = gaussian_colors(g, cam)
    offsets, ids = _bin(rects, dep, W, H)
    img, alpha, depth = _Rasterize.apply(m2d, con, op, colors, dep, rects, offsets, ids,
                                         bg.detach().to(g.dtype).contiguous(), W, H)
    return RenderOutput(img, alpha, depth)

