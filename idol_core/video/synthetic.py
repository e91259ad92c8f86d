"""Synthetic video clips with known motion, for the tests and benchmarks/video_motion_bench.py:
a mocap clip retargeted onto a body of random shape, placed in front of a static level camera
(the fitting camera: OpenCV at the origin, looking along world -z) and rendered shaded on grey
with fit/render.render_overlay (the fit previews' renderer)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import quat as Q
from ..body.model import BodyModelData
from ..body.params import BodyParams, body_vertices
from ..fit import render
from ..fit.camera import focal_from_mm
from ..fit.smplify import CAM_R
from ..motion.skeleton import fk
from ..motion.smplx_rig import rest_joints_of, smplx_skeleton


@dataclass
class SyntheticClip:
    frames: list[np.ndarray]  # [T] of [H, W, 3] uint8
    fps: float
    full_pose: np.ndarray  # [T, 55, 3] truth (camera world)
    transl: np.ndarray  # [T, 3]
    betas: np.ndarray  # [S]
    joints: np.ndarray  # [T, 55, 3] truth joints (camera world, +y up: the camera is level)
    k: np.ndarray  # [3, 3] intrinsics


def place_motion(full_pose: np.ndarray, transl: np.ndarray, rest: np.ndarray, yaw_deg: float, depth: float,
                 camera_height: float) -> tuple[np.ndarray, np.ndarray]:
    """A motion on the floor (y = 0) turned by yaw about +y and moved so its mean pelvis is
    `depth` metres in front of the camera at the origin, floor camera_height below it."""
    r = Q.from_axis(1, np.radians(yaw_deg))
    q = Q.from_axis_angle(full_pose)
    q[:, 0] = Q.mul(r[None], q[:, 0])
    pelvis = Q.rotate(r[None], transl + rest[0])
    centre = pelvis.mean(0)
    pelvis = pelvis + np.array([-centre[0], -camera_height, -depth - centre[2]])
    return Q.to_axis_angle(q), pelvis - rest[0]


def render_clip(body: BodyModelData, full_pose: np.ndarray, transl: np.ndarray, betas: np.ndarray, fps: float,
                size: tuple[int, int] = (320, 320), focal_mm: float = 35.0, progress=None) -> SyntheticClip:
    """Render T frames of the posed body (world as the fitting camera sees it)."""
    w, h = size
    k = render.intrinsics(focal_from_mm(focal_mm, w, h), (w / 2.0, h / 2.0))
    frames = []
    for t in range(full_pose.shape[0]):
        v, _ = body_vertices(body, BodyParams(full_pose=full_pose[t], betas=betas, transl=transl[t],
                                              expression=np.zeros(10)))
        img = render.render_overlay(np.full((h, w, 3), 0.5, np.float32), v @ CAM_R.T, body.faces, k, max_side=max(w, h),
                                    opacity=1.0)
        frames.append((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
        if progress:
            progress(t + 1, full_pose.shape[0])
    rest = rest_joints_of(body, betas)
    _, joints = fk(smplx_skeleton(rest), Q.from_axis_angle(full_pose), transl + rest[0])
    return SyntheticClip(frames, fps, full_pose, transl, betas, joints, k)
