"""Bake an idol_core RetargetResult onto an avatar rig as an Action (bpy).

One F-curve per channel, filled in one go (keyframe_points.add(count) + foreach_set("co")),
never keyframe_insert per frame: 55 bones x rotation_quaternion (4) + the root's location
(3) = 223 F-curves. Quaternions come from idol_core.motion.smplx_rig.blender_pose_quaternions
with each bone's real rest matrix (exact for any bone roll), made sign-continuous over time
so Blender's per-channel interpolation never passes through a flipped quaternion; the root
location is idol_core.conventions.bone_location_from_smplx of the SMPL-X translation.

Keys use LINEAR interpolation: the clip is already sampled at the bake rate, so the pose at
each key is exactly the retargeted one and nothing overshoots between keys.

Atomic: the action is built completely and only then assigned; if anything fails before
that, the new action is removed again and the rig is untouched.
"""
from __future__ import annotations

import json
from typing import Callable, Generator

import numpy as np

from . import compat

_LINEAR = 1  # Keyframe.interpolation enum value of 'LINEAR' (CONSTANT 0, LINEAR 1, BEZIER 2)


def sign_continuous(q: np.ndarray) -> np.ndarray:
    """[T, J, 4] quaternions with q[t] flipped where needed so dot(q[t], q[t-1]) >= 0."""
    q = np.array(q, dtype=np.float64, copy=True)
    if len(q) < 2:
        return q
    d = np.einsum("tjc,tjc->tj", q[1:], q[:-1])
    flips = np.cumprod(np.where(d < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return q


def bake_channels(rig, result) -> tuple[np.ndarray, np.ndarray]:
    """The rig's pose-bone channels for every frame of `result`: rotation_quaternion
    [T, 55, 4] (wxyz, sign-continuous) and the root bone's location [T, 3] (bone-local)."""
    from idol_core import conventions as C
    from idol_core import quat as Q
    from idol_core.motion.smplx_rig import blender_pose_quaternions

    from ..scene.rig import bone_rest_rotations

    rest = bone_rest_rotations(rig)  # [55, 3, 3] armature-space, SMPL-X order
    quats = blender_pose_quaternions(np.asarray(result.local_rotations, dtype=np.float64), Q.from_matrix(rest))
    loc = C.bone_location_from_smplx(np.asarray(result.params["transl"], dtype=np.float64), rest[0])
    if not (np.isfinite(quats).all() and np.isfinite(loc).all()):
        raise ValueError("retargeted motion has non-finite values; nothing baked")
    return sign_continuous(quats), loc


def action_name(rig, clip: str) -> str:
    return f"{rig.name}_{clip}"


def iter_bake(rig, result, name: str, frame_start: float = 1.0, frame_step: float = 1.0,
              meta: dict | None = None) -> Generator[float, None, object]:
    """Generator form of bake_result: yields the fraction done (0..1) after each bone and
    returns the assigned Action (`action = yield from iter_bake(...)`). Closing the generator
    early (cancel) removes the half-built action, as a failure does."""
    import bpy

    from ..scene.layout import joints
    from ..scene.rig import missing_bones

    J = joints()
    missing = missing_bones(rig) if rig is not None and rig.type == 'ARMATURE' else ["(not an armature)"]
    if missing:
        from ..errors import AddonError

        raise AddonError(f"{getattr(rig, 'name', rig)} is not an IDOL avatar rig: missing bones {', '.join(missing[:5])}")
    quats, loc = bake_channels(rig, result)
    t = quats.shape[0]
    frames = (float(frame_start) + np.arange(t) * float(frame_step)).astype(np.float32)
    co = np.empty((t, 2), dtype=np.float32)
    co[:, 0] = frames
    interp = np.full(t, _LINEAR, dtype=np.int32)
    channels = compat.new_action(name, rig)
    action = channels.action
    done = False
    try:
        for j, bone in enumerate(J.JOINT_NAMES):
            path = f'pose.bones["{bone}"]'
            series = [("rotation_quaternion", i, quats[:, j, i]) for i in range(4)]
            if j == 0:
                series += [("location", i, loc[:, i]) for i in range(3)]
            for prop, i, values in series:
                fc = channels.new_fcurve(f"{path}.{prop}", i, bone)
                fc.keyframe_points.add(t)
                co[:, 1] = values
                fc.keyframe_points.foreach_set("co", co.ravel())
                fc.keyframe_points.foreach_set("interpolation", interp)
                fc.update()
            yield (j + 1) / J.NUM_JOINTS
        action["idol_retarget"] = json.dumps({
            "fps": float(result.fps), "frames": int(t), "frame_start": float(frame_start), "frame_step": float(frame_step),
            "root_scale": float(result.root_scale), "bone_map": result.bone_map.to_json(), **(meta or {})})
        compat.assign_action(rig, channels)
        for k, pb in enumerate(rig.pose.bones):
            if pb.name in J.JOINT_INDEX:
                pb.rotation_mode = 'QUATERNION'
                if pb.name != J.JOINT_NAMES[0]:
                    pb.location = (0.0, 0.0, 0.0)
                pb.scale = (1.0, 1.0, 1.0)
        done = True
    finally:
        if not done:
            bpy.data.actions.remove(action)
    return action


def bake_result(rig, result, name: str | None = None, frame_start: float = 1.0, frame_step: float = 1.0,
                progress: Callable[[float], None] | None = None, meta: dict | None = None):
    """Bake `result` (idol_core.motion.RetargetResult) onto the avatar rig as a new Action
    (default name `<rig>_<clip>`), keys at frame_start + k * frame_step (frame_step =
    scene fps / result.fps keeps the motion's speed), assigned to the rig. Returns the Action.
    A failure leaves the rig as it was (the partial action is removed)."""
    from ..background import run_to_end

    return run_to_end(iter_bake(rig, result, name or action_name(rig, "motion"), frame_start, frame_step, meta),
                      progress)
