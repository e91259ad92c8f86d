"""Assemble an Avatar from per-Gaussian attributes on the body's UV-sampled surface points
(IDOL-FACTS "Post-processing"): position = template point + offset (hand offsets clamped),
scale = (radius + 1) * sqrt(mean squared distance to the 3 nearest neighbours),
rotation = initial (surface-frame) rotation * Rodrigues(predicted rotation), opacity 1,
skinning weights computed at the canonical position (idol_core.skinning)."""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..body import joints as J
from ..body.model import BodyModel, BodyModelData
from ..body.sampling import SurfaceSamples
from ..rotations import axis_angle_to_quat, matrix_to_quat, quat_multiply
from ..skinning import WeightVolume, compute_skinning_weights, weight_volume_for
from .avatar import Avatar, sparse_weights

HAND_OFFSET_CLAMP = 0.02  # metres, as the official code


def knn_scale(points: np.ndarray, k: int = 3) -> np.ndarray:
    """[N, 3] -> [N] sqrt(mean squared distance to the k nearest other points)."""
    d, _ = cKDTree(points).query(points, k=k + 1)
    return np.sqrt(np.mean(d[:, 1:] ** 2, axis=1))


def surface_frames(body: BodyModelData, samples: SurfaceSamples) -> np.ndarray:
    """[N, 4] wxyz rotation whose columns are (first edge, normal x edge, face normal) of each host face."""
    tri = body.v_template[body.faces[samples.face]]
    e = tri[:, 1] - tri[:, 0]
    n = np.cross(e, tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
    m = np.stack([e, np.cross(n, e), n], axis=2)
    return matrix_to_quat(torch.as_tensor(m)).numpy()


def hand_points(body: BodyModelData, samples: SurfaceSamples) -> np.ndarray:
    w = samples.interpolate(body.lbs_weights, body.faces)
    return w[:, list(J.HAND_JOINTS)].sum(1) + w[:, [J.JOINT_INDEX["left_wrist"], J.JOINT_INDEX["right_wrist"]]].sum(1) > 0.5


def build_avatar(
    body: BodyModelData,
    samples: SurfaceSamples,
    colors: np.ndarray,  # [N, 3] RGB in [0, 1]
    betas: np.ndarray,  # [S]
    offsets: np.ndarray | None = None,  # [N, 3] canonical offsets (metres)
    radius: np.ndarray | None = None,  # [N, 3] in [-1, 1]; 0 = the knn distance
    rotation_aa: np.ndarray | None = None,  # [N, 3] axis-angle on top of the surface frame
    opacities: np.ndarray | None = None,
    volume: WeightVolume | None = None,
    weights: np.ndarray | None = None,  # [N, J] skinning weights at the canonical positions, if already computed
    meta: dict | None = None,
) -> Avatar:
    n = len(samples)
    template = samples.points(body.v_template, body.faces)
    offsets = np.zeros((n, 3)) if offsets is None else np.asarray(offsets, dtype=np.float64).copy()
    hands = hand_points(body, samples)
    offsets[hands] = np.clip(offsets[hands], -HAND_OFFSET_CLAMP, HAND_OFFSET_CLAMP)
    means = template + offsets
    radius = np.zeros((n, 3)) if radius is None else np.asarray(radius, dtype=np.float64)
    # Scales are measured on the person's shaped canonical body (where they will be rendered).
    model = BodyModel(body, dtype=torch.float64)
    rest_v, _ = model.rest_shape(torch.as_tensor(np.asarray(betas, dtype=np.float64))[None])
    shaped = means + (rest_v[0].numpy() - body.v_template)[body.faces[samples.face]].mean(1)
    scales = (radius + 1.0) * knn_scale(shaped)[:, None]
    quats = torch.as_tensor(surface_frames(body, samples))
    if rotation_aa is not None:
        quats = quat_multiply(quats, axis_angle_to_quat(torch.as_tensor(rotation_aa, dtype=torch.float64)))
    if weights is None:
        weights = compute_skinning_weights(body, samples, torch.as_tensor(means, dtype=torch.float32),
                                           volume or weight_volume_for(body)).numpy()
    idx, val = sparse_weights(weights)
    rest_j = np.asarray(body.j_regressor @ body.v_template)
    return Avatar(
        body_name=body.name, betas=np.asarray(betas, dtype=np.float64), means=means, quats=quats.numpy(),
        scales=scales, opacities=np.ones(n) if opacities is None else np.asarray(opacities, dtype=np.float64),
        colors=np.clip(np.asarray(colors, dtype=np.float64), 0, 1), face=samples.face, bary=samples.bary,
        uv=samples.uv, weight_idx=idx, weight_val=val, rest_joints=rest_j, radius=radius, meta=meta or {},
    )
