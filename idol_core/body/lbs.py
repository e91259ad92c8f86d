"""Linear blend skinning as stateless functions over explicit tensors.

Unlike smplx.lbs, these return the per-joint transforms: the Gaussians, the skinning of
arbitrary points and the retargeting all need them. Rest joint frames are identity
(SMPL-X convention), so a joint's world rotation equals the composed local rotations.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import Tensor


@dataclass
class LBSOutput:
    vertices: Tensor  # [B, V, 3] posed vertices
    joints: Tensor  # [B, J, 3] posed joint positions
    transforms: Tensor  # [B, J, 4, 4] skinning transforms: rest-space point -> posed point
    joint_frames: Tensor  # [B, J, 4, 4] posed joint frames (world rotation, joint position)


def transform_chain(rot_mats: Tensor, rest_joints: Tensor, parents: Sequence[int]) -> tuple[Tensor, Tensor]:
    """Forward kinematics.

    rot_mats: [B, J, 3, 3] local joint rotations; rest_joints: [B, J, 3]; parents[j] < j.
    Returns (joint_frames [B, J, 4, 4], transforms [B, J, 4, 4]) where
    transforms[j] = joint_frames[j] @ translate(-rest_joints[j]).
    """
    b, j = rot_mats.shape[:2]
    assert rot_mats.shape == (b, j, 3, 3) and rest_joints.shape == (b, j, 3) and len(parents) == j
    parent_idx = torch.as_tensor([max(p, 0) for p in parents], device=rest_joints.device)
    is_child = torch.as_tensor([p >= 0 for p in parents], device=rest_joints.device)
    rel = torch.where(is_child[None, :, None], rest_joints - rest_joints[:, parent_idx], rest_joints)
    local = torch.zeros(b, j, 4, 4, dtype=rot_mats.dtype, device=rot_mats.device)
    local[..., :3, :3] = rot_mats
    local[..., :3, 3] = rel
    local[..., 3, 3] = 1.0
    frames = [local[:, 0]]
    for i in range(1, j):
        frames.append(frames[parents[i]] @ local[:, i])
    joint_frames = torch.stack(frames, dim=1)
    # Skinning transform: subtract the rotated rest joint from the frame's translation.
    rotated_rest = (joint_frames[..., :3, :3] @ rest_joints[..., None])[..., 0]
    transforms = joint_frames.clone()
    transforms[..., :3, 3] = joint_frames[..., :3, 3] - rotated_rest
    return joint_frames, transforms


def blend_transforms(weights: Tensor, transforms: Tensor) -> Tensor:
    """weights [N, J] or [B, N, J]; transforms [B, J, 4, 4] -> per-point [B, N, 4, 4]."""
    b, j = transforms.shape[:2]
    assert weights.shape[-1] == j
    flat = transforms.reshape(b, j, 16)
    if weights.dim() == 2:
        blended = torch.einsum("nj,bjk->bnk", weights.to(flat.dtype), flat)
    else:
        blended = torch.einsum("bnj,bjk->bnk", weights.to(flat.dtype), flat)
    return blended.reshape(b, -1, 4, 4)


def apply_transforms(points: Tensor, per_point: Tensor) -> Tensor:
    """points [B, N, 3], per_point [B, N, 4, 4] -> [B, N, 3]."""
    return (per_point[..., :3, :3] @ points[..., None])[..., 0] + per_point[..., :3, 3]


def skin_points(points: Tensor, weights: Tensor, transforms: Tensor) -> tuple[Tensor, Tensor]:
    """Forward LBS of rest-space points [B, N, 3] with weights [N, J] or [B, N, J].
    Returns (posed points [B, N, 3], blended transforms [B, N, 4, 4])."""
    blended = blend_transforms(weights, transforms)
    return apply_transforms(points, blended), blended


def pose_feature(rot_mats: Tensor) -> Tensor:
    """[B, J, 3, 3] -> [B, 9 * (J - 1)]: (R - I) of every non-root joint, the pose-corrective input."""
    eye = torch.eye(3, dtype=rot_mats.dtype, device=rot_mats.device)
    return (rot_mats[:, 1:] - eye).reshape(rot_mats.shape[0], -1)


def lbs(
    v_rest: Tensor,
    rest_joints: Tensor,
    rot_mats: Tensor,
    parents: Sequence[int],
    weights: Tensor,
) -> LBSOutput:
    """Skin rest-pose vertices v_rest [B, V, 3] (shape and pose correctives already added)
    with rest joints [B, J, 3], local rotations [B, J, 3, 3] and weights [V, J]."""
    joint_frames, transforms = transform_chain(rot_mats, rest_joints, parents)
    vertices, _ = skin_points(v_rest, weights, transforms)
    return LBSOutput(vertices=vertices, joints=joint_frames[..., :3, 3], transforms=transforms, joint_frames=joint_frames)
