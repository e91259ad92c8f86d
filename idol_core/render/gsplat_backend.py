"""CUDA backend: our torch projection (so antialias and fov_quirk behave exactly as on CPU)
+ gsplat 1.5.3's tile intersection and rasterize_to_pixels kernels (JIT-compiled by gsplat
on first use). Optional: nothing imports gsplat unless this backend is used.

Known differences to the reference (covered by the test tolerances): gsplat clamps alpha
at 0.999 (graphdeco/reference: 0.99) and cuts at its tile boxes instead of the 3-sigma
ellipse (only pairs with alpha < 0.011 * opacity differ).
"""
from __future__ import annotations

import functools

import torch
from torch import Tensor

from .projection import TILE, Projected


@functools.lru_cache(maxsize=1)
def gsplat_available() -> bool:
    """True when CUDA is usable and gsplat (with its CUDA extension) imports."""
    if not torch.cuda.is_available():
        return False
    try:
        import gsplat  # noqa: F401
        from gsplat.cuda._wrapper import (isect_offset_encode, isect_tiles,  # noqa: F401
                                          rasterize_to_pixels)
        from gsplat.cuda._backend import _C  # loads (or JIT-compiles, minutes) the extension
    except Exception:  # noqa: BLE001 - any import/JIT failure means "not available"
        return False
    return _C is not None


def _radii(proj: Projected) -> Tensor:
    """[N, 2] int32 half-extents in pixels from our exact boxes (0 = culled)."""
    r = proj.rects.long()
    cx, cy = proj.means2d.detach()[:, 0], proj.means2d.detach()[:, 1]
    rx = torch.maximum((r[:, 2] + 1.0 - cx).abs(), (cx - r[:, 0]).abs()).ceil()
    ry = torch.maximum((r[:, 3] + 1.0 - cy).abs(), (cy - r[:, 1]).abs()).ceil()
    rad = torch.stack([rx, ry], -1).clamp(0, 2 ** 20).to(torch.int32)
    return torch.where(proj.valid[:, None], rad, torch.zeros_like(rad))


def rasterize_gsplat(proj: Projected, feats: Tensor, width: int,
                     height: int) -> tuple[Tensor, Tensor]:
    """feats [N, 4] -> (sum_i w_i feats_i [H, W, 4], transmittance [H, W]), on CUDA."""
    if not gsplat_available():
        raise RuntimeError("gsplat backend needs CUDA and gsplat 1.5.3 "
                           "(pip install gsplat==1.5.3)")
    import gsplat
    from gsplat.cuda._wrapper import isect_offset_encode, isect_tiles, rasterize_to_pixels

    dev = proj.means2d.device
    f32 = torch.float32
    means2d = proj.means2d.to(f32)[None]  # [1, N, 2]
    radii = _radii(proj)
    if tuple(int(x) for x in gsplat.__version__.split(".")[:2]) < (1, 5):
        radii = radii.max(-1).values  # gsplat < 1.5 takes one radius per Gaussian
    depths = torch.where(proj.valid, proj.depths, torch.full_like(proj.depths, 1e10)).to(f32)[None]
    tw, th = (width + TILE - 1) // TILE, (height + TILE - 1) // TILE
    _, isect_ids, flatten_ids = isect_tiles(means2d.detach(), radii[None], depths.detach(),
                                            TILE, tw, th)
    offsets = isect_offset_encode(isect_ids, 1, tw, th)
    bg = torch.zeros(1, feats.shape[1], dtype=f32, device=dev)
    out, alpha = rasterize_to_pixels(means2d, proj.conics.to(f32)[None], feats.to(f32)[None],
                                     proj.opacities.to(f32)[None], width, height, TILE,
                                     offsets, flatten_ids, backgrounds=bg)
    dt = proj.means2d.dtype
    return out[0].to(dt), (1 - alpha[0, ..., 0]).to(dt)
