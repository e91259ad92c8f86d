"""Edit an avatar's appearance through its UV colour map: bake the Gaussians' colours into a
UV image (paint it anywhere), then sample an edited image back onto the Gaussians."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from .avatar import Avatar


def _pixels(uv: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """UV [N, 2] (v up) -> integer pixel (row, col) in a size x size image (row 0 = v 1)."""
    col = np.clip((uv[:, 0] * size).astype(np.int64), 0, size - 1)
    row = np.clip(((1.0 - uv[:, 1]) * size).astype(np.int64), 0, size - 1)
    return row, col


def bake_uv_color_map(avatar: Avatar, size: int = 1024) -> np.ndarray:
    """[size, size, 3] sRGB image: the mean colour of the Gaussians in each texel, every empty
    texel filled with its nearest filled texel (so UV islands bleed past their seams)."""
    row, col = _pixels(avatar.uv, size)
    flat = row * size + col
    acc = np.zeros((size * size, 3))
    np.add.at(acc, flat, avatar.colors)
    cnt = np.bincount(flat, minlength=size * size)
    filled = cnt > 0
    acc[filled] /= cnt[filled, None]
    _, (ri, ci) = distance_transform_edt(~filled.reshape(size, size), return_indices=True)
    img = acc.reshape(size, size, 3)[ri, ci]
    return img.astype(np.float32)


def apply_uv_color_map(avatar: Avatar, image: np.ndarray) -> Avatar:
    """A copy of the avatar whose Gaussians take the colour of `image` [H, W, 3] (sRGB, v up:
    row 0 = v 1) at their UV coordinate (bilinear)."""
    h, w = image.shape[:2]
    x = np.clip(avatar.uv[:, 0] * w - 0.5, 0, w - 1)
    y = np.clip((1.0 - avatar.uv[:, 1]) * h - 0.5, 0, h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    img = np.asarray(image, dtype=np.float64)[..., :3]
    colors = (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x1] * fx * (1 - fy)
              + img[y1, x0] * (1 - fx) * fy + img[y1, x1] * fx * fy)
    return Avatar(**{**vars(avatar), "colors": np.clip(colors, 0, 1)})
