"""Mocap onto an avatar rig, end to end (bpy): a motion file or a scene armature ->
idol_core.motion.retarget -> a baked Action on `<name>_rig`. Shared by the Retarget panel's
operators, the runner's `retarget` subcommand and scripts:

    from idol_blender.anim import retarget_to_rig
    action, result = retarget_to_rig(bpy.data.objects["me_rig"], "clip.bvh", fps=30)

`iter_retarget` is the same work as a generator of (stage, fraction) steps, so the operator
can show progress and stay cancellable; it returns (action, result).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Generator

from ..errors import AddonError
from . import source as S
from .bake import iter_bake


@dataclass(frozen=True)
class RetargetRequest:
    """What to retarget onto which rig. Exactly one of motion_path / armature_name / video_path."""

    rig_name: str
    motion_path: str | None = None  # BVH, AMASS / SMPL-X .npz, Motion-X .npy / .json, IDOL .json
    armature_name: str | None = None  # an armature in the scene (any importer's result)
    fps: float | None = None  # bake rate; None: the scene's
    foot_cleanup: bool = False
    root_scale: float | None = None  # None: automatic (leg-length ratio)
    frame_start: float = 1.0
    bone_map: dict | None = field(default=None, hash=False)  # {smplx: source}; None: detected
    set_scene_range: bool = False
    action_name: str | None = None  # default `<rig>_<clip>`
    video_path: str | None = None  # a video: its motion is extracted first (anim/video.py), then baked
    video_person: int = 0  # 0 = the largest person at the start
    video_start: float = 0.0  # seconds
    video_end: float | None = None


_cache: dict = {}  # one parsed motion file: (path, mtime, size) -> Animation


def read_motion_cached(path: str):
    """idol_core.motion.read_motion, remembering the last file (Detect then Bake reads once)."""
    from idol_core.motion import read_motion

    p = os.path.abspath(path)
    if not os.path.isfile(p):
        raise AddonError(f"motion file not found: {path}")
    st = os.stat(p)
    key = (p, st.st_mtime_ns, st.st_size)
    if key not in _cache:
        _cache.clear()
        _cache[key] = read_motion(p)
    return _cache[key]


def source_label(request: RetargetRequest, scene) -> str:
    """The clip's name: the file's stem, or the armature's action name."""
    if request.motion_path or request.video_path:
        return Path(request.motion_path or request.video_path).stem
    obj = scene.objects.get(request.armature_name or "")
    ad = getattr(obj, "animation_data", None)
    if ad is not None and ad.action is not None:
        return ad.action.name
    return request.armature_name or "motion"


def source_key(request: RetargetRequest) -> str:
    """Identifies the source a bone map was detected for (the UI keeps edits per source)."""
    if request.motion_path:
        return "file:" + os.path.abspath(request.motion_path)
    if request.video_path:
        return "video:" + os.path.abspath(request.video_path)
    return "armature:" + (request.armature_name or "")


def _armature(scene, name: str | None):
    obj = scene.objects.get(name or "")
    if obj is None or obj.type != 'ARMATURE':
        raise AddonError(f"no armature named {name!r} in the scene to retarget from")
    if S.is_idol_rig(obj):
        raise AddonError(f"{obj.name} is an avatar rig; pick the mocap armature as the source")
    return obj


def _check_request(request: RetargetRequest) -> None:
    if sum(bool(x) for x in (request.motion_path, request.armature_name, request.video_path)) != 1:
        raise AddonError("retarget from one of a motion file, a scene armature or a video")


def source_rest(scene, request: RetargetRequest):
    """The source's rest skeleton as an Animation (file: the whole clip, cached)."""
    _check_request(request)
    if request.motion_path:
        return read_motion_cached(request.motion_path)
    return S.armature_rest_animation(_armature(scene, request.armature_name), scene)


def detect_map(scene, request: RetargetRequest):
    """(BoneMap, source joint names) for the UI's bone-map list."""
    from idol_core.motion import detect_bone_map, with_identity_rest
    from idol_core.motion.smplx_rig import is_smplx_skeleton

    if request.video_path:  # a video's motion is SMPL-X: joint for joint (no extraction needed to know)
        from idol_core.body import joints as J
        from idol_core.motion import BoneMap

        return BoneMap({n: n for n in J.JOINT_NAMES}, "smplx", {n: "preset:smplx" for n in J.JOINT_NAMES}), list(J.JOINT_NAMES)
    anim = with_identity_rest(source_rest(scene, request))
    skel = anim.skeleton
    if is_smplx_skeleton(skel):
        from idol_core.body import joints as J
        from idol_core.motion import BoneMap

        bone_map = BoneMap({n: n for n in J.JOINT_NAMES}, "smplx", {n: "preset:smplx" for n in J.JOINT_NAMES})
    else:
        bone_map = detect_bone_map(skel)
    return bone_map, list(skel.names)


