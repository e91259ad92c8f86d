"""SMPL-X pose <-> the rig's pose bones.

A SMPL-X pose is full_pose [55, 3] (local axis-angle per joint, radians, SMPL-X order) plus
transl [3] (world translation, SMPL-X frame, metres). The conversion per bone is
idol_core.conventions.bone_basis_from_smplx with the bone's own rest rotation, so it holds
for any bone orientation/roll; the rig object itself is taken as the world (its transform,
if the user moves the rig, is applied on top, as Blender does).

Not representable in SMPL-X (and ignored by pose_bones_to_smplx): locations of non-root
bones and bone scales.
"""
from __future__ import annotations

import numpy as np
from mathutils import Matrix, Quaternion

from . import layout as L
from .rig import bone_rest_rotations, missing_bones


def _axis_angle_to_matrix(aa: np.ndarray) -> np.ndarray:
    """[J, 3] -> [J, 3, 3] (Rodrigues, exact at 0)."""
    out = np.empty((len(aa), 3, 3))
    for j, v in enumerate(np.asarray(aa, dtype=np.float64)):
        angle = float(np.linalg.norm(v))
        out[j] = np.eye(3) if angle < 1e-12 else np.array(Quaternion(v / angle, angle).to_matrix())
    return out


def _check_rig(rig) -> None:
    missing = missing_bones(rig)
    if missing:
        raise ValueError(f"{rig.name} is not an IDOL/SMPL-X rig: missing bones {', '.join(missing[:5])}"
                         + (" ..." if len(missing) > 5 else ""))


def smplx_pose_to_pose_bones(rig, full_pose: np.ndarray, transl: np.ndarray | None = None,
                             keyframe: int | None = None) -> None:
    """Pose the rig: full_pose [55, 3] axis-angle (SMPL-X local rotations), transl [3] (SMPL-X
    world translation) or None (zero). Sets rotation_quaternion of all 55 pose bones (kept sign-
    continuous with their previous value, for clean keyframes) and the root bone's location;
    other bones' locations and scales are reset. With keyframe=<frame> also inserts keys."""
    _check_rig(rig)
    J, C = L.joints(), L.conventions()
    full_pose = np.asarray(full_pose, dtype=np.float64).reshape(J.NUM_JOINTS, 3)
    rest = bone_rest_rotations(rig)
    basis = C.bone_basis_from_smplx(_axis_angle_to_matrix(full_pose), rest)
    root_loc = np.zeros(3) if transl is None else C.bone_location_from_smplx(np.asarray(transl, dtype=np.float64).reshape(3), rest[0])
    for j, name in enumerate(J.JOINT_NAMES):
        pb = rig.pose.bones[name]
        pb.rotation_mode = 'QUATERNION'
        q = Matrix(basis[j].tolist()).to_quaternion()
        q.make_compatible(pb.rotation_quaternion)
        pb.rotation_quaternion = q
        pb.location = root_loc.tolist() if j == 0 else (0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)
        if keyframe is not None:
            pb.keyframe_insert("rotation_quaternion", frame=keyframe, group=name)
            if j == 0:
                pb.keyframe_insert("location", frame=keyframe, group=name)


def pose_bones_to_smplx(rig) -> tuple[np.ndarray, np.ndarray]:
    """The rig's current pose (any rotation mode) -> (full_pose [55, 3] axis-angle, transl [3]),
    the inverse of smplx_pose_to_pose_bones."""
    _check_rig(rig)
    J, C = L.joints(), L.conventions()
    rest = bone_rest_rotations(rig)
    basis = np.empty((J.NUM_JOINTS, 3, 3))
    for j, name in enumerate(J.JOINT_NAMES):
        basis[j] = np.array(rig.pose.bones[name].matrix_basis.to_3x3().normalized())
    local = C.bone_basis_to_smplx(basis, rest)
    full_pose = np.empty((J.NUM_JOINTS, 3))
    for j in range(J.NUM_JOINTS):
        q = Matrix(local[j].tolist()).to_quaternion()
        if q.w < 0:
            q.negate()  # angle in [0, pi]
        axis, angle = q.to_axis_angle()
        full_pose[j] = np.array(axis) * angle
    loc = np.array(rig.pose.bones[J.JOINT_NAMES[0]].matrix_basis.to_translation())
    return full_pose, C.bone_location_to_smplx(loc, rest[0])
