"""Motion-X (.npy with 322 columns, or JSON) and IDOL per-frame JSON motions.

Motion-X row layout (IDOL-FACTS): root 3 | body 63 | hands 90 (left 45, right 45) | jaw 3 |
face_expr 50 | face_shape 100 | trans 3 | betas 10.

As in IDOL: the first frame's root rotation is reset (reset_root="full": every root
rotation and the trajectory are turned by the inverse of frame 0's root rotation, so the
clip starts upright, facing +z, at the origin); "yaw" removes only frame 0's heading,
"none" keeps the file's frame. Then the body is put on the floor (y = 0). IDOL subtracts the
SMPL-X hand mean because its SMPL-X layer adds it back; our hand poses stay absolute
(BodyModel add_hands_mean=False), which is the same final pose (see hands_relative_to_mean).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..body import joints as J
from .. import quat as Q
from ..limits import MAX_FPS, MAX_SOURCE_FRAMES, MIN_FPS
from .errors import MotionError
from .skeleton import Animation, fk
from .smplx_rig import animation_from_smplx, full_pose_array

MOTIONX_COLUMNS: dict[str, slice] = {
    "root_orient": slice(0, 3), "pose_body": slice(3, 66), "pose_hand": slice(66, 156), "pose_jaw": slice(156, 159),
    "face_expr": slice(159, 209), "face_shape": slice(209, 309), "trans": slice(309, 312), "betas": slice(312, 322),
}
MOTIONX_WIDTH = 322
MOTIONX_FPS = 30.0
FOOT_JOINT_HEIGHT = 0.05  # SMPL-X ankle / foot joints sit about this high above the sole (m)


def hands_relative_to_mean(hands: np.ndarray, hands_mean: np.ndarray) -> np.ndarray:
    """Absolute hand poses [T, 90] -> poses relative to a model's mean (for add_hands_mean=True)."""
    return np.asarray(hands) - np.asarray(hands_mean).reshape(1, -1)


def _reset_root(anim: Animation, mode: str) -> Animation:
    if mode == "none":
        return anim
    if mode not in ("full", "yaw"):
        raise MotionError(f"reset_root must be 'full', 'yaw' or 'none', got {mode!r}")
    q0 = anim.rotations[0, 0]
    if mode == "yaw":
        fwd = Q.rotate(q0, np.array([0.0, 0.0, 1.0]))
        q0 = Q.from_axis(1, np.arctan2(fwd[0], fwd[2]))
    inv = Q.conj(q0)
    rot = anim.rotations.copy()
    rot[:, 0] = Q.mul(inv[None], rot[:, 0])
    root = Q.rotate(inv[None], anim.root_positions - anim.root_positions[:1])
    return anim.copy(rotations=rot, root_positions=root + anim.skeleton.offsets[0] * np.array([0.0, 1.0, 0.0]))


