"""Silhouette agreement as a cheap, unbiased, differentiable chamfer between projected body
surface samples and the person mask:

- outside: every projected sample pays its distance to the mask (a distance transform of the
  mask, linearised around the sample), so the body shrinks into the mask;
- cover: every mask boundary pixel pays its distance to the nearest projected sample, so the
  body grows to fill the mask.

Only the image is known: samples projected outside the photo pay nothing, and mask boundary
pixels on the photo border (a person cut by the frame) are not boundaries.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor


class SilhouetteTarget:
    def __init__(self, mask: np.ndarray, resolution: int = 256, max_boundary: int = 400, pad: float = 0.15):
        """mask [H, W] in [0, 1] (photo pixels). The distance transform lives on a grid over the
        mask box (+pad, clipped to the photo) with `resolution` cells on its long side."""
        import cv2

        m = np.asarray(mask, np.float32)
        h, w = m.shape
        hard = m > 0.5
        ys, xs = np.nonzero(hard)
        if xs.size == 0:
            raise ValueError("empty mask")
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        p = pad * max(x1 - x0, y1 - y0)
        self.x0, self.y0 = max(0, int(x0 - p)), max(0, int(y0 - p))
        self.x1, self.y1 = min(w, int(np.ceil(x1 + p))), min(h, int(np.ceil(y1 + p)))
        self.image_size = (w, h)
        s = resolution / max(self.x1 - self.x0, self.y1 - self.y0)
        gw, gh = max(4, round((self.x1 - self.x0) * s)), max(4, round((self.y1 - self.y0) * s))
        self.scale = np.array([gw / (self.x1 - self.x0), gh / (self.y1 - self.y0)])
        small = cv2.resize(m[self.y0:self.y1, self.x0:self.x1], (gw, gh), interpolation=cv2.INTER_AREA) > 0.5
        dt = cv2.distanceTransform((~small).astype(np.uint8), cv2.DIST_L2, 5) / self.scale.mean()  # photo px
        gy, gx = np.gradient(dt)  # per grid cell
        self.dt = torch.tensor(dt, dtype=torch.float32)
        self.dt_grad = torch.tensor(np.stack([gx * self.scale[0], gy * self.scale[1]], -1), dtype=torch.float32)
        self.grid_hw = (gh, gw)
        # boundary: mask pixels with a non-mask 4-neighbour, away from the photo border
        er = cv2.erode(hard.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
        by, bx = np.nonzero(hard & ~er.astype(bool))
        keep = (bx > 1) & (by > 1) & (bx < w - 2) & (by < h - 2)
        bx, by = bx[keep], by[keep]
        if bx.size > max_boundary:
            sel = np.linspace(0, bx.size - 1, max_boundary).astype(int)
            bx, by = bx[sel], by[sel]
        self.boundary = torch.tensor(np.stack([bx + 0.5, by + 0.5], 1), dtype=torch.float32)  # [B, 2]
        self.refresh = 2  # nearest samples are recomputed every `refresh` calls (they change slowly)
        self._nearest: tuple[Tensor, int] | None = None
        self._calls = 0

    def distances(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        """uv [(K,) N, 2] projected samples (photo px; K: an optional batch of bodies) -> (outside
        distance per sample [(K,) N] (0 outside the photo), nearest-sample distance per boundary
        pixel [(K,) B]), both in photo pixels."""
        w, h = self.image_size
        u_, v_ = uv[..., 0], uv[..., 1]
        in_photo = ((u_ >= 0) & (u_ <= w) & (v_ >= 0) & (v_ <= h)).float()
        gh, gw = self.grid_hw
        with torch.no_grad():
            ix = ((u_ - self.x0) * float(self.scale[0])).floor().long().clamp(0, gw - 1)
            iy = ((v_ - self.y0) * float(self.scale[1])).floor().long().clamp(0, gh - 1)
            val, grad = self.dt[iy, ix], self.dt_grad[iy, ix]
        # first-order expansion of the distance transform around the current samples
        d = val + ((uv - uv.detach()) * grad).sum(-1)
        # beyond the grid (but inside the photo): add the distance to the grid box
        ox = torch.relu(self.x0 - u_) + torch.relu(u_ - self.x1)
        oy = torch.relu(self.y0 - v_) + torch.relu(v_ - self.y1)
        outside = (d + ox + oy) * in_photo
        if self.boundary.shape[0] == 0:
            return outside, uv.new_zeros(*uv.shape[:-2], 0)
        self._calls += 1
        if self._nearest is None or self._nearest[1] != tuple(uv.shape) or self._calls % self.refresh == 0:
            u = uv.detach().reshape(-1, *uv.shape[-2:]).numpy()  # [K', N, 2]
            b = self.boundary.numpy()
            # a k-d tree per body: ~5x faster than the [B, N] distance matrix's argmin (same indices)
            idx = np.stack([cKDTree(u_k).query(b)[1] for u_k in u]).reshape(*uv.shape[:-2], -1)
            self._nearest = (torch.from_numpy(idx.astype(np.int64)), tuple(uv.shape))
        nearest = self._nearest[0]  # [(K,) B]
        cover = (self.boundary - uv.gather(-2, nearest[..., None].expand(*nearest.shape, 2))).norm(dim=-1)
        return outside, cover
