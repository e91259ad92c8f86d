"""Fast CPU path: torch projection (autograd) + C++ tile rasterizer with a hand-written
backward (custom autograd.Function). Falls back to the banded pair-list rasterizer in pure
torch when the kernel cannot be built (see _build.py)."""
from __future__ import annotations

import torch
from torch import Tensor

from . import _build
from .baseline import render_pairs_banded
from .projection import TILE, Projected


def _ptr(t: Tensor) -> int:
    return t.data_ptr()


class _RasterizeTiles(torch.autograd.Function):
    """(means2d [N,2], conics [N,3], opacities [N], feats [N,4]) -> feat [H,W,4], T [H,W]."""

    @staticmethod
    def forward(ctx, means2d, conics, opacities, feats, rects, offsets, tile_gauss, width, height):
        lib = _build.kernel()
        dt = means2d.dtype
        suf = "f32" if dt == torch.float32 else "f64"
        ins = [x.detach().contiguous() for x in (means2d, conics, opacities, feats)]
        out_f = torch.empty(height, width, 4, dtype=dt)
        out_t = torch.empty(height, width, dtype=dt)
        out_l = torch.empty(height, width, dtype=torch.int32)
        getattr(lib, f"idol_raster_fwd_{suf}")(
            width, height, _ptr(offsets), _ptr(tile_gauss), *map(_ptr, ins), _ptr(rects),
            _ptr(out_f), _ptr(out_t), _ptr(out_l), torch.get_num_threads())
        ctx.save_for_backward(*ins, rects, offsets, tile_gauss, out_t, out_l)
        ctx.size = (width, height)
        return out_f, out_t

    @staticmethod
    def backward(ctx, g_feat, g_t):
        lib = _build.kernel()
        m, c, o, f, rects, offsets, tile_gauss, out_t, out_l = ctx.saved_tensors
        width, height = ctx.size
        dt = m.dtype
        suf = "f32" if dt == torch.float32 else "f64"
        g_feat = torch.zeros(height, width, 4, dtype=dt) if g_feat is None else g_feat.to(dt).contiguous()
        g_t = torch.zeros(height, width, dtype=dt) if g_t is None else g_t.to(dt).contiguous()
        n = m.shape[0]
        gm, gc = torch.empty(n, 2, dtype=dt), torch.empty(n, 3, dtype=dt)
        go, gf = torch.empty(n, dtype=dt), torch.empty(n, 4, dtype=dt)
        getattr(lib, f"idol_raster_bwd_{suf}")(
            width, height, n, _ptr(offsets), _ptr(tile_gauss), _ptr(m), _ptr(c), _ptr(o), _ptr(f),
            _ptr(rects), _ptr(out_t), _ptr(out_l), _ptr(g_feat), _ptr(g_t),
            _ptr(gm), _ptr(gc), _ptr(go), _ptr(gf), torch.get_num_threads())
        return gm, gc, go, gf, None, None, None, None, None


def _bin(proj: Projected, width: int, height: int, lib) -> tuple[Tensor, Tensor]:
    """Depth-ordered per-tile Gaussian lists: offsets [ntiles+1] int32, ids [M] int32."""
    ntiles = ((width + TILE - 1) // TILE) * ((height + TILE - 1) // TILE)
    r = proj.rects.long()
    ok = (r[:, 0] <= r[:, 2]) & (r[:, 1] <= r[:, 3])
    per = ((r[:, 2] // TILE - r[:, 0] // TILE + 1) * (r[:, 3] // TILE - r[:, 1] // TILE + 1)) * ok
    m = int(per.sum())
    if m >= 2 ** 31:
        raise MemoryError(f"{m} tile entries exceed the int32 index range")
    z = torch.where(ok, proj.depths.detach(), torch.full_like(proj.depths, float("inf")))
    order = torch.argsort(z, stable=True).to(torch.int32).contiguous()
    offsets = torch.empty(ntiles + 1, dtype=torch.int32)
    ids = torch.empty(max(m, 1), dtype=torch.int32)
    got = lib.idol_raster_bin(len(order), width, height, _ptr(order), _ptr(proj.rects),
                              _ptr(offsets), _ptr(ids), m)
    if got != m:
        raise RuntimeError(f"tile binning mismatch ({got} != {m})")
    return offsets, ids


def rasterize(proj: Projected, feats: Tensor, width: int, height: int) -> tuple[Tensor, Tensor]:
    """feats [N, 4] -> (sum_i w_i feats_i [H, W, 4], transmittance [H, W])."""
    lib = _build.kernel() if proj.means2d.device.type == "cpu" else None
    if lib is None or proj.means2d.dtype not in (torch.float32, torch.float64):
        return render_pairs_banded(proj, feats, width, height)
    rects = proj.rects.contiguous()
    offsets, ids = _bin(proj, width, height, lib)
    return _RasterizeTiles.apply(proj.means2d, proj.conics, proj.opacities, feats.to(proj.means2d),
                                 rects, offsets, ids, width, height)
