"""Which way is up: the camera's pitch and roll from the fitted body.

One photo cannot tell a camera looking down at an upright person from a level camera and a
person leaning back: the image is the same. The fit (smplify.py) solves in the level camera's
frame, so a photo taken from above gives a body that leans back. This step puts gravity back
with two priors: people stand with their legs and torso near vertical (sigma UPRIGHT_SIGMA_DEG),
and cameras are held near level (sigma TILT_SIGMA_DEG). The best compromise turns the world by
the fraction k_up / (k_up + k_tilt) of the body's tilt (about an axis in the horizontal plane:
pitch and roll, never yaw). The image does not change: the body and the camera turn together.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .. import quat as Q
from ..body import joints as J
from ..body.model import BodyModelData
from ..body.params import BodyParams, body_vertices

UPRIGHT_SIGMA_DEG = 8.0  # legs + torso of a standing / walking person about the vertical
UPRIGHT_SIGMA_UPPER_DEG = 14.0  # the torso alone (upper-body photos): people lean more
TILT_SIGMA_DEG = 15.0  # hand-held and tripod cameras about level
MAX_TILT_DEG = 45.0
_IX = J.JOINT_INDEX


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def body_up(joints: np.ndarray, upper_body_only: bool = False) -> np.ndarray:
    """[3] the body's up direction from posed joints [J, 3]: the mean of the torso's (pelvis ->
    neck) and, for whole bodies, the legs' (mid-ankle -> mid-hip) unit directions. (The legs
    alone, measured on benchmarks/fit_camera_bench.py: root 7.9 vs 9.0 deg but MPJPE 70 vs 63 mm,
    camera pitch 3.9 vs 3.5 deg: the mean is kept.)"""
    torso = _unit(joints[_IX["neck"]] - joints[_IX["pelvis"]])
    if upper_body_only:
        return torso
    hips = 0.5 * (joints[_IX["left_hip"]] + joints[_IX["right_hip"]])
    ankles = 0.5 * (joints[_IX["left_ankle"]] + joints[_IX["right_ankle"]])
    return _unit(torso + _unit(hips - ankles))


def gravity_rotation(up: np.ndarray, upper_body_only: bool = False) -> np.ndarray:
    """[3, 3] R_g taking the fitting (level-camera) world to the gravity world, where the body's
    `up` has moved towards +y by the priors' compromise."""
    y = np.array([0.0, 1.0, 0.0])
    tilt = math.acos(float(np.clip(np.dot(_unit(up), y), -1.0, 1.0)))
    axis = np.cross(up, y)
    if tilt < 1e-6 or np.linalg.norm(axis) < 1e-9:
        return np.eye(3)
    k_up = 1.0 / (UPRIGHT_SIGMA_UPPER_DEG if upper_body_only else UPRIGHT_SIGMA_DEG) ** 2
    k_tilt = 1.0 / TILT_SIGMA_DEG ** 2
    angle = min(tilt * k_up / (k_up + k_tilt), math.radians(MAX_TILT_DEG))
    return Q.to_matrix(Q.from_axis_angle(_unit(axis) * angle))


def rotate_world(body: BodyModelData, params: BodyParams, r_g: np.ndarray) -> BodyParams:
    """The same posed body expressed in the world turned by r_g (about the origin): root
    orientation r_g @ R_root, translation such that every vertex v -> r_g @ v."""
    _, joints0 = body_vertices(body, replace(params, full_pose=np.zeros_like(params.full_pose),
                                             transl=np.zeros(3)))
    j0 = joints0[0]  # the pelvis of the shaped rest body: the root rotates about it
    pose = params.full_pose.copy()
    pose[0] = Q.to_axis_angle(Q.mul(Q.from_matrix(r_g), Q.from_axis_angle(pose[0])))
    transl = r_g @ (j0 + np.asarray(params.transl)) - j0
    return replace(params, full_pose=pose, transl=transl)


def tilt_angles_deg(camera_r: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) in degrees of a world -> camera rotation relative to the level fitting
    camera diag(1, -1, -1): pitch > 0 looks down, roll > 0 turns the image clockwise."""
    level = np.diag([1.0, -1.0, -1.0])
    rel = camera_r @ level.T  # the camera's own rotation from level, in camera axes
    pitch = math.degrees(math.atan2(-rel[1, 2], rel[2, 2]))
    roll = math.degrees(math.atan2(rel[1, 0], rel[0, 0]))
    return pitch, roll
