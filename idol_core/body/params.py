"""One typed container for a body's parameters (`BodyParams`: full pose [55, 3], betas, transl,
expression, clothing offsets), the one `full_pose_from_params` (named SMPL-X pose groups ->
[55, 3]), posing a body with them (`body_vertices`), and the protocol a fit of a photo meets
(`BodyFit`: the photo fit, fit/api.FitResult, and a dataset's known fit, train/records.KnownFit).

IDOL's per-image JSON keys (root_pose, lhand_pose, trans, expr, ...) live only in
`BodyParams.to_idol_json` / `BodyParams.from_idol_json` (the file format: fit/api.py)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Protocol

import numpy as np
import torch

from . import joints as J
from .model import BodyModel, BodyModelData


def full_pose_from_params(params: Mapping[str, Any]) -> np.ndarray:
    """[55, 3] float64 axis-angle full pose from the named SMPL-X pose groups (global_orient,
    body_pose, jaw_pose, leye_pose, reye_pose, left_hand_pose, right_hand_pose); missing groups zero."""
    pose = np.zeros((J.NUM_JOINTS, 3))
    for g in J.POSE_GROUPS:
        if g.name in params:
            pose[list(g.joints)] = np.asarray(params[g.name], np.float64).reshape(g.num_joints, 3)
    return pose


@dataclass(frozen=True)
class BodyParams:
    full_pose: np.ndarray  # [55, 3] axis-angle, absolute (the hand mean is NOT added on top)
    betas: np.ndarray  # [S]
    transl: np.ndarray  # [3] world translation
    expression: np.ndarray  # [E] (IDOL JSON: 10)
    clothing: np.ndarray | None = None  # [V] clothing / hair offsets (m) along the vertex normals, >= 0

    def __post_init__(self) -> None:
        f = lambda a: np.asarray(a, np.float64)  # noqa: E731
        object.__setattr__(self, "full_pose", f(self.full_pose).reshape(J.NUM_JOINTS, 3))
        object.__setattr__(self, "betas", f(self.betas).reshape(-1))
        object.__setattr__(self, "transl", f(self.transl).reshape(3))
        object.__setattr__(self, "expression", f(self.expression).reshape(-1))
        if self.clothing is not None:
            object.__setattr__(self, "clothing", f(self.clothing).reshape(-1))

    def pose_tensor(self, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """[1, 55, 3] full pose for BodyModel / AvatarDeformer (add_hands_mean=False)."""
        return torch.as_tensor(self.full_pose, dtype=dtype)[None]

    def transl_tensor(self, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """[1, 3]"""
        return torch.as_tensor(self.transl, dtype=dtype)[None]

    def betas_tensor(self, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """[1, S]"""
        return torch.as_tensor(self.betas, dtype=dtype)[None]

    def group(self, name: str) -> np.ndarray:
        """One SMPL-X pose group, flat [3 * joints] (e.g. "body_pose" -> [63])."""
        return self.full_pose[list(J.POSE_GROUP[name].joints)].reshape(-1)

    def to_idol_json(self) -> dict[str, np.ndarray]:
        """IDOL's per-image JSON parameter keys: root_pose [3], body_pose [63], jaw_pose,
        leye_pose, reye_pose [3], lhand_pose, rhand_pose [45], expr, trans [3], betas [S]
        (in that order; the clothing layer has its own JSON object, fit/api.fit_to_json)."""
        out = {key: self.group(g).copy() for key, g in J.IDOL_JSON_POSE_KEYS.items()}
        out.update(expr=self.expression.copy(), trans=self.transl.copy(), betas=self.betas.copy())
        return out

    @classmethod
    def from_idol_json(cls, d: Mapping[str, Any]) -> "BodyParams":
        """The inverse of to_idol_json, from a (validated, fit/api.load_fit_json) fit JSON; reads
        clothing.vertex_offsets when there is one. Missing pose groups / expression are zero."""
        pose = full_pose_from_params({g: d[k] for k, g in J.IDOL_JSON_POSE_KEYS.items() if k in d})
        cl = d.get("clothing")
        return cls(full_pose=pose, betas=d["betas"], transl=d.get("trans", np.zeros(3)),
                   expression=d.get("expr", np.zeros(10)),
                   clothing=None if cl is None else cl["vertex_offsets"])


def posed_body(body: BodyModelData | BodyModel, params: BodyParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Posed vertices [V, 3], joints [J, 3] and the joints' world rotations [J, 3, 3] (float64)."""
    model = body if isinstance(body, BodyModel) else BodyModel(body)
    with torch.no_grad():
        out = model(betas=params.betas_tensor(), full_pose=params.pose_tensor(), transl=params.transl_tensor())
    return (out.vertices[0].numpy().astype(np.float64), out.joints[0].numpy().astype(np.float64),
            out.joint_frames[0, :, :3, :3].numpy().astype(np.float64))


def body_vertices(body: BodyModelData | BodyModel, params: BodyParams) -> tuple[np.ndarray, np.ndarray]:
    """Posed vertices [V, 3] and joints [J, 3] (world, float64) for body parameters."""
    verts, joints, _ = posed_body(body, params)
    return verts, joints


class BodyFit(Protocol):
    """What the avatar rules (avatar/photo.py, avatar/refine.py) read from a fit of one photo."""

    params: BodyParams
    mask: np.ndarray  # [H, W] person mask of the photo, in [0, 1]

    @property
    def intrinsics(self) -> np.ndarray:  # [3, 3] K of the photo
        ...

    @property
    def world_to_camera(self) -> np.ndarray:  # [4, 4] OpenCV world -> camera
        ...

    @property
    def crop(self) -> Any:  # .image [H, W, 3], .alpha [H, W], .affine [2, 3] photo -> crop (fit/framing.Framing)
        ...
