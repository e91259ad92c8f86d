"""Pictures of an avatar: front / side / back Gaussian renders framed on the body, and a
sheet that puts them next to the input photo."""
from __future__ import annotations

import math

import numpy as np
import torch

from ..render import Camera, GaussianSet, render

VIEWS = {"front": 0.0, "left": 90.0, "back": 180.0, "right": 270.0}


def orbit_camera(center: np.ndarray, height: float, azimuth_deg: float, width: int, height_px: int,
                 fov_deg: float = 30.0) -> Camera:
    """Camera on a horizontal circle around `center` (SMPL-X world, y up) framing a body of
    `height` metres; azimuth 0 = in front of the body (+z), 90 = on its left (+x)."""
    a = math.radians(azimuth_deg)
    f = 0.5 * height_px / math.tan(math.radians(fov_deg) / 2)
    dist = 1.15 * (0.5 * height) / math.tan(math.radians(fov_deg) / 2)
    eye = center + dist * np.array([math.sin(a), 0.0, math.cos(a)])
    return Camera.look_at(eye.tolist(), center.tolist(), width, height_px, fx=f)


def framing(points: np.ndarray, margin: float = 0.4) -> tuple[np.ndarray, float]:
    """Centre [3] and framed height (m) for orbit_camera, from joints or points [..., 3] (a whole
    clip's joints frame the whole clip); margin adds room above the head / below the feet."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lo, hi = p.min(0), p.max(0)
    return (lo + hi) / 2, float(max(hi[1] - lo[1] + margin, hi[0] - lo[0], hi[2] - lo[2], 1.0))


def render_views(g: GaussianSet, views=("front", "left", "back"), size: tuple[int, int] = (320, 448)) -> list[np.ndarray]:
    """Renders [H, W, 3] float images of `g` from named orbit views around its bounding box."""
    with torch.no_grad():
        m = g.means.detach().double().numpy()
        lo, hi = m.min(0), m.max(0)
        center, height = (lo + hi) / 2, float(max(hi[1] - lo[1], 0.5 * (hi[0] - lo[0]), 0.3))
        cams = [orbit_camera(center, height, VIEWS[v], size[0], size[1]) for v in views]
        out = render(g, cams)
    return [im.clamp(0, 1).numpy() for im in out.image]


def fit_height(img: np.ndarray, h: int) -> np.ndarray:
    """Nearest-neighbour resize to height h (keeps aspect); [H, W, 3] float."""
    ys = (np.arange(h) * img.shape[0] / h).astype(int)
    w = max(1, round(img.shape[1] * h / img.shape[0]))
    xs = (np.arange(w) * img.shape[1] / w).astype(int)
    return img[ys][:, xs]


def sheet(images: list[np.ndarray], gap: int = 6) -> np.ndarray:
    """Side-by-side sheet on white; all images scaled to the tallest height."""
    h = max(im.shape[0] for im in images)
    tiles = [fit_height(im[..., :3], h) for im in images]
    w = sum(t.shape[1] for t in tiles) + gap * (len(tiles) - 1)
    out = np.ones((h, w, 3), dtype=np.float32)
    x = 0
    for t in tiles:
        out[:, x:x + t.shape[1]] = t
        x += t.shape[1] + gap
    return out
