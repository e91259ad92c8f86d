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
from ..body.model import BodyModel, BodyModelData, hands_mean_pose
from ..io.ply import PlyGaussians
from ..render.types import GaussianSet
from ..rotations import axis_angle_to_matrix, matrix_to_quat, quat_multiply
from .avatar import Avatar


@dataclass
class PosedGaussians:
    """An avatar in B poses: per-pose positions and orientations, one shared appearance, and the
    posed skeleton (which GaussianSet has no room for). `frame(i)` / `arrays(i)` give pose i as
    the renderer's GaussianSet / the numpy PlyGaussians (.ply files): the one place each
    conversion is written."""

    means: Tensor  # [B, N, 3]
    quats: Tensor  # [B, N, 4] wxyz
    scales: Tensor  # [N, 3]
    opacities: Tensor  # [N]
    colors: Tensor  # [N, 3]
    joints: Tensor  # [B, J, 3] posed joints
    transforms: Tensor  # [B, J, 4, 4] skinning transforms

    def frame(self, i: int = 0) -> GaussianSet:
        """Pose i as the renderer's GaussianSet (the tensors themselves, gradients kept)."""
        return GaussianSet(means=self.means[i], quats=self.quats[i], scales=self.scales, opacities=self.opacities,
                           colors=self.colors)

    def arrays(self, i: int = 0, appearance: Avatar | None = None) -> PlyGaussians:
        """Pose i as numpy PlyGaussians (what write_ply takes). appearance: take scales / opacities /
        colours from this avatar's own (float64) arrays instead of the deformer's float32 copies."""
        n = lambda t: t.detach().cpu().numpy()  # noqa: E731
        a = appearance
        return PlyGaussians(means=n(self.means[i]), quats=n(self.quats[i]),
                            scales=n(self.scales) if a is None else a.scales,
                            opacities=n(self.opacities) if a is None else a.opacities,
                            colors=n(self.colors) if a is None else a.colors)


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


@dataclass(frozen=True)
class ShapedRest:
    """An avatar's shaped canonical T-pose (zero pose, its own betas), SMPL-X frame, float64."""

    means: np.ndarray  # [N, 3]
    joints: np.ndarray  # [J, 3]


def shaped_rest(avatar: Avatar, body: BodyModelData | None = None) -> ShapedRest:
    """Zero-pose positions and joints with the avatar's shape (AvatarDeformer at zero pose, float64;
    the Blender scene's rest pose). body: the avatar's BodyModelData, needed when the avatar has a
    non-zero shape (the free body is loaded when not given)."""
    if not np.any(np.asarray(avatar.betas)):
        return ShapedRest(np.asarray(avatar.means, dtype=np.float64), np.asarray(avatar.rest_joints, dtype=np.float64))
    if body is None:
        if avatar.body_name != "free":
            raise ValueError(f"avatar '{avatar.body_name}' has a shape: pass its body model (BodyModelData)")
        from ..body import load_body

        body = load_body("free")
    deformer = AvatarDeformer(avatar, BodyModel(body, torch.float64), torch.float64)
    with torch.no_grad():
        out = deformer(torch.zeros(1, J.NUM_JOINTS, 3, dtype=torch.float64))
    return ShapedRest(out.means[0].numpy(), out.joints[0].numpy())


# ---- the same rule in numpy, on top-K weights (the add-on's read-back of a posed scene) ----------

def sparse_blend_quats(rotations: np.ndarray, weight_idx: np.ndarray, weight_val: np.ndarray,
                       quats: np.ndarray) -> np.ndarray:
    """AvatarDeformer's orientation rule, numpy: per Gaussian rot(sum_k w_k R_{j_k}) * q (Shepperd's
    extraction of the blended matrix, idol_core.quat.from_matrix), unit wxyz.
    rotations [J, 3, 3] per-joint rotations; weight_idx / weight_val [N, K]; quats [N, 4] -> [N, 4].
    The blend runs in float32 (8 gathers of 55 matrices), the product in float64."""
    from .. import quat as Q

    rot = rotations.astype(np.float32)
    val = weight_val.astype(np.float32)
    lin = np.zeros((len(weight_idx), 3, 3), dtype=np.float32)
    for k in range(weight_idx.shape[1]):
        lin += val[:, k, None, None] * rot[weight_idx[:, k]]
    q = Q.mul(Q.from_matrix(lin).astype(np.float64), quats)
    return q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)


def sparse_skin_points(points: np.ndarray, transforms: np.ndarray, weight_idx: np.ndarray,
                       weight_val: np.ndarray) -> np.ndarray:
    """Linear blend skinning, numpy, top-K weights: sum_k w_k (A_{j_k} p).
    points [N, 3]; transforms [J, 4, 4]; weight_idx / weight_val [N, K] -> [N, 3] float64."""
    out = np.zeros((len(points), 3))
    for k in range(weight_idx.shape[1]):
        tk = transforms[weight_idx[:, k]]
        out += weight_val[:, k, None] * (np.einsum("nab,nb->na", tk[:, :3, :3], points) + tk[:, :3, 3])
    return out
