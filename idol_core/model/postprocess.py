"""Gaussian scales from nearest-neighbour spacing (IDOL: scale = (radius + 1) * sqrt(mean squared
distance to the 3 nearest other points), recomputed on the deformed points, detached).

The authors use simple-knn's `distCUDA2` (approximate, Morton-ordered boxes); this is exact.
CPU: scipy cKDTree (200K points in well under a second). CUDA: chunked brute force.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def knn_mean_sq_dist(points: Tensor, k: int = 3, chunk: int = 4096) -> Tensor:
    """points [B, N, 3] -> [B, N] mean squared distance to the k nearest other points
    (clamped to >= 1e-7 as distCUDA2), no gradient."""
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be [B, N, 3], got {tuple(points.shape)}")
    b, n, _ = points.shape
    if n <= k:
        raise ValueError(f"need more than {k} points, got {n}")
    with torch.no_grad():
        p = points.detach().float()
        if p.device.type == "cpu":
            from scipy.spatial import cKDTree
            out = []
            for pb in p.numpy().astype(np.float64):
                d, _ = cKDTree(pb).query(pb, k=k + 1, workers=-1)
                out.append(torch.from_numpy((d[:, 1:] ** 2).mean(1)))
            res = torch.stack(out).float()
        else:
            res = torch.stack([_knn_brute_force(pb, k, chunk) for pb in p])
        return res.clamp_min(1e-7).to(points.device)


def _knn_brute_force(p: Tensor, k: int, chunk: int) -> Tensor:
    """p [N, 3] -> [N] mean squared distance to the k nearest others, in chunks of rows."""
    n = p.shape[0]
    out = torch.empty(n, device=p.device)
    for s in range(0, n, chunk):
        d2 = torch.cdist(p[s:s + chunk], p).square_()  # [c, N]
        rows = torch.arange(d2.shape[0], device=p.device)
        d2[rows, rows + s] = float("inf")  # not itself
        out[s:s + chunk] = d2.topk(k, dim=1, largest=False).values.mean(1)
    return out


def knn_scale(points: Tensor, radius: Tensor) -> Tensor:
    """points [B, N, 3], radius [B, N, 3] in [-1, 1] -> scales [B, N, 3] (linear), gradient
    flows through `radius` only."""
    if radius.shape != points.shape:
        raise ValueError(f"radius {tuple(radius.shape)} must match points {tuple(points.shape)}")
    base = knn_mean_sq_dist(points).sqrt().to(radius.dtype)  # [B, N]
    return (radius + 1) * base[..., None]
