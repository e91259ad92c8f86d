"""Posing an Avatar: the paper's deformation chain (Sec. 4.1, IDOL-FACTS "Skinning").

canonical point (T-pose, zero shape)
  + shape offset and pose-corrective offset of its host face (mean of the face's 3 vertices)
  -> forward LBS with the shaped body's joint transforms (+ translation)
Gaussian rotations follow the blended joint rotation: R' = rot(sum_j w_j B_j) * R.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..body import joints as J
from ..body.lbs import skin_points, transform_chain
from ..body.model import BodyModel, hands_mean_pose
from ..rotations import axis_angle_to_matrix, matrix_to_quat, quat_multiply
from .avatar import Avatar


@dataclass
class PosedGaussians:
    means: Tensor  # [B, N, 3]
    quats: Tensor  # [B, N, 4] wxyz
    scales: Tensor  # [N, 3]
    opacities: Tensor  # [N]
    colors: Tensor  # [N, 3]
    joints: Tensor  # [B, J, 3] posed joints
    transforms: Tensor  # [B, J, 4, 4] skinning transforms


class AvatarDeformer(torch.nn.Module):
    """Holds an avatar's tensors once; forward() poses it for a batch of poses."""

    def __init__(self, avatar: Avatar, body: BodyModel, dtype: torch.dtype = torch.float32):
        super().__init__()
        if body.name != avatar.body_name:
            raise ValueError(f"avatar was made for body '{avatar.body_name}', got body model '{body.name}'")
        self.body = body.to(dtype)
        t = lambda a, d=dtype: torch.as_tensor(np.asarray(a), dtype=d)  # noqa: E731
        self.register_buffer("means", t(avatar.means))
        self.register_buffer("quats", t(avatar.quats))
        self.register_buffer("scales", t(avatar.scales))
        self.register_buffer("opacities", t(avatar.opacities))
        self.register_buffer("colors", t(avatar.colors))
        self.register_buffer("weights", t(avatar.dense_weights()))
        nf = len(body.data.faces)
        if avatar.num_gaussians and (avatar.face.min() < 0 or avatar.face.max() >= nf):
            from .avatar import AvatarFileError

            raise AvatarFileError(f"avatar face indices reach {int(avatar.face.max())}, the {body.name} body has {nf} faces")
        self.register_buffer("host_vertices", t(body.data.faces[avatar.face], torch.long))  # [N, 3]
        self.register_buffer("betas", t(avatar.betas)[None])

    def point_offsets(self, vertex_offsets: Tensor) -> Tensor:
        """Per-vertex offsets [B, V, 3] -> per-Gaussian offsets [B, N, 3] (mean over the host face)."""
        return vertex_offsets[:, self.host_vertices].mean(2)

    def forward(
        self,
        full_pose: Tensor,  # [B, J, 3] axis-angle
        transl: Tensor | None = None,  # [B, 3]
        betas: Tensor | None = None,  # [1|B, S]; default: the avatar's own shape
        expression: Tensor | None = None,
        add_hands_mean: bool = False,
    ) -> PosedGaussians:
        b = full_pose.shape[0]
        assert full_pose.shape[1:] == (J.NUM_JOINTS, 3)
        betas = self.betas if betas is None else betas
        rest_v, rest_j = self.body.rest_shape(betas, expression, batch=b)
        pose = full_pose.to(self.means.dtype)
        if add_hands_mean:
            pose = pose + hands_mean_pose(self.body.hands_mean)
        rot = axis_angle_to_matrix(pose)
        offsets = (rest_v - self.body.v_template) + self.body.pose_offsets(rot)
        points = self.means[None] + self.point_offsets(offsets)
        joint_frames, transforms = transform_chain(rot, rest_j, self.body.parents)
        if transl is not None:
            transforms = transforms.clone()
            transforms[..., :3, 3] += transl.to(transforms.dtype)[:, None]
            joint_frames = joint_frames.clone()
            joint_frames[..., :3, 3] += transl.to(transforms.dtype)[:, None]
        posed, blended = skin_points(points, self.weights, transforms)
        # Blended matrices are near-rotations; Shepperd's extraction + normalisation takes their rotation.
        q = quat_multiply(matrix_to_quat(blended[..., :3, :3]), self.quats[None].expand(b, -1, -1))
        return PosedGaussians(
            means=posed, quats=q / q.norm(dim=-1, keepdim=True), scales=self.scales, opacities=self.opacities,
            colors=self.colors, joints=joint_frames[..., :3, 3], transforms=transforms,
        )
