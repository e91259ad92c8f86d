"""Small renderers for fitting: perspective projection (numpy and torch), exact mesh
silhouettes (cv2 polygon fill) and the preview overlay.

Cameras are OpenCV (docs/CONVENTIONS.md): camera-frame points [N, 3] with +z forward,
K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; pixel (0, 0) covers [0, 1]^2.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

SUBPIXEL_BITS = 4  # cv2 fixed-point precision for polygon filling


def intrinsics(focal: float | tuple[float, float], princpt: tuple[float, float]) -> np.ndarray:
    fx, fy = (focal, focal) if np.isscalar(focal) else focal
    return np.array([[fx, 0.0, princpt[0]], [0.0, fy, princpt[1]], [0.0, 0.0, 1.0]])


def project(points_cam: np.ndarray, k: np.ndarray) -> np.ndarray:
    """[..., 3] camera-frame points -> [..., 2] pixels (our convention)."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = np.maximum(p[..., 2:3], 1e-6)
    return (p[..., :2] / z) * np.array([k[0, 0], k[1, 1]]) + np.array([k[0, 2], k[1, 2]])


def project_t(points_cam: Tensor, fx: Tensor, fy: Tensor, cx: float, cy: float) -> Tensor:
    """Torch projection: [..., N, 3] -> [..., N, 2]."""
    z = points_cam[..., 2:3].clamp_min(1e-3)
    xy = points_cam[..., :2] / z
    return torch.stack([xy[..., 0] * fx + cx, xy[..., 1] * fy + cy], -1)


def rasterize_silhouette(uv: np.ndarray, faces: np.ndarray, width: int, height: int,
                         depth: np.ndarray | None = None) -> np.ndarray:
    """Exact silhouette: union of projected triangles. uv [V, 2] pixels, faces [F, 3];
    faces with a vertex behind the camera (depth <= 0) are skipped. -> bool [H, W]."""
    import cv2

    img = np.zeros((height, width), np.uint8)
    tri = np.asarray(uv, dtype=np.float64)[faces]  # [F, 3, 2]
    keep = np.isfinite(tri).all((1, 2))
    if depth is not None:
        keep &= (np.asarray(depth)[faces] > 1e-6).all(1)
    lo, hi = tri.min(1), tri.max(1)
    keep &= (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] <= width) & (lo[:, 1] <= height)
    # our pixel centres are at +0.5; cv2's at integers
    pts = np.round((tri[keep] - 0.5) * (1 << SUBPIXEL_BITS)).astype(np.int64)
    pts = np.clip(pts, -(1 << 28), 1 << 28).astype(np.int32)
    for p in pts:
        cv2.fillConvexPoly(img, p, 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return img.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def _lambert(verts_cam: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = verts_cam[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    light = np.array([0.3, -0.4, -1.0])
    light /= np.linalg.norm(light)
    return np.abs(n @ light)  # two-sided


def render_overlay(photo: np.ndarray, verts_cam: np.ndarray, faces: np.ndarray, k: np.ndarray,
                   detected: np.ndarray | None = None, fitted: np.ndarray | None = None,
                   max_side: int = 720, opacity: float = 0.7, colour=(0.55, 0.75, 1.0),
                   mask: np.ndarray | None = None, outline_cam: np.ndarray | None = None) -> np.ndarray:
    """Preview: the fitted body, shaded (painter's algorithm, white outline), over photo [H, W, 3];
    the person mask [H, W] as a yellow contour, detected keypoints [K, 3] (x, y, conf) as red
    dots, the fitted body's keypoints [K, 2] as green dots; outline_cam [V, 3] (camera frame,
    same faces, e.g. the body + clothing layer) adds that mesh's silhouette as a cyan contour.
    Returns float32 RGB [h, w, 3], downscaled so its long side is <= max_side."""
    import cv2

    h, w = photo.shape[:2]
    s = min(1.0, max_side / max(h, w))
    out_w, out_h = max(1, round(w * s)), max(1, round(h * s))
    img = cv2.resize(np.asarray(photo, np.float32), (out_w, out_h), interpolation=cv2.INTER_AREA)
    ks = k.copy()
    ks[:2] *= np.array([[out_w / w], [out_h / h]])
    uv = project(verts_cam, ks)
    front = (verts_cam[faces, 2] > 1e-3).all(1)
    fcs = faces[front]
    order = np.argsort(-verts_cam[fcs].mean(1)[:, 2])  # far to near
    shade = 0.35 + 0.65 * _lambert(verts_cam, fcs)
    layer = img.copy()
    cover = np.zeros((out_h, out_w), np.uint8)
    tri = np.round((uv[fcs] - 0.5) * (1 << SUBPIXEL_BITS)).clip(-(1 << 28), 1 << 28).astype(np.int32)
    col = np.asarray(colour, np.float32)
    for i in order:
        c = tuple(float(v) for v in col * shade[i])
        cv2.fillConvexPoly(layer, tri[i], c, lineType=cv2.LINE_AA, shift=SUBPIXEL_BITS)
        cv2.fillConvexPoly(cover, tri[i], 1, shift=SUBPIXEL_BITS)
    a = opacity * cover[..., None].astype(np.float32)
    img = img * (1 - a) + layer * a
    lw = max(1, round(max(out_w, out_h) / 500))
    if mask is not None:
        small = cv2.resize(np.asarray(mask, np.float32), (out_w, out_h), interpolation=cv2.INTER_AREA) > 0.5
        cs, _ = cv2.findContours(small.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, cs, -1, (1.0, 0.85, 0.1), lw, cv2.LINE_AA)
    if outline_cam is not None:
        clothed = rasterize_silhouette(project(outline_cam, ks), faces, out_w, out_h, outline_cam[:, 2])
        cs, _ = cv2.findContours(clothed.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, cs, -1, (0.1, 0.9, 1.0), lw, cv2.LINE_AA)
    cs, _ = cv2.findContours(cover, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, cs, -1, (1.0, 1.0, 1.0), lw, cv2.LINE_AA)
    r = max(2, round(max(out_w, out_h) / 220))
    if detected is not None:
        for x, y, c in np.asarray(detected):
            if c > 0.3:
                cv2.circle(img, (int(x * out_w / w), int(y * out_h / h)), r + 1, (1.0, 0.15, 0.1), -1, cv2.LINE_AA)
    if fitted is not None:
        for x, y in np.asarray(fitted)[:, :2]:
            if np.isfinite(x) and np.isfinite(y):
                cv2.circle(img, (int(x * out_w / w), int(y * out_h / h)), max(1, r - 1), (0.1, 0.95, 0.2), -1, cv2.LINE_AA)
    return np.clip(img, 0.0, 1.0).astype(np.float32)
