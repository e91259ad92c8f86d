"""AMASS / SMPL-X / SMPL-H motion .npz (np.load with allow_pickle=False, always).

Accepted layouts: `poses` [T, 165] (SMPL-X joint order: root, body 21, jaw, eyes, hands) or
[T, 156] (SMPL-H: root, body 21, hands 30); or separate AMASS keys (root_orient, pose_body,
pose_hand, pose_jaw, pose_eye); or smplx-package names (global_orient, body_pose, jaw_pose,
leye_pose, reye_pose, left_hand_pose, right_hand_pose). Translation `trans` / `transl`;
frame rate `mocap_frame_rate`, `mocap_framerate`, `fps` or `frame_rate`; `betas`,
`expression`, `gender` kept as extras. Hand poses are taken as absolute rotations
(BodyModel add_hands_mean=False). AMASS files are z-up and are turned y-up.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..body import joints as J
from ..limits import MAX_FPS, MAX_SOURCE_FRAMES, MIN_FPS
from .errors import MotionError, warn
from .skeleton import Z_UP_TO_Y_UP, Animation, rotate_world
from .smplx_rig import animation_from_smplx, full_pose_array

FPS_KEYS = ("mocap_frame_rate", "mocap_framerate", "fps", "frame_rate", "framerate")
_AMASS_MARKERS = ("mocap_frame_rate", "mocap_framerate", "surface_model_type", "root_orient", "pose_body")


def _check_member(name: str, dtype: np.dtype, shape: tuple) -> None:
    """Declared shapes, from the .npy headers before anything is inflated: numbers (or a short
    string such as gender) with at most MAX_SOURCE_FRAMES frames of at most 400 values."""
    if dtype.kind in "US":
        if math.prod(shape) * dtype.itemsize > 1 << 16:
            raise MotionError(f"{name!r}: a {list(shape)} text array is not a motion key")
        return
    if dtype.kind not in "fiub":
        raise MotionError(f"{name!r} has dtype {dtype}, expected numbers")
    frames = shape[0] if shape else 1
    if frames > MAX_SOURCE_FRAMES:
        raise MotionError(f"{name!r} has {frames:,} frames, over the cap of {MAX_SOURCE_FRAMES:,}")
    if math.prod(shape[1:]) > 400:
        raise MotionError(f"{name!r} has shape {list(shape)}: too many values per frame")


_MOTION_KEYS = {"poses", "root_orient", "global_orient", "pose_body", "body_pose", "pose_hand", "pose_jaw", "pose_eye",
                "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose", "right_hand_pose", "trans", "transl"}


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    from ..io.safe_files import SafeFileError, read_npz

    skipped: list[str] = []
    try:
        out = read_npz(path, _check_member, what="motion file", on_object=skipped.append)
    except MotionError as e:
        raise MotionError(f"{path.name}: {e}") from None
    except SafeFileError as e:
        raise MotionError(str(e)) from None
    for k in skipped:
        if k in _MOTION_KEYS:
            raise MotionError(f"{path.name}: {k!r} holds pickled Python objects; re-save it as a numeric array")
        warn(f"{path.name}: key {k!r} holds pickled objects; skipped")
    return out


def _frames(a: dict, key: str, t: int | None, width: int, source: str) -> np.ndarray | None:
    if key not in a:
        return None
    v = np.asarray(a[key])
    if v.dtype.kind not in "fiu":
        raise MotionError(f"{source}: {key!r} is not numeric ({v.dtype})")
    v = v.astype(float).reshape(v.shape[0] if v.ndim > 1 else 1, -1)
    if v.shape[1] != width or (t is not None and v.shape[0] not in (t, 1)):
        raise MotionError(f"{source}: {key!r} has shape {list(a[key].shape)}, expected [{t or 'T'}, {width}]")
    return v


def _fps(a: dict, source: str, default: float = 30.0) -> float:
    for k in FPS_KEYS:
        if k in a:
            try:
                f = float(np.asarray(a[k]).reshape(-1)[0])
            except (ValueError, IndexError):
                continue
            if np.isfinite(f) and f > 0:
                if not MIN_FPS <= f <= MAX_FPS:
                    raise MotionError(f"{source}: frame rate {f:g} is outside {MIN_FPS:g}..{MAX_FPS:g} fps (the cap)")
                return f
    warn(f"{source}: no frame rate key ({', '.join(FPS_KEYS)}); assuming {default:g} fps")
    return default


def smplx_arrays_to_groups(a: dict, source: str) -> tuple[dict[str, np.ndarray], np.ndarray | None, int]:
    """The pose groups [T, 3k], translation [T, 3] (or None) and T from named arrays."""
    groups: dict[str, np.ndarray] = {}
    for k, v in a.items():
        if k not in ("gender", "surface_model_type") and v.dtype.kind not in "fiub":
            raise MotionError(f"{source}: {k!r} is not numeric ({v.dtype})")
    if "poses" in a:
        poses = np.asarray(a["poses"], dtype=float)
        if poses.size == 0:
            raise MotionError(f"{source}: no frames ('poses' has shape {list(poses.shape)})")
        poses = poses.reshape(poses.shape[0], -1) if poses.ndim > 1 else poses.reshape(1, -1)
        t, w = poses.shape
        if w == J.FULL_POSE_SIZE:  # SMPL-X order
            full = poses.reshape(t, J.NUM_JOINTS, 3)
            groups = {g.name: full[:, g.joints].reshape(t, -1) for g in J.POSE_GROUPS}
        elif w == 156:  # SMPL-H: root, body 21, left hand 15, right hand 15
            groups = {"global_orient": poses[:, :3], "body_pose": poses[:, 3:66],
                      "left_hand_pose": poses[:, 66:111], "right_hand_pose": poses[:, 111:156]}
        elif w in (72, 66):  # SMPL (24 joints: hands are the two extra) or body only
            groups = {"global_orient": poses[:, :3], "body_pose": poses[:, 3:66]}
        else:
            raise MotionError(f"{source}: 'poses' has {w} columns; expected 165 (SMPL-X), 156 (SMPL-H) or 72 (SMPL)")
    else:
        t = None
        for k in ("root_orient", "global_orient", "pose_body", "body_pose"):
            if k in a:
                if np.asarray(a[k]).size == 0:
                    raise MotionError(f"{source}: no frames ({k!r} has shape {list(np.asarray(a[k]).shape)})")
                t = np.asarray(a[k]).shape[0] if np.asarray(a[k]).ndim > 1 else 1
                break
        if t is None:
            raise MotionError(f"{source}: no pose arrays (poses, root_orient/pose_body or global_orient/body_pose)")
        names = {"global_orient": ("root_orient", "global_orient"), "body_pose": ("pose_body", "body_pose"),
                 "jaw_pose": ("pose_jaw", "jaw_pose"), "leye_pose": ("leye_pose",), "reye_pose": ("reye_pose",),
                 "left_hand_pose": ("left_hand_pose",), "right_hand_pose": ("right_hand_pose",)}
        for g, keys in names.items():
            for k in keys:
                v = _frames(a, k, t, J.POSE_GROUP[g].size, source)
                if v is not None:
                    groups[g] = np.broadcast_to(v, (t, v.shape[1]))
                    break
        hand = _frames(a, "pose_hand", t, J.HAND_POSE_SIZE, source)
        if hand is not None:
            groups["left_hand_pose"], groups["right_hand_pose"] = hand[:, :45], hand[:, 45:]
        eye = _frames(a, "pose_eye", t, 6, source)
        if eye is not None:
            groups["leye_pose"], groups["reye_pose"] = eye[:, :3], eye[:, 3:]
    if not t:
        raise MotionError(f"{source}: no frames")
    for g, v in groups.items():
        if not np.isfinite(v).all():
            raise MotionError(f"{source}: {g} has NaN or infinite values")
    trans = None
    for k in ("trans", "transl"):
        v = _frames(a, k, t, 3, source)
        if v is not None:
            trans = np.broadcast_to(v, (t, 3)).copy()
            break
    return groups, trans, t


def read_smplx_npz(path: str | Path, up_axis: str = "auto", rest_joints: np.ndarray | None = None) -> Animation:
    """AMASS / SMPL-X npz -> Animation on the SMPL-X skeleton (y up). up_axis "auto" treats
    files with AMASS keys as z-up, others as y-up. rest_joints [55, 3]: the pelvis rest
    position that `trans` is relative to (default: the approximate template)."""
    path = Path(path)
    a = _load_npz(path)
    src = path.name
    groups, trans, t = smplx_arrays_to_groups(a, src)
    fps = _fps(a, src)
    extras = {}
    for k in ("betas", "expression", "gender", "surface_model_type"):
        if k in a:
            extras[k] = a[k]
    anim = animation_from_smplx(full_pose_array(t, **groups), trans, fps, rest_joints, extras,
                                {"source": src, "format": "smplx_npz", "notes": []})
    if up_axis == "auto":
        up_axis = "z" if any(k in a for k in _AMASS_MARKERS) else "y"
    if up_axis == "z":
        anim = rotate_world(anim, Z_UP_TO_Y_UP)
    elif up_axis != "y":
        raise MotionError(f"up_axis must be 'auto', 'y' or 'z', got {up_axis!r}")
    anim.meta["up_axis"] = up_axis
    return anim
