"""Linear blend skinning as stateless functions over explicit tensors.

Unlike smplx.lbs, these return the per-joint transforms: the Gaussians, the skinning of
arbitrary points and the retargeting all need them. Rest joint frames are identity
(SMPL-X convention), so a joint's world rotation equals the composed local rotations.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import torch
from torch import Tensor


@dataclass
class LBSOutput:
    vertices: Tensor  # [B, V, 3] posed vertices
    joints: Tensor  # [B, J, 3] posed joint positions
    transforms: Tensor  # [B, J, 4, 4] skinning transforms: rest-space point -> posed point
    joint_frames: Tensor  # [B, J, 4, 4] posed joint frames (world rotation, joint position)


@lru_cache(maxsize=8)
def _levels(parents: tuple[int, ...]) -> tuple[list[list[int]], list[list[int]], list[int]]:
    """Joints grouped by tree depth, each joint's parent index within the previous level, and
    the permutation from the concatenated levels back to joint order."""
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    levels = [[j for j in range(len(parents)) if depth[j] == d] for d in range(max(depth) + 1)]
    parent_pos = [[]] + [[levels[d - 1].index(parents[j]) for j in levels[d]] for d in range(1, len(levels))]
    order = [j for lv in levels for j in lv]
    inverse = [0] * len(order)
    for pos, j in enumerate(order):
        inverse[j] = pos
    return levels, parent_pos, inverse


def transform_chain(rot_mats: Tensor, rest_joints: Tensor, parents: Sequence[int]) -> tuple[Tensor, Tensor]:
    """Forward kinematics, one batched step per tree level (11 for SMPL-X, not 55).

    rot_mats: [B, J, 3, 3] local joint rotations; rest_joints: [B, J, 3]; parents[j] < j.
    Returns (joint_frames [B, J, 4, 4], transforms [B, J, 4, 4]) where
    transforms[j] = joint_frames[j] @ translate(-rest_joints[j]).
    """
    b, j = rot_mats.shape[:2]
    assert rot_mats.shape == (b, j, 3, 3) and rest_joints.shape == (b, j, 3) and len(parents) == j
    levels, parent_pos, inverse = _levels(tuple(int(p) for p in parents))
    parent_idx = torch.as_tensor([max(p, 0) for p in parents], device=rest_joints.device)
    is_child = torch.as_tensor([p >= 0 for p in parents], device=rest_joints.device)
    rel = torch.where(is_child[None, :, None], rest_joints - rest_joints[:, parent_idx], rest_joints)
    local = torch.cat([torch.cat([rot_mats, rel[..., None]], -1),
                       rot_mats.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(b, j, 1, 4)], -2)  # [B, J, 4, 4]
    frames = [local[:, levels[0]]]
    for d in range(1, len(levels)):
        frames.append(frames[-1][:, parent_pos[d]] @ local[:, levels[d]])
    joint_frames = torch.cat(frames, 1)[:, inverse]
    # Skinning transform: subtract the rotated rest joint from the frame's translation.
    rotated_rest = (joint_frames[..., :3, :3] @ rest_joints[..., None])[..., 0]
    transforms = torch.cat([joint_frames[..., :3, :3], (joint_frames[..., :3, 3] - rotated_rest)[..., None]], -1)
    transforms = torch.cat([transforms, joint_frames[..., 3:, :]], -2)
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
