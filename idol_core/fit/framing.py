"""IDOL's input framing (IDOL-FACTS.md, "Inference"): crop to the alpha box, centre it in a
square of side max(w, h) / 0.85, resize to 896 x 896, centre-crop to 640 wide x 896 high,
composite on white.

Besides the image, `frame_person` returns the 2-D affine map from photo pixels to crop
pixels, so a camera fitted on the photo can be expressed for the crop (`crop_intrinsics`).
Pixel coordinates follow docs/CONVENTIONS.md: pixel (0, 0) covers [0, 1]^2.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DetectionError

FILL: float = 0.85  # the person's box fills this fraction of the square
SQUARE: int = 896
CROP_W, CROP_H = 640, 896


@dataclass
class Framing:
    image: np.ndarray  # [896, 640, 3] float32 RGB in [0, 1], person on white
    alpha: np.ndarray  # [896, 640] float32 matte in the crop
    affine: np.ndarray  # [2, 3] photo pixel (x, y, 1) -> crop pixel (x, y)
    box: tuple[float, float, float, float]  # alpha box in the photo (x0, y0, x1, y1), pixel edges

    @property
    def affine3(self) -> np.ndarray:
        """[3, 3] homogeneous version of `affine`."""
        return np.vstack([self.affine, [0.0, 0.0, 1.0]])


def alpha_box(alpha: np.ndarray, threshold: float = 0.5) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) pixel-edge box of alpha [H, W] > threshold."""
    ys, xs = np.nonzero(np.asarray(alpha) > threshold)
    if xs.size == 0:
        raise DetectionError("the person mask is empty: nothing to frame")
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)


def framing_affine(box: tuple[float, float, float, float], fill: float = FILL, square: int = SQUARE,
                   out_w: int = CROP_W, out_h: int = CROP_H) -> np.ndarray:
    """[2, 3] affine photo px -> crop px for IDOL's framing of `box`."""
    x0, y0, x1, y1 = box
    side = max(x1 - x0, y1 - y0) / fill
    k = square / side
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    tx = -(cx - side / 2.0) * k - (square - out_w) / 2.0
    ty = -(cy - side / 2.0) * k - (square - out_h) / 2.0
    return np.array([[k, 0.0, tx], [0.0, k, ty]])


def warp_image(img: np.ndarray, affine: np.ndarray, out_w: int, out_h: int, border: float = 0.0) -> np.ndarray:
    """Resample [H, W, C] or [H, W] float32 with a photo->output affine (our pixel convention),
    area-filtering first when shrinking. Outside the photo -> `border`."""
    import cv2

    a = np.asarray(affine, dtype=np.float64)
    src = np.ascontiguousarray(img, dtype=np.float32)
    k = float(np.sqrt(abs(np.linalg.det(a[:, :2]))))
    if k < 0.7:  # pre-shrink with an area filter so the bilinear warp does not alias
        f = max(k * 1.4, 1e-3)
        h, w = src.shape[:2]
        nw, nh = max(1, int(round(w * f))), max(1, int(round(h * f)))
        src = cv2.resize(src, (nw, nh), interpolation=cv2.INTER_AREA)
        pre = np.array([[nw / w, 0.0, 0.0], [0.0, nh / h, 0.0], [0.0, 0.0, 1.0]])
        a = (np.vstack([a, [0, 0, 1]]) @ np.linalg.inv(pre))[:2]
    # cv2 puts pixel centres at integers: x_cv = x_ours - 0.5 on both sides.
    m = a.copy()
    m[:, 2] = a[:, :2] @ np.array([0.5, 0.5]) + a[:, 2] - 0.5
    return cv2.warpAffine(src, m, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=(border,) * (src.shape[2] if src.ndim == 3 else 1))


def frame_person(rgb: np.ndarray, alpha: np.ndarray, fill: float = FILL) -> Framing:
    """rgb [H, W, 3] in [0, 1], alpha [H, W] in [0, 1] -> IDOL's 640x896 reference image on white."""
    assert rgb.ndim == 3 and rgb.shape[2] == 3 and alpha.shape == rgb.shape[:2], "rgb [H,W,3], alpha [H,W]"
    box = alpha_box(alpha)
    aff = framing_affine(box, fill)
    rgb_c = warp_image(rgb, aff, CROP_W, CROP_H, border=1.0)
    a_c = np.clip(warp_image(alpha, aff, CROP_W, CROP_H, border=0.0), 0.0, 1.0)
    out = rgb_c * a_c[..., None] + (1.0 - a_c[..., None])
    return Framing(image=np.clip(out, 0.0, 1.0).astype(np.float32), alpha=a_c.astype(np.float32), affine=aff, box=box)


def crop_intrinsics(k: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """Photo intrinsics K [3, 3] -> intrinsics of the same camera for the crop (K' = A K)."""
    a3 = np.vstack([np.asarray(affine, dtype=np.float64), [0.0, 0.0, 1.0]])
    return a3 @ np.asarray(k, dtype=np.float64)


def apply_affine(points: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """[..., 2] pixel points -> [..., 2] through a [2, 3] affine."""
    p = np.asarray(points, dtype=np.float64)
    return p @ np.asarray(affine)[:, :2].T + np.asarray(affine)[:, 2]