def get_rig(scene, name: str):
    rig = scene.objects.get(name or "")
    if not S.is_idol_rig(rig):
        raise AddonError(f"{name!r} is not an IDOL avatar rig (<name>_rig with the 55 SMPL-X bones)")
    return rig


def iter_retarget(scene, request: RetargetRequest) -> Generator[tuple[str, float], None, tuple]:
    """Read / sample the source, retarget onto the rig's rest joints, bake. Yields (stage,
    fraction of the whole job); returns (action, RetargetResult). Nothing in the scene
    changes until the last step assigns the finished action."""
    from idol_core.motion import retarget

    _check_request(request)
    rig = get_rig(scene, request.rig_name)
    if request.video_path:  # the motion first (a worker thread, 0-80 %), then the file path below
        from dataclasses import replace

        from .video import iter_video_motion

        label = source_label(request, scene)
        video = iter_video_motion(request.video_path, request.video_person, request.video_start, request.video_end)
        try:
            while True:
                try:
                    stage, f = next(video)
                except StopIteration as stop:
                    motion = stop.value
                    break
                yield stage, 0.8 * f
        finally:
            video.close()
        inner = iter_retarget(scene, replace(request, video_path=None, motion_path=motion,
                                             action_name=request.action_name or f"{rig.name}_{label}"))
        try:
            while True:
                try:
                    stage, f = next(inner)
                except StopIteration as stop:
                    return stop.value
                yield stage, 0.8 + 0.2 * f
        finally:
            inner.close()
    fps = float(request.fps) if request.fps else S.scene_fps(scene)
    yield "reading motion", 0.0
    if request.motion_path:
        anim = read_motion_cached(request.motion_path)
        base = 0.15
    else:
        base = 0.4
        sampler = S.iter_armature_samples(_armature(scene, request.armature_name), scene, fps)
        try:
            while True:
                try:
                    f = next(sampler)
                except StopIteration as stop:
                    anim = stop.value
                    break
                yield "sampling the armature", base * f
        finally:
            sampler.close()  # cancelled mid-way: the scratch scene goes at once
    yield "retargeting", base
    bone_map = request.bone_map
    if bone_map is not None:
        bone_map = {t: s for t, s in bone_map.items() if s}
    scale = True if request.root_scale is None else float(request.root_scale)
    result = retarget(anim, S.rig_rest_joints(rig), bone_map=bone_map, fps=fps, scale_root=scale,
                      foot_cleanup=request.foot_cleanup)
    yield "baking", base + 0.1
    step = S.scene_fps(scene) / result.fps
    name = request.action_name or f"{rig.name}_{source_label(request, scene)}"
    meta = {"source": request.motion_path or request.armature_name, "notes": result.report.get("notes", [])[:10]}
    bake = iter_bake(rig, result, name, request.frame_start, step, meta)
    try:
        while True:
            f = next(bake)
            yield "baking", base + 0.1 + (0.9 - base) * f
    except StopIteration as stop:
        action = stop.value
    finally:
        bake.close()
    if request.set_scene_range:
        scene.frame_start = int(round(request.frame_start))
        scene.frame_end = int(round(request.frame_start + (result.num_frames - 1) * step))
    yield "done", 1.0
    return action, result


def run_request(scene, request: RetargetRequest, progress: Callable[[str, float], None] | None = None) -> tuple:
    """iter_retarget to the end -> (action, result)."""
    from ..background import run_to_end

    return run_to_end(iter_retarget(scene, request), None if progress is None else lambda item: progress(*item))


def retarget_to_rig(rig, motion, fps: float | None = None, bone_map: dict | None = None, foot_cleanup: bool = False,
                    root_scale: float | None = None, frame_start: float = 1.0, set_scene_range: bool = False,
                    action_name: str | None = None, scene=None, progress=None) -> tuple:
    """Script entry point: `motion` is a file path or an armature Object in the scene ->
    (Action on rig, idol_core RetargetResult)."""
    import bpy

    scene = scene or bpy.context.scene
    is_path = isinstance(motion, (str, os.PathLike))
    request = RetargetRequest(
        rig_name=rig.name, motion_path=os.fspath(motion) if is_path else None,
        armature_name=None if is_path else motion.name, fps=fps, foot_cleanup=foot_cleanup, root_scale=root_scale,
        frame_start=frame_start, bone_map=bone_map, set_scene_range=set_scene_range, action_name=action_name)
    return run_request(scene, request, progress)
