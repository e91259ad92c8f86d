"""Plain pair-list rasterizer in ordinary torch ops + autograd (benchmark baseline and the
no-compiler fallback of the fast path).

Every (Gaussian, pixel) pair inside the Gaussian's box with Mahalanobis^2 <= 9 and
alpha >= 1/255 is listed, sorted by (pixel, depth), and composited per pixel with a
segmented exclusive cumulative product (done as a float64 cumsum of log(1 - alpha)).
Same semantics as the reference and the C++ kernel. Memory grows with the pair count;
`render_pairs_banded` bounds it by rendering row bands under activation checkpointing.
"""
from __future__ import annotations

import torch
from torch import Tensor
from torch.utils.checkpoint import checkpoint

from .projection import ALPHA_MAX, ALPHA_MIN, Q_MAX, T_MIN, Projected


def rasterize_pairs(means2d: Tensor, conics: Tensor, opacities: Tensor, feats: Tensor,
                    rects: Tensor, rank: Tensor, width: int, row0: int, row1: int
                    ) -> tuple[Tensor, Tensor]:
    """Rows [row0, row1) of the image.

    means2d [N, 2], conics [N, 3], opacities [N], feats [N, F] (composited channels),
    rects [N, 4] int32 inclusive pixel boxes (x0 > x1: culled), rank [N] int64 depth rank.
    Returns feat [R, W, F] = sum_i w_i f_i and transmittance T [R, W]."""
    dev, dt = means2d.device, means2d.dtype
    n_rows, F = row1 - row0, feats.shape[1]
    npix = n_rows * width
    with torch.no_grad():
        r = rects.long()
        x0, x1 = r[:, 0], r[:, 2]
        y0, y1 = r[:, 1].clamp_min(row0), r[:, 3].clamp_max(row1 - 1)
        w, h = (x1 - x0 + 1).clamp_min(0), (y1 - y0 + 1).clamp_min(0)
        cnt = w * h
        gid = torch.repeat_interleave(torch.arange(len(cnt), device=dev), cnt)
        start = torch.repeat_interleave(cnt.cumsum(0) - cnt, cnt)
        local = torch.arange(len(gid), device=dev) - start
        px = x0[gid] + local % w[gid]
        py = y0[gid] + local // w[gid]
        # Cull pairs (no grad), then sort the survivors by (pixel, depth).
        dx = px.to(dt) + 0.5 - means2d[gid, 0]
        dy = py.to(dt) + 0.5 - means2d[gid, 1]
        cg = conics[gid]
        q = cg[:, 0] * dx * dx + 2 * cg[:, 1] * dx * dy + cg[:, 2] * dy * dy
        a = (opacities[gid] * torch.exp(-0.5 * q)).clamp(max=ALPHA_MAX)
        keep = (q <= Q_MAX) & (a >= ALPHA_MIN)
        gid, px, py = gid[keep], px[keep], py[keep]
        pix = (py - row0) * width + px
        perm = torch.argsort(pix * (len(rank) + 1) + rank[gid])
        gid, px, py, pix = gid[perm], px[perm], py[perm], pix[perm]
        counts = torch.bincount(pix, minlength=npix)
        seg_start = torch.repeat_interleave(counts.cumsum(0) - counts, counts)

    # Differentiable part, on the kept pairs only.
    dx = px.to(dt) + 0.5 - means2d[gid, 0]
    dy = py.to(dt) + 0.5 - means2d[gid, 1]
    cg = conics[gid]
    q = cg[:, 0] * dx * dx + 2 * cg[:, 1] * dx * dy + cg[:, 2] * dy * dy
    alpha = (opacities[gid] * torch.exp(-0.5 * q)).clamp(max=ALPHA_MAX)
    log1m = torch.log1p(-alpha).double()
    cs = log1m.cumsum(0)
    base = (cs - log1m)[seg_start]  # cumulative sum before this pixel's first pair
    t_excl = torch.exp(cs - log1m - base)
    with torch.no_grad():
        used = torch.exp(cs - base) >= T_MIN  # graphdeco's early stop
    wgt = (alpha * t_excl.to(dt)) * used
    out = torch.zeros(npix, F, dtype=dt, device=dev).index_add(0, pix, wgt[:, None] * feats[gid])
    log_t = torch.zeros(npix, dtype=torch.float64, device=dev).index_add(0, pix, log1m * used)
    return out.reshape(n_rows, width, F), torch.exp(log_t).to(dt).reshape(n_rows, width)


def _depth_rank(proj: Projected) -> Tensor:
    z = torch.where(proj.valid, proj.depths.detach(), torch.full_like(proj.depths, float("inf")))
    order = torch.argsort(z, stable=True)
    rank = torch.empty_like(order)
    rank[order] = torch.arange(len(order), device=order.device)
    return rank


def render_pairs(proj: Projected, feats: Tensor, width: int, height: int) -> tuple[Tensor, Tensor]:
    """The plain baseline: the whole image as one pair list. feats [N, F] -> [H, W, F], [H, W]."""
    return rasterize_pairs(proj.means2d, proj.conics, proj.opacities, feats, proj.rects,
                           _depth_rank(proj), width, 0, height)


def _bands(rects: Tensor, height: int, pairs_per_band: int) -> list[tuple[int, int]]:
    """Row ranges holding about `pairs_per_band` box pairs each (exact per-row counts)."""
    r = rects.long()
    w = (r[:, 2] - r[:, 0] + 1).clamp_min(0) * (r[:, 3] >= r[:, 1])
    diff = torch.zeros(height + 1, dtype=torch.long, device=r.device)
    diff.index_add_(0, r[:, 1].clamp(0, height), w)
    diff.index_add_(0, (r[:, 3] + 1).clamp(0, height), -w)
    cum = diff[:height].cumsum(0).cumsum(0).cpu()  # pairs in rows [0, y]
    bands, r0 = [], 0
    while r0 < height:
        base = int(cum[r0 - 1]) if r0 else 0
        r1 = int(torch.searchsorted(cum, base + pairs_per_band, right=True))
        r1 = min(height, max(r0 + 1, r1))
        bands.append((r0, r1))
        r0 = r1
    return bands


def render_pairs_banded(proj: Projected, feats: Tensor, width: int, height: int,
                        pairs_per_band: int = 1_000_000) -> tuple[Tensor, Tensor]:
    """Same result in row bands of about `pairs_per_band` box pairs; with grad enabled each
    band is checkpointed (recomputed in backward) so memory stays ~ one band's pairs."""
    rank = _depth_rank(proj)
    outs, ts = [], []
    grad = torch.is_grad_enabled() and any(
        t.requires_grad for t in (proj.means2d, proj.conics, proj.opacities, feats))
    for r0, r1 in _bands(proj.rects, height, pairs_per_band):
        args = (proj.means2d, proj.conics, proj.opacities, feats, proj.rects, rank, width, r0, r1)
        if grad:
            o, t = checkpoint(rasterize_pairs, *args, use_reentrant=False)
        else:
            o, t = rasterize_pairs(*args)
        outs.append(o)
        ts.append(t)
    return torch.cat(outs, 0), torch.cat(ts, 0)
