"""Computed skinning weights for points near the body (IDOL Sec. 4.1, after Fast-SNARF):
a low-resolution weight volume over the canonical template, looked up trilinearly, plus
barycentric template weights for the hands and the face.

Volume: 55 x 16 x 64 x 64 (z, y, x; z at quarter resolution) over the template's bounding
box grown by 1.2; each voxel holds inverse-distance weights from its 10 nearest template
vertices, distances clamped to [3e-5, 0.1] (IDOL-FACTS.md)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

from .body import joints as J
from .body.model import BodyModelData
from .body.sampling import SurfaceSamples


@dataclass
class WeightVolume:
    weights: Tensor  # [J, Z, Y, X] float32, voxel-centre samples
    bbox_min: Tensor  # [3] (x, y, z)
    bbox_max: Tensor  # [3]

    def query(self, points: Tensor) -> Tensor:
        """points [N, 3] canonical positions -> weights [N, J] (trilinear, clamped at the border,
        renormalised to sum 1)."""
        assert points.dim() == 2 and points.shape[1] == 3
        # grid_sample wants (x, y, z) in [-1, 1] for a [1, C, D=z, H=y, W=x] volume.
        g = (points.to(self.weights) - self.bbox_min) / (self.bbox_max - self.bbox_min) * 2 - 1
        out = torch.nn.functional.grid_sample(
            self.weights[None], g.reshape(1, -1, 1, 1, 3), mode="bilinear", padding_mode="border", align_corners=True
        )  # [1, J, N, 1, 1]
        w = out[0, :, :, 0, 0].T.clamp_min(0)
        return w / w.sum(1, keepdim=True).clamp_min(1e-12)


def build_weight_volume(
    vertices: np.ndarray,  # [V, 3] canonical template
    lbs_weights: np.ndarray,  # [V, J]
    resolution: tuple[int, int, int] = (16, 64, 64),  # (z, y, x)
    k: int = 10,
    dist_clamp: tuple[float, float] = (3e-5, 0.1),
    bbox_scale: float = 1.2,
) -> WeightVolume:
    lo, hi = vertices.min(0), vertices.max(0)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * bbox_scale
    bmin, bmax = centre - half, centre + half
    nz, ny, nx = resolution
    zs, ys, xs = (np.linspace(bmin[a], bmax[a], n) for a, n in ((2, nz), (1, ny), (0, nx)))
    zz, yy, xx = np.meshgrid(zs, ys, xs, indexing="ij")
    grid = np.stack([xx, yy, zz], -1).reshape(-1, 3)
    dist, idx = cKDTree(vertices).query(grid, k=k)
    inv = 1.0 / np.clip(dist, *dist_clamp)  # [G, k]
    w = np.einsum("gk,gkj->gj", inv, lbs_weights[idx]) / inv.sum(1, keepdims=True)
    vol = w.T.reshape(lbs_weights.shape[1], nz, ny, nx)
    return WeightVolume(
        weights=torch.as_tensor(vol, dtype=torch.float32),
        bbox_min=torch.as_tensor(bmin, dtype=torch.float32),
        bbox_max=torch.as_tensor(bmax, dtype=torch.float32),
    )


_VOLUMES: dict[tuple, WeightVolume] = {}


def weight_volume_for(body: BodyModelData) -> WeightVolume:
    """build_weight_volume of a body's template, computed once per body per process."""
    key = (body.name, body.v_template.shape, float(body.v_template.sum()), float(body.lbs_weights.sum()))
    if key not in _VOLUMES:
        _VOLUMES[key] = build_weight_volume(body.v_template, body.lbs_weights)
    return _VOLUMES[key]


def template_weight_faces(body: BodyModelData, threshold: float = 0.5) -> np.ndarray:
    """[F] bool: faces of the hands and the face/head, which take barycentric template weights.
    A face qualifies when its vertices' mean weight on hand, head, jaw and eye joints > threshold."""
    joints = [*J.HAND_JOINTS, *J.FACE_JOINTS, J.JOINT_INDEX["head"]]
    part = body.lbs_weights[:, joints].sum(1)
    return part[body.faces].mean(1) > threshold


def compute_skinning_weights(
    body: BodyModelData,
    samples: SurfaceSamples,
    canonical_points: Tensor,  # [N, 3] sample positions in the canonical pose (offsets included)
    volume: WeightVolume | None = None,
    template_faces: np.ndarray | None = None,
) -> Tensor:
    """Per-point weights [N, J]: volume lookup at the canonical position, except points hosted
    by hand/face faces, which get their host face's barycentric template weights."""
    assert canonical_points.shape == (len(samples), 3)
    if volume is None:
        volume = weight_volume_for(body)
    if template_faces is None:
        template_faces = template_weight_faces(body)
    w = volume.query(canonical_points)
    use_template = torch.as_tensor(template_faces[samples.face])
    if use_template.any():
        bary_w = torch.as_tensor(samples.interpolate(body.lbs_weights, body.faces), dtype=w.dtype)
        w = torch.where(use_template[:, None], bary_w, w)
    return w
