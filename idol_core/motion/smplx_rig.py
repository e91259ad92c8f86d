"""The SMPL-X 55-joint armature as a motion Skeleton, and SMPL-X parameters <-> Animation.

Rest = T-pose with identity joint frames (docs/CONVENTIONS.md). Rest joint positions come
from the target body (BodyModelData: J_regressor @ shaped template); without one, an
approximate neutral SMPL-X T-pose (TEMPLATE_JOINTS, hand-made, ~1 cm) is used.
"""
from __future__ import annotations

import numpy as np

from ..body import joints as J
from ..conventions import quat_smplx_to_blender
from .. import quat as Q
from .errors import MotionError
from .skeleton import Animation, Skeleton


def _template() -> np.ndarray:
    """Approximate neutral SMPL-X rest joints [55, 3] (metres, y up, facing +z, +x = left)."""
    left = {
        "left_hip": (0.061, -0.446, -0.013), "left_knee": (0.110, -0.822, -0.006), "left_ankle": (0.075, -1.223, -0.045),
        "left_foot": (0.124, -1.283, 0.080), "left_collar": (0.044, 0.076, -0.010), "left_shoulder": (0.182, 0.100, -0.021),
        "left_elbow": (0.435, 0.091, -0.040), "left_wrist": (0.676, 0.091, -0.040),
    }
    centre = {
        "pelvis": (0.003, -0.351, 0.012), "spine1": (0.003, -0.236, -0.022), "spine2": (0.005, -0.103, 0.002),
        "spine3": (0.002, -0.052, 0.026), "neck": (-0.001, 0.155, -0.024), "head": (0.001, 0.236, -0.010),
        "jaw": (0.000, 0.210, 0.030), "left_eye_smplhf": (0.030, 0.300, 0.070), "right_eye_smplhf": (-0.030, 0.300, 0.070),
    }
    # Fingers relative to the left wrist: (base offset, per-segment step).
    fingers = {
        "index": ((0.090, -0.005, 0.025), (0.035, -0.002, 0.0)), "middle": ((0.095, -0.004, 0.005), (0.036, -0.002, 0.0)),
        "ring": ((0.088, -0.007, -0.015), (0.032, -0.002, -0.002)), "pinky": ((0.078, -0.011, -0.033), (0.024, -0.002, -0.003)),
        "thumb": ((0.025, -0.015, 0.030), (0.028, -0.006, 0.022)),
    }
    out = np.zeros((J.NUM_JOINTS, 3))
    for name, p in centre.items():
        out[J.JOINT_INDEX[name]] = p
    for name, p in left.items():
        out[J.JOINT_INDEX[name]] = p
        out[J.JOINT_INDEX[J.mirror_name(name)]] = (-p[0], p[1], p[2])
    wrist = np.array(left["left_wrist"])
    for f, (base, step) in fingers.items():
        for k in (1, 2, 3):
            p = wrist + np.array(base) + (k - 1) * np.array(step)
            out[J.JOINT_INDEX[f"left_{f}{k}"]] = p
            out[J.JOINT_INDEX[f"right_{f}{k}"]] = (-p[0], p[1], p[2])
    return out


TEMPLATE_JOINTS: np.ndarray = _template()


def rest_joints_of(body=None, betas: np.ndarray | None = None) -> np.ndarray:
    """Rest joint positions [55, 3] of a target body: a BodyModelData / BodyModel (shaped by
    betas), an explicit [55, 3] array, or None (the approximate template)."""
    if body is None:
        return TEMPLATE_JOINTS.copy()
    if isinstance(body, np.ndarray) or isinstance(body, (list, tuple)):
        joints = np.asarray(body, dtype=float)
    else:
        data = getattr(body, "data", body)  # BodyModel -> BodyModelData
        v = np.asarray(data.v_template, dtype=float)
        if betas is not None:
            b = np.asarray(betas, dtype=float).reshape(-1)[: data.shapedirs.shape[2]]
            v = v + np.einsum("s,vcs->vc", b, np.asarray(data.shapedirs[..., : b.shape[0]], dtype=float))
        joints = np.asarray(data.j_regressor, dtype=float) @ v
    if joints.shape != (J.NUM_JOINTS, 3) or not np.isfinite(joints).all():
        raise MotionError(f"target rest joints must be a finite [{J.NUM_JOINTS}, 3] array, got {joints.shape}")
    return joints


