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

from . import quat as Q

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



def opencv_intrinsics_from_blender(lens: float, sensor_width: float, sensor_height: float, sensor_fit: str,
                                   shift_x: float, shift_y: float, width: int, height: int,
                                   pixel_aspect_x: float = 1.0, pixel_aspect_y: float = 1.0) -> np.ndarray:
    """A Blender perspective camera -> OpenCV K [3, 3] for a `width` x `height` pixel render
    (the resolution after Blender's percentage). Inverse of blender_intrinsics, and general:
    sensor_fit 'AUTO' (sensor_width spans the larger side), 'HORIZONTAL' (sensor_width spans
    the width) or 'VERTICAL' (sensor_height spans the height); shifts in units of the fitted
    side; non-square pixels (pixel_aspect_x/y) give fx != fy. Follows Blender's
    BKE_camera_params_compute_viewplane (pixel (0, 0) covers [0, 1] x [0, 1], as here)."""
    fit = sensor_fit.upper()
    if fit not in ("AUTO", "HORIZONTAL", "VERTICAL"):
        raise ValueError(f"sensor_fit must be AUTO, HORIZONTAL or VERTICAL, got {sensor_fit!r}")
    if lens <= 0 or width <= 0 or height <= 0 or pixel_aspect_x <= 0 or pixel_aspect_y <= 0:
        raise ValueError("lens, size and pixel aspect must be positive")
    sensor = sensor_height if fit == "VERTICAL" else sensor_width
    if fit == "AUTO":
        fit = "HORIZONTAL" if pixel_aspect_x * width >= pixel_aspect_y * height else "VERTICAL"
    ycor = pixel_aspect_y / pixel_aspect_x
    viewfac = float(width) if fit == "HORIZONTAL" else ycor * float(height)
    fx = lens * viewfac / sensor  # pixels per unit of x / z
    fy = fx / ycor
    cx = width / 2.0 - shift_x * viewfac
    cy = height / 2.0 + shift_y * viewfac / ycor  # OpenCV y points down, Blender's shift_y up
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

# --- Orientations and armature bones (the Blender scene of an avatar) -----------------------

# SMPLX_TO_BLENDER as a wxyz quaternion (+90 degrees about x).
_Q_SMPLX_TO_BLENDER: np.ndarray = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])


def orientation_quat_smplx_to_blender(q_wxyz: np.ndarray) -> np.ndarray:
    """[..., 4] wxyz ORIENTATION of an object (e.g. a Gaussian: its local axes -> SMPL-X world)
    -> its orientation in the Blender world (local axes -> Blender world): q_C * q.

    Not the same as quat_smplx_to_blender, which converts a rotation ACTING on world vectors
    (C R C^T). A Gaussian's covariance R S^2 R^T becomes (C R) S^2 (C R)^T in Blender."""
    return Q.mul(np.broadcast_to(_Q_SMPLX_TO_BLENDER, np.shape(q_wxyz)), q_wxyz)


def orientation_quat_blender_to_smplx(q_wxyz: np.ndarray) -> np.ndarray:
    """Inverse of orientation_quat_smplx_to_blender."""
    inv = _Q_SMPLX_TO_BLENDER * np.array([1.0, -1.0, -1.0, -1.0])
    return Q.mul(np.broadcast_to(inv, np.shape(q_wxyz)), q_wxyz)


def _bone_frame_in_smplx(bone_rest: np.ndarray) -> np.ndarray:
    """Q = C^T B: a bone's armature-space rest rotation B [..., 3, 3] (Blender axes; column 1 is
    the bone direction) expressed in SMPL-X axes."""
    return BLENDER_TO_SMPLX @ np.asarray(bone_rest, dtype=float)


def bone_basis_from_smplx(local_rot: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """SMPL-X local joint rotation [..., 3, 3] -> the pose bone's basis rotation [..., 3, 3].

    Setting: an armature (object transform = identity) in the Blender world whose bone j has
    its head at the Blender-frame rest joint j and armature-space rest rotation `bone_rest`
    [..., 3, 3] (Bone.matrix_local's 3x3), bones parented as the SMPL-X tree, rotation and
    scale inherited. SMPL-X rest joint frames are the identity, so with Q = C^T bone_rest the
    bone's pose basis that reproduces SMPL-X forward kinematics (hence the same skinning
    transforms, converted to Blender) is Q^T R Q. Bones whose rest rotation is exactly
    SMPLX_TO_BLENDER (Q = I, all bones pointing up) take R itself."""
    q = _bone_frame_in_smplx(bone_rest)
    return np.swapaxes(q, -1, -2) @ np.asarray(local_rot, dtype=float) @ q


def bone_basis_to_smplx(basis_rot: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """Inverse of bone_basis_from_smplx: pose bone basis rotation -> SMPL-X local rotation."""
    q = _bone_frame_in_smplx(bone_rest)
    return q @ np.asarray(basis_rot, dtype=float) @ np.swapaxes(q, -1, -2)


def bone_location_from_smplx(transl: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """SMPL-X root translation [..., 3] (world, metres) -> the root pose bone's location
    [..., 3] (bone-local axes, as PoseBone.location): Q^T t. Setting as bone_basis_from_smplx."""
    q = _bone_frame_in_smplx(bone_rest)
    return (np.swapaxes(q, -1, -2) @ np.asarray(transl, dtype=float)[..., None])[..., 0]


def bone_location_to_smplx(location: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """Inverse of bone_location_from_smplx."""
    q = _bone_frame_in_smplx(bone_rest)
    return (q @ np.asarray(location, dtype=float)[..., None])[..., 0]
