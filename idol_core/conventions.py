"""The one place for coordinate conventions and conversions between them.

- Body / world frame ("SMPL-X frame"): right-handed, metres, +y up, the body faces +z,
  +x is the body's left. Every idol_core tensor lives in this frame.
- Blender frame: right-handed, metres, +z up, a character faces -y (front view).
  SMPL-X -> Blender is a +90 degree rotation about x: (x, y, z) -> (x, -z, y).
- Cameras are OpenCV: world-to-camera 4x4 [R|t], camera looks along +z, +x right,
  +y down; intrinsics K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels, pixel
  centres at integer + 0.5 (pixel (0,0) covers [0,1]x[0,1]).
  A Blender camera looks along its local -z with +y up: cam_blender = cam_cv @ diag(1,-1,-1).
- Quaternions are (w, x, y, z), unit norm, active rotation.
- Rotations in pose vectors are axis-angle (Rodrigues vectors), radians.

Only this module converts between frames; see docs/CONVENTIONS.md.
"""
from __future__ import annotations

import numpy as np

# Rotation taking SMPL-X-frame vectors to Blender-frame vectors.
SMPLX_TO_BLENDER: np.ndarray = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
BLENDER_TO_SMPLX: np.ndarray = SMPLX_TO_BLENDER.T.copy()

# OpenCV camera axes -> Blender camera axes (x stays, y and z flip).
CV_TO_BLENDER_CAMERA: np.ndarray = np.diag([1.0, -1.0, -1.0])


def _homogeneous(r: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = r
    return m


def points_smplx_to_blender(p: np.ndarray) -> np.ndarray:
    """[..., 3] SMPL-X-frame points or directions -> Blender frame."""
    return np.asarray(p) @ SMPLX_TO_BLENDER.T


def points_blender_to_smplx(p: np.ndarray) -> np.ndarray:
    """[..., 3] Blender-frame points or directions -> SMPL-X frame."""
    return np.asarray(p) @ BLENDER_TO_SMPLX.T


def matrix_smplx_to_blender(m: np.ndarray) -> np.ndarray:
    """[..., 4, 4] (or [..., 3, 3]) transform acting in the SMPL-X frame -> the same
    transform acting in the Blender frame (conjugation C M C^T)."""
    m = np.asarray(m)
    c = SMPLX_TO_BLENDER if m.shape[-1] == 3 else _homogeneous(SMPLX_TO_BLENDER)
    return c @ m @ c.T


def matrix_blender_to_smplx(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m)
    c = BLENDER_TO_SMPLX if m.shape[-1] == 3 else _homogeneous(BLENDER_TO_SMPLX)
    return c @ m @ c.T


def quat_smplx_to_blender(q_wxyz: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz rotation in the SMPL-X frame -> the same rotation in the Blender frame.
    A proper rotation C maps the vector part by C and keeps w."""
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., :1], q[..., 1:] @ SMPLX_TO_BLENDER.T], axis=-1)


def quat_blender_to_smplx(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., :1], q[..., 1:] @ BLENDER_TO_SMPLX.T], axis=-1)


def opencv_to_blender_camera_world(world_to_camera: np.ndarray) -> np.ndarray:
    """OpenCV world-to-camera [4,4] (SMPL-X world) -> Blender camera matrix_world [4,4]
    (camera-to-world in the Blender world, Blender camera axes)."""
    cam_to_world_cv = np.linalg.inv(np.asarray(world_to_camera, dtype=float))
    return _homogeneous(SMPLX_TO_BLENDER) @ cam_to_world_cv @ _homogeneous(CV_TO_BLENDER_CAMERA)


def blender_camera_world_to_opencv(matrix_world: np.ndarray) -> np.ndarray:
    """Inverse of opencv_to_blender_camera_world: Blender matrix_world -> OpenCV world-to-camera
    in the SMPL-X world. Scale in matrix_world is removed."""
    m = np.asarray(matrix_world, dtype=float).copy()
    m[:3, :3] /= np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
    cam_to_world_cv = _homogeneous(BLENDER_TO_SMPLX) @ m @ _homogeneous(CV_TO_BLENDER_CAMERA)
    return np.linalg.inv(cam_to_world_cv)


def blender_intrinsics(k: np.ndarray, width: int, height: int) -> dict[str, float]:
    """OpenCV K -> Blender camera settings (sensor fit horizontal, sensor width 36 mm):
    lens (mm), shift_x, shift_y. Blender needs fx == fy (square pixels) for an exact match."""
    fx, cx, cy = float(k[0, 0]), float(k[0, 2]), float(k[1, 2])
    sensor = 36.0
    ref = max(width, height)  # Blender's AUTO sensor fit uses the larger dimension
    return {
        "sensor_width": sensor,
        "lens": fx * sensor / ref,
        "shift_x": (width / 2.0 - cx) / ref,
        "shift_y": (cy - height / 2.0) / ref,
    }