def smplx_skeleton(rest_joints: np.ndarray | None = None) -> Skeleton:
    """The 55-joint SMPL-X armature with identity rest frames."""
    rj = TEMPLATE_JOINTS if rest_joints is None else np.asarray(rest_joints, dtype=float)
    par = np.array(J.PARENTS)
    offsets = rj - np.where((par >= 0)[:, None], rj[np.maximum(par, 0)], 0.0)
    return Skeleton(list(J.JOINT_NAMES), par, offsets)


def is_smplx_skeleton(skel: Skeleton) -> bool:
    return tuple(skel.names) == J.JOINT_NAMES and tuple(skel.parents) == J.PARENTS and skel.has_identity_rest()


def full_pose_array(n: int, **groups: np.ndarray | None) -> np.ndarray:
    """Named SMPL-X groups (global_orient, body_pose, jaw_pose, leye_pose, reye_pose,
    left_hand_pose, right_hand_pose; each [T, 3k]) -> full pose [T, 55, 3]; missing = zero."""
    pose = np.zeros((n, J.NUM_JOINTS, 3))
    for name, value in groups.items():
        if value is None:
            continue
        g = J.POSE_GROUP[name]
        v = np.asarray(value, dtype=float)
        if v.size == g.size:
            v = np.broadcast_to(v.reshape(1, g.size), (n, g.size))
        if v.shape != (n, g.size):
            raise MotionError(f"{name} must be [{n}, {g.size}], got {list(v.shape)}")
        pose[:, g.joints] = v.reshape(n, g.num_joints, 3)
    return pose


def animation_from_smplx(full_pose: np.ndarray, transl: np.ndarray | None, fps: float,
                         rest_joints: np.ndarray | None = None, extras: dict | None = None, meta: dict | None = None) -> Animation:
    """SMPL-X parameters (full pose [T, 55, 3] axis-angle, transl [T, 3]) -> Animation on the
    SMPL-X skeleton. The root position is the posed pelvis, rest_pelvis + transl."""
    full_pose = np.asarray(full_pose, dtype=float)
    t = full_pose.shape[0]
    if full_pose.shape != (t, J.NUM_JOINTS, 3):
        raise MotionError(f"full pose must be [T, {J.NUM_JOINTS}, 3], got {list(full_pose.shape)}")
    skel = smplx_skeleton(rest_joints)
    transl = np.zeros((t, 3)) if transl is None else np.asarray(transl, dtype=float).reshape(t, 3)
    if not (np.isfinite(full_pose).all() and np.isfinite(transl).all()):
        raise MotionError(f"{(meta or {}).get('source', 'SMPL-X motion')}: NaN or infinite pose / translation values")
    rot = Q.from_axis_angle(full_pose)
    return Animation(skel, rot, skel.offsets[0] + transl, float(fps), None, dict(extras or {}), dict(meta or {}, rig="smplx"))


def smplx_params(local: np.ndarray, pelvis_positions: np.ndarray, rest_joints: np.ndarray) -> dict[str, np.ndarray]:
    """Local rotations [T, 55, 4] + posed pelvis positions [T, 3] -> SMPL-X groups
    (axis-angle, [T, 3k] each) and transl [T, 3] such that BodyModel(full_pose, transl)
    puts the pelvis at pelvis_positions (transl = pelvis - rest pelvis)."""
    aa = Q.to_axis_angle(local)
    out = {g.name: aa[:, g.joints].reshape(aa.shape[0], -1) for g in J.POSE_GROUPS}
    out["transl"] = pelvis_positions - rest_joints[0]
    return out


def blender_pose_quaternions(local: np.ndarray, bone_rest: np.ndarray) -> np.ndarray:
    """Our local rotations [T, J, 4] (SMPL-X frame, identity rest frames) -> Blender
    pose_bone.rotation_quaternion [T, J, 4] for a rig whose bones have armature-space rest
    rotations bone_rest [J, 4] (bone.matrix_local, Blender frame, wxyz):
    basis_j = B_j^-1 (C L_j C^-1) B_j, so the posed armature-space rotation of bone j is
    C W_j C^-1 B_j (W_j: our world rotation, C: SMPL-X -> Blender)."""
    lb = quat_smplx_to_blender(local)
    b = np.asarray(bone_rest, dtype=float)[None]
    return Q.canonical(Q.mul(Q.mul(Q.conj(b), lb), b))
