"""Edit an avatar's appearance through its UV colour map: bake the Gaussians' colours into a
UV image (paint it anywhere), then sample an edited image back onto the Gaussians.

Images here are top-down ([0] = the top row, v = 1), as image files are. Each Gaussian maps
to the texel its UV falls in (nearest texel), so painting a texel recolours exactly the
Gaussians inside it."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from ..errors import IdolError
from .avatar import Avatar


def texel_index(uv: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """UV [N, 2] (v up) -> (row from the top, column) of the texel each UV falls in."""
    uv = np.asarray(uv, dtype=np.float64)
    col = np.clip(np.floor(uv[:, 0] * width).astype(np.int64), 0, width - 1)
    row = np.clip(np.floor((1.0 - uv[:, 1]) * height).astype(np.int64), 0, height - 1)
    return row, col


def bake_uv_colors(uv: np.ndarray, colors: np.ndarray, size: int) -> np.ndarray:
    """[size, size, 3]: the mean colour of the Gaussians in each texel; empty texels take their
    nearest filled texel (so UV islands bleed past their seams)."""
    row, col = texel_index(uv, size, size)
    flat = row * size + col
    count = np.bincount(flat, minlength=size * size)
    sums = np.stack([np.bincount(flat, weights=np.asarray(colors)[:, c], minlength=size * size) for c in range(3)], -1)
    img = (sums / np.maximum(count, 1)[:, None]).reshape(size, size, 3)
    empty = (count == 0).reshape(size, size)
    if empty.all():
        raise IdolError("no Gaussian has a UV coordinate inside the map")
    if empty.any():
        iy, ix = distance_transform_edt(empty, return_distances=False, return_indices=True)
        img = img[iy, ix]
    return img.astype(np.float32)


def sample_uv_colors(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """image [H, W, C] (top-down) -> [N, C], the texel each UV falls in."""
    row, col = texel_index(uv, image.shape[1], image.shape[0])
    return np.asarray(image)[row, col]


def bake_uv_color_map(avatar: Avatar, size: int = 1024) -> np.ndarray:
    return bake_uv_colors(avatar.uv, avatar.colors, size)


def apply_uv_color_map(avatar: Avatar, image: np.ndarray) -> Avatar:
    """A copy of the avatar whose Gaussians take the colour of `image` [H, W, 3] (sRGB)."""
    colors = sample_uv_colors(np.asarray(image, dtype=np.float64)[..., :3], avatar.uv)
    return Avatar(**{**vars(avatar), "colors": np.clip(colors, 0, 1)})