def place_on_floor(anim: Animation) -> Animation:
    """Shift vertically so the lowest ankle / foot joints (2nd percentile over the clip) sit
    FOOT_JOINT_HEIGHT above y = 0."""
    feet = [J.JOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
    _, pos = fk(anim.skeleton, anim.rotations, anim.root_positions)
    low = np.percentile(pos[:, feet, 1].min(1), 2)
    root = anim.root_positions.copy()
    root[:, 1] += FOOT_JOINT_HEIGHT - low
    return anim.copy(root_positions=root)


def _from_rows(rows: np.ndarray, fps: float, source: str, reset_root: str, rest_joints, fmt: str) -> Animation:
    if rows.ndim != 2 or rows.shape[1] != MOTIONX_WIDTH:
        raise MotionError(f"{source}: Motion-X motion must be [T, {MOTIONX_WIDTH}], got {list(rows.shape)}")
    if rows.shape[0] == 0:
        raise MotionError(f"{source}: no frames")
    if rows.shape[0] > MAX_SOURCE_FRAMES:
        raise MotionError(f"{source}: {rows.shape[0]:,} frames, over the cap of {MAX_SOURCE_FRAMES:,}")
    cols = {k: rows[:, s] for k, s in MOTIONX_COLUMNS.items()}
    return _from_named(cols, fps, source, reset_root, rest_joints, fmt)


def _from_named(cols: dict, fps: float, source: str, reset_root: str, rest_joints, fmt: str) -> Animation:
    t = cols["root_orient"].shape[0]
    pose = full_pose_array(
        t, global_orient=cols["root_orient"], body_pose=cols["pose_body"], jaw_pose=cols.get("pose_jaw"),
        left_hand_pose=None if cols.get("pose_hand") is None else cols["pose_hand"][:, :45],
        right_hand_pose=None if cols.get("pose_hand") is None else cols["pose_hand"][:, 45:],
    )
    extras = {k: cols[k] for k in ("face_expr", "face_shape", "betas") if cols.get(k) is not None}
    if "face_expr" in extras:
        extras["expression"] = extras.pop("face_expr")
    if "betas" in extras:
        extras["betas"] = extras["betas"][0]
    anim = animation_from_smplx(pose, cols.get("trans"), fps, rest_joints, extras, {"source": source, "format": fmt, "notes": []})
    anim = _reset_root(anim, reset_root)
    return place_on_floor(anim) if reset_root != "none" else anim


def read_motionx_npy(path: str | Path, fps: float = MOTIONX_FPS, reset_root: str = "full", rest_joints=None) -> Animation:
    from ..io.safe_files import SafeFileError, read_npy

    path = Path(path)

    def check(name, dtype, shape):  # from the header, before reading: numbers, [T <= cap, 322]
        if dtype.kind not in "fiu":
            raise MotionError(f"{path.name}: expected a numeric array, got {dtype}")
        if len(shape) != 2 or shape[1] != MOTIONX_WIDTH:
            raise MotionError(f"{path.name}: Motion-X motion must be [T, {MOTIONX_WIDTH}], got {list(shape)}")
        if shape[0] > MAX_SOURCE_FRAMES:
            raise MotionError(f"{path.name}: {shape[0]:,} frames, over the cap of {MAX_SOURCE_FRAMES:,}")

    try:
        rows = read_npy(path, check, what="motion file")
    except SafeFileError as e:
        raise MotionError(f"{path.name}: not a readable numeric .npy ({e})") from None
    rows = rows.astype(float)
    if not np.isfinite(rows).all():
        raise MotionError(f"{path.name}: NaN or infinite values")
    return _from_rows(rows, fps, path.name, reset_root, rest_joints, "motionx_npy")


def _array(v, source: str, key: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise MotionError(f"{source}: {key!r} is not a numeric array") from None
    if not np.isfinite(a).all():
        raise MotionError(f"{source}: {key!r} has NaN or infinite values")
    return a


_IDOL_EXTRA = {"expr": "expression", "betas_save": "betas", "nlf_smplx_betas": "nlf_betas"}


def _idol_frames(frames: list[dict], source: str) -> dict[str, np.ndarray]:
    sizes = {k: J.POSE_GROUP[g].size for k, g in J.IDOL_JSON_POSE_KEYS.items()} | {"trans": 3}
    out: dict[str, np.ndarray] = {}
    t = len(frames)
    if t > MAX_SOURCE_FRAMES:
        raise MotionError(f"{source}: {t:,} frames, over the cap of {MAX_SOURCE_FRAMES:,}")
    for key, size in sizes.items():
        vals = []
        for i, f in enumerate(frames):
            if not isinstance(f, dict):
                raise MotionError(f"{source}: frame {i} is not an object")
            v = f.get(key)
            a = np.zeros(size) if v is None else _array(v, source, f"{key}[{i}]").reshape(-1)
            if a.size != size:
                raise MotionError(f"{source}: frame {i} {key!r} has {a.size} values, expected {size}")
            vals.append(a)
        if any(key in f for f in frames):
            out[key] = np.stack(vals)
    for key, name in _IDOL_EXTRA.items():
        if key in frames[0]:
            out[name] = _array(frames[0][key], source, key).reshape(-1) if key != "expr" else np.stack(
                [_array(f.get(key, frames[0][key]), source, key).reshape(-1) for f in frames])
    if "root_pose" not in out and "body_pose" not in out:
        raise MotionError(f"{source}: IDOL JSON frames have neither root_pose nor body_pose")
    out["_t"] = np.array(t)
    return out


def _dict_of_lists_to_frames(d: dict, source: str) -> list[dict]:
    """An object of per-frame lists -> a list of frames; a single per-image object -> [it].
    Decided on root_pose (or trans): [3] / [1, 3] is one frame, [T, 3] is T frames."""
    key = next((k for k in ("root_pose", "trans") if k in d), None)
    ref = _array(d[key], source, key) if key else np.zeros(3)
    if ref.ndim < 2 or ref.shape[0] <= 1:
        return [d]
    t = ref.shape[0]
    per_frame = {k for k, v in d.items() if isinstance(v, list) and len(v) == t and k != "camera"}
    return [{k: (d[k][i] if k in per_frame else d[k]) for k in d} for i in range(t)]


def read_motion_json(path: str | Path, fps: float | None = None, reset_root: str = "full", rest_joints=None) -> Animation:
    """Motion-X JSON (named Motion-X arrays, or rows of 322) or IDOL per-frame JSON (a list
    of per-image objects with root_pose, body_pose, ..., trans; or an object of lists; or a
    single per-image object = one frame)."""
    from ..io.safe_files import SafeFileError, load_json

    path = Path(path)
    try:
        data = load_json(path, max_bytes=256 << 20, what="motion file")  # size, depth, finite numbers
    except SafeFileError as e:
        raise MotionError(str(e)) from None
    src = path.name
    if isinstance(data, dict):
        fps = fps or next((float(data[k]) for k in ("fps", "mocap_frame_rate", "frame_rate") if isinstance(data.get(k), (int, float))), None)
        if fps is not None and not MIN_FPS <= fps <= MAX_FPS:
            raise MotionError(f"{src}: frame rate {fps:g} is outside {MIN_FPS:g}..{MAX_FPS:g} fps (the cap)")
        for k in ("motion", "poses", "smplx", "frames", "data"):
            if k in data and isinstance(data[k], list):
                data = data[k]
                break
    fps = fps or MOTIONX_FPS
    if isinstance(data, dict) and "root_orient" in data and "pose_body" in data:
        cols = {k: _array(data[k], src, k) for k in MOTIONX_COLUMNS if k in data}
        t = cols["root_orient"].reshape(-1, 3).shape[0]
        for k, s in MOTIONX_COLUMNS.items():
            if k in cols:
                cols[k] = cols[k].reshape(t, -1) if k != "betas" else cols[k].reshape(-1, s.stop - s.start)
                if cols[k].shape[1] != s.stop - s.start:
                    raise MotionError(f"{src}: {k!r} has {cols[k].shape[1]} values per frame, expected {s.stop - s.start}")
        return _from_named(cols, fps, src, reset_root, rest_joints, "motionx_json")
    if isinstance(data, list) and data and not isinstance(data[0], dict):
        return _from_rows(_array(data, src, "rows").reshape(len(data), -1), fps, src, reset_root, rest_joints, "motionx_json")
    if isinstance(data, dict):
        data = _dict_of_lists_to_frames(data, src)
    if not isinstance(data, list) or not data:
        raise MotionError(f"{src}: no frames (expected Motion-X arrays or IDOL per-frame objects)")
    f = _idol_frames(data, src)
    t = int(f.pop("_t"))
    groups = {J.IDOL_JSON_POSE_KEYS[k]: f[k] for k in J.IDOL_JSON_POSE_KEYS if k in f}
    extras = {k: f[k] for k in ("expression", "betas", "nlf_betas") if k in f}
    anim = animation_from_smplx(full_pose_array(t, **groups), f.get("trans"), fps, rest_joints, extras,
                                {"source": src, "format": "idol_json", "notes": []})
    anim = _reset_root(anim, reset_root)
    return place_on_floor(anim) if reset_root != "none" else anim
