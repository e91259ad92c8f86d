"""Mocap onto the avatar: motion readers (BVH, AMASS / SMPL-X npz, Motion-X npy / JSON,
IDOL per-frame JSON), a skeleton + animation form in the SMPL-X world frame, bone maps
(presets + topology) and retargeting onto the SMPL-X 55-joint armature. No bpy; see
docs/MOTION.md.

    anim = read_motion("clip.bvh")
    result = retarget(anim, load_body("free"), fps=30)
    body(full_pose=torch.as_tensor(result.full_pose()), transl=torch.as_tensor(result.params["transl"]))
"""
from __future__ import annotations

from pathlib import Path

from .bonemap import PRESETS, BoneMap, detect_bone_map, name_key
from .bvh import parse_bvh, read_bvh, write_bvh
from .errors import MotionError, MotionWarning
from .footcontact import clean_feet
from .motionx import read_motion_json, read_motionx_npy
from .retarget import RetargetResult, direction_errors, retarget
from .skeleton import Animation, Skeleton, resample, with_identity_rest
from .smplx_npz import read_smplx_npz
from .smplx_rig import TEMPLATE_JOINTS, rest_joints_of, smplx_skeleton

MOTION_SUFFIXES = (".bvh", ".npz", ".npy", ".json")


def read_motion(path: str | Path, **options) -> Animation:
    """Read any supported motion file by its suffix (.bvh, .npz AMASS/SMPL-X, .npy Motion-X,
    .json Motion-X or IDOL); options go to the reader."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: {'a folder, not a' if path.is_dir() else 'no such'} motion file")
    suffix = path.suffix.lower()
    readers = {".bvh": read_bvh, ".npz": read_smplx_npz, ".npy": read_motionx_npy, ".json": read_motion_json}
    if suffix not in readers:
        raise MotionError(f"{path.name}: unsupported motion format {suffix!r}; use one of {', '.join(MOTION_SUFFIXES)} "
                          "(FBX: import it in Blender and retarget the armature)")
    return readers[suffix](path, **options)


__all__ = [
    "Animation", "BoneMap", "MOTION_SUFFIXES", "MotionError", "MotionWarning", "PRESETS", "RetargetResult", "Skeleton",
    "TEMPLATE_JOINTS", "clean_feet", "detect_bone_map", "direction_errors", "name_key", "parse_bvh", "read_bvh",
    "read_motion", "read_motion_json", "read_motionx_npy", "read_smplx_npz", "resample", "rest_joints_of", "retarget",
    "smplx_skeleton", "with_identity_rest", "write_bvh",
]
