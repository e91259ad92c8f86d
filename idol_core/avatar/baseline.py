"""The honest baseline "model" (`--model baseline`): Gaussians on the fitted template,
coloured by projecting the photo onto the points it sees.

Rule, stated: a point is visible when it faces the camera (cos > 0.15), lies within 3 cm
of the nearest surface along its pixel's ray (a point-splat z-buffer of the posed body)
and projects inside the person mask; it takes the photo colour there (bilinear). Every
other point copies the colour of the nearest visible point in the canonical (x, y) plane
on the same body part (the front is mirrored onto the back), or the nearest visible
point in 3-D when its part is not visible at all."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..body import joints as J

FACING_COS = 0.15
DEPTH_TOLERANCE = 0.03  # metres

# Body parts for the fill rule: each joint's part is its top-level limb / trunk group.
_PART_ROOTS = ("left_hip", "right_hip", "left_collar", "right_collar", "neck")


def _part_of_joint() -> np.ndarray:
    part = np.zeros(J.NUM_JOINTS, dtype=np.int64)  # 0 = trunk
    for j, name in enumerate(J.JOINT_NAMES):
        k = j
        while k >= 0:
            if J.JOINT_NAMES[k] in _PART_ROOTS:
                part[j] = 1 + _PART_ROOTS.index(J.JOINT_NAMES[k])
                break
            k = J.PARENTS[k]
    return part


def bilinear(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x = np.clip(xy[:, 0] - 0.5, 0, w - 1)
    y = np.clip(xy[:, 1] - 0.5, 0, h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x1] * fx * (1 - fy)
            + img[y1, x0] * (1 - fx) * fy + img[y1, x1] * fx * fy)


@dataclass
class PhotoDepth:
    """N surface points seen from the photo camera: pixel positions, depths, facing cosines, and
    a z-buffer on a grid about as coarse as the projected point spacing (so it has no holes)."""
    xy: np.ndarray  # [N, 2] pixels
    z: np.ndarray  # [N] camera depth
    cos: np.ndarray  # [N] cosine between the normal and the direction to the camera
    inside: np.ndarray  # [N] bool: in front of the camera and inside the photo
    px: np.ndarray  # indices of the inside points
    cell: float  # z-buffer cell size (pixels)
    gx: int
    gy: int
    ci: np.ndarray  # [N] z-buffer cell of each point (0 outside)
    front: np.ndarray  # [N] bool: the nearest surface in its cell (within DEPTH_TOLERANCE)
    on_person: np.ndarray  # [N] bool: on the person mask

    @property
    def visible(self) -> np.ndarray:
        return (self.cos > FACING_COS) & self.front & self.on_person


def photo_depth(points: np.ndarray, normals: np.ndarray, k: np.ndarray, world_to_camera: np.ndarray,
                mask: np.ndarray) -> PhotoDepth:
    """points/normals [N, 3] (world, posed as in the photo) -> PhotoDepth."""
    cam = points @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
    z = cam[:, 2]
    xy = (cam[:, :2] / np.maximum(z[:, None], 1e-6)) * np.diag(k)[:2] + k[:2, 2]
    n_cam = normals @ world_to_camera[:3, :3].T
    view = -cam / np.maximum(np.linalg.norm(cam, axis=1, keepdims=True), 1e-9)
    cos = (n_cam * view).sum(1)
    h, w = mask.shape
    inside = (z > 1e-3) & (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
    px = np.where(inside)[0]
    span = np.ptp(xy[px], axis=0).prod() if len(px) else 1.0
    cell = max(1.0, 1.5 * np.sqrt(span / max(len(px), 1)))
    gx, gy = int(np.ceil(w / cell)), int(np.ceil(h / cell))
    ci = np.zeros(len(points), dtype=np.int64)
    ci[px] = (xy[px, 1] // cell).astype(np.int64) * gx + (xy[px, 0] // cell).astype(np.int64)
    zbuf = np.full(gx * gy, np.inf)
    np.minimum.at(zbuf, ci[px], z[px])
    front = inside & (z <= zbuf[ci] + DEPTH_TOLERANCE)
    on_person = np.zeros(len(points), dtype=bool)
    on_person[px] = mask[np.clip(xy[px, 1].astype(int), 0, h - 1), np.clip(xy[px, 0].astype(int), 0, w - 1)] > 0.5
    return PhotoDepth(xy, z, cos, inside, px, cell, gx, gy, ci, front, on_person)


def visible_points(points: np.ndarray, normals: np.ndarray, k: np.ndarray, world_to_camera: np.ndarray,
                   mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """points/normals [N, 3] (world, posed as in the photo) -> (visible [N] bool, pixel xy [N, 2])."""
    d = photo_depth(points, normals, k, world_to_camera, mask)
    return d.visible, d.xy


def baseline_colors(canonical: np.ndarray, posed: np.ndarray, normals: np.ndarray, weights: np.ndarray,
                    photo: np.ndarray, mask: np.ndarray, k: np.ndarray, world_to_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colours [N, 3] and the visibility mask [N] for N surface points.
    canonical/posed/normals [N, 3]; weights [N, J]; photo [H, W, 3]; mask [H, W]."""
    vis, xy = visible_points(posed, normals, k, world_to_camera, mask)
    colors = np.full((len(posed), 3), 0.5)
    if not vis.any():
        return colors, vis
    colors[vis] = bilinear(photo, xy[vis])
    return fill_hidden(colors, vis, canonical, weights), vis


def fill_hidden(colors: np.ndarray, seen: np.ndarray, canonical: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The fill rule (module doc): colours [N, 3] where seen [N] (bool) is False copied from the
    nearest seen point of the same part in the canonical (x, y) plane (else in 3-D), clipped to
    [0, 1]. canonical [N, 3]; weights [N, J]."""
    colors = np.array(colors, np.float64)
    if not seen.any():
        return np.clip(colors, 0, 1)
    part = _part_of_joint()[weights.argmax(1)]
    hidden = ~seen
    for p in np.unique(part[hidden]):
        src = np.where(seen & (part == p))[0]
        dst = np.where(hidden & (part == p))[0]
        if len(src):
            _, nn = cKDTree(canonical[src, :2]).query(canonical[dst, :2])
        else:
            src = np.where(seen)[0]
            _, nn = cKDTree(canonical[src]).query(canonical[dst])
        colors[dst] = colors[src[nn]]
    return np.clip(colors, 0, 1)
