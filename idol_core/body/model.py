"""A body model as data (BodyModelData) plus a stateless-style torch module (BodyModel).

Both the user's SMPL-X files and the embedded free body load into BodyModelData, so all
downstream code (fitting, skinning, avatars, Blender) works with either.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
import torch
from torch import Tensor, nn

from ..rotations import axis_angle_to_matrix
from . import joints as J
from .lbs import LBSOutput, lbs, pose_feature


@dataclass
class BodyModelData:
    """Arrays that define a body model (numpy, float64/int64 as loaded). V vertices,
    F faces, S shape components, E expression components, J = 55 joints."""

    name: str  # "free", "smplx_neutral", "smplx_male", ...
    v_template: np.ndarray  # [V, 3] rest T-pose vertices
    faces: np.ndarray  # [F, 3] int
    shapedirs: np.ndarray  # [V, 3, S]
    j_regressor: np.ndarray  # [J, V]
    lbs_weights: np.ndarray  # [V, J]
    uv: np.ndarray  # [T, 2] UV coordinates (v up, [0, 1])
    faces_uv: np.ndarray  # [F, 3] int into uv
    exprdirs: np.ndarray | None = None  # [V, 3, E]
    posedirs: np.ndarray | None = None  # [V, 3, 9 * (J - 1)] pose correctives
    hands_mean: np.ndarray | None = None  # [90] mean hand pose (left 45, right 45), axis-angle
    shape_std: np.ndarray | None = None  # [S] natural range of each shape coefficient (1 = unit)
    meta: dict = field(default_factory=dict)  # provenance, licence, units

    def __post_init__(self) -> None:
        v = self.v_template.shape[0]
        checks = {
            "v_template": self.v_template.shape == (v, 3),
            "faces": self.faces.ndim == 2 and self.faces.shape[1] == 3 and self.faces.max() < v,
            "shapedirs": self.shapedirs.ndim == 3 and self.shapedirs.shape[:2] == (v, 3),
            "j_regressor": self.j_regressor.shape == (J.NUM_JOINTS, v),
            "lbs_weights": self.lbs_weights.shape == (v, J.NUM_JOINTS),
            "uv": self.uv.ndim == 2 and self.uv.shape[1] == 2,
            "faces_uv": self.faces_uv.shape == self.faces.shape,
            "exprdirs": self.exprdirs is None or self.exprdirs.shape[:2] == (v, 3),
            "posedirs": self.posedirs is None or self.posedirs.shape == (v, 3, 9 * (J.NUM_JOINTS - 1)),
            "hands_mean": self.hands_mean is None or self.hands_mean.shape == (J.HAND_POSE_SIZE,),
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"body model '{self.name}': malformed arrays: {', '.join(bad)}")

    @property
    def num_vertices(self) -> int:
        return self.v_template.shape[0]

    @property
    def num_betas(self) -> int:
        return self.shapedirs.shape[2]

    @property
    def num_expression(self) -> int:
        return 0 if self.exprdirs is None else self.exprdirs.shape[2]

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)}


@dataclass
class BodyOutput(LBSOutput):
    rest_vertices: Tensor = None  # [B, V, 3] shaped (+ expression) rest vertices, before pose correctives
    rest_joints: Tensor = None  # [B, J, 3]


class BodyModel(nn.Module):
    """Torch body model. forward() takes explicit parameters and returns vertices, joints and
    the per-joint transforms. Differentiable; dtype follows .to()."""

    def __init__(self, data: BodyModelData, dtype: torch.dtype = torch.float32):
        super().__init__()
        self.data = data
        self.name = data.name
        self.parents = J.PARENTS
        as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype)  # noqa: E731
        self.register_buffer("v_template", as_t(data.v_template))
        self.register_buffer("shapedirs", as_t(data.shapedirs))
        self.register_buffer("exprdirs", as_t(data.exprdirs if data.exprdirs is not None else np.zeros((data.num_vertices, 3, 0))))
        self.register_buffer("j_regressor", as_t(data.j_regressor))
        self.register_buffer("lbs_weights", as_t(data.lbs_weights))
        posedirs = None if data.posedirs is None else as_t(data.posedirs.reshape(data.num_vertices * 3, -1).T.copy())
        self.register_buffer("posedirs", posedirs)  # [P, V*3] or None
        hands = np.zeros(J.HAND_POSE_SIZE) if data.hands_mean is None else data.hands_mean
        self.register_buffer("hands_mean", as_t(hands))
        self.register_buffer("faces", torch.as_tensor(data.faces.astype(np.int64)))

    @property
    def num_betas(self) -> int:
        return self.shapedirs.shape[2]

    @property
    def num_expression(self) -> int:
        return self.exprdirs.shape[2]

    def _pad(self, x: Tensor | None, n: int, batch: int) -> Tensor:
        ref = self.v_template
        if x is None:
            return ref.new_zeros(batch, n)
        x = x.to(ref.dtype)
        if x.shape[-1] < n:
            x = torch.cat([x, x.new_zeros(*x.shape[:-1], n - x.shape[-1])], -1)
        elif x.shape[-1] > n:
            x = x[..., :n]
        return x.expand(batch, n) if x.shape[0] == 1 else x

    def rest_shape(self, betas: Tensor | None = None, expression: Tensor | None = None, batch: int = 1) -> tuple[Tensor, Tensor]:
        """Shaped rest vertices [B, V, 3] and rest joints [B, J, 3]. Extra betas beyond the model's
        are ignored; missing ones are zero."""
        b = batch if betas is None else max(batch, betas.shape[0])
        betas = self._pad(betas, self.num_betas, b)
        v = self.v_template + torch.einsum("bs,vcs->bvc", betas, self.shapedirs)
        if self.num_expression:
            v = v + torch.einsum("be,vce->bvc", self._pad(expression, self.num_expression, b), self.exprdirs)
        joints = torch.einsum("jv,bvc->bjc", self.j_regressor, v)
        return v, joints

    def pose_offsets(self, rot_mats: Tensor) -> Tensor:
        """Pose-corrective vertex offsets [B, V, 3] for local rotations [B, J, 3, 3] (zero if none)."""
        if self.posedirs is None:
            return rot_mats.new_zeros(rot_mats.shape[0], self.v_template.shape[0], 3)
        return (pose_feature(rot_mats) @ self.posedirs).reshape(rot_mats.shape[0], -1, 3)

    def forward(
        self,
        betas: Tensor | None = None,  # [B, <=S]
        full_pose: Tensor | None = None,  # [B, J, 3] axis-angle, SMPL-X joint order
        transl: Tensor | None = None,  # [B, 3]
        expression: Tensor | None = None,  # [B, <=E]
        add_hands_mean: bool = False,
    ) -> BodyOutput:
        batch = max(t.shape[0] for t in (betas, full_pose, transl, expression) if t is not None) if any(
            t is not None for t in (betas, full_pose, transl, expression)
        ) else 1
        rest_v, rest_j = self.rest_shape(betas, expression, batch)
        if full_pose is None:
            full_pose = rest_v.new_zeros(batch, J.NUM_JOINTS, 3)
        assert full_pose.shape[-2:] == (J.NUM_JOINTS, 3), f"full_pose must be [B, {J.NUM_JOINTS}, 3]"
        full_pose = full_pose.to(rest_v.dtype).expand(batch, -1, -1)
        if add_hands_mean:
            full_pose = full_pose + hands_mean_pose(self.hands_mean)
        rot = axis_angle_to_matrix(full_pose)
        out = lbs(rest_v + self.pose_offsets(rot), rest_j, rot, self.parents, self.lbs_weights)
        if transl is not None:
            t = transl.to(rest_v.dtype).reshape(-1, 1, 3)
            out.vertices = out.vertices + t
            out.joints = out.joints + t
            out.transforms = _translate(out.transforms, t)
            out.joint_frames = _translate(out.joint_frames, t)
        return BodyOutput(**vars(out), rest_vertices=rest_v, rest_joints=rest_j)


def _translate(m: Tensor, t: Tensor) -> Tensor:
    m = m.clone()
    m[..., :3, 3] = m[..., :3, 3] + t
    return m


def hands_mean_pose(hands_mean: Tensor) -> Tensor:
    """[90] hand mean -> [J, 3] full-pose offset (zero outside the hands)."""
    full = hands_mean.new_zeros(J.NUM_JOINTS, 3)
    full[list(J.HAND_JOINTS)] = hands_mean.reshape(-1, 3)
    return full


def full_pose_from_groups(batch: int = 1, dtype: torch.dtype = torch.float32, **groups: Tensor) -> Tensor:
    """Assemble a [B, J, 3] full pose from named SMPL-X groups (global_orient, body_pose,
    jaw_pose, leye_pose, reye_pose, left_hand_pose, right_hand_pose); missing groups are zero."""
    unknown = set(groups) - set(J.POSE_GROUP)
    if unknown:
        raise KeyError(f"unknown pose groups: {sorted(unknown)}")
    for v in groups.values():
        if v is not None:
            batch = max(batch, v.reshape(-1, v.shape[-1] if v.dim() > 1 else v.numel()).shape[0])
    pose = torch.zeros(batch, J.NUM_JOINTS, 3, dtype=dtype)
    for name, value in groups.items():
        if value is None:
            continue
        g = J.POSE_GROUP[name]
        pose[:, g.joints] = torch.as_tensor(value, dtype=dtype).reshape(-1, g.num_joints, 3).expand(batch, -1, -1)
    return pose
