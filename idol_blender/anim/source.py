"""Motion sources in the scene (bpy): an armature any importer left (Blender's BVH / FBX
importers, a rig with an action) sampled into an idol_core Animation, and the avatar rig's
rest joints as the retargeting target.

Frame conversions go through idol_core (skeleton.from_world_transforms with z_up=True does
Blender -> SMPL-X; conventions.points_blender_to_smplx for the rig's heads).
"""
from __future__ import annotations

import numpy as np

_END = "_End"  # leaf bones get a tip joint at their tail, like BVH End Sites


def is_idol_rig(obj) -> bool:
    """An avatar rig (`<name>_rig`): an armature with the 55 SMPL-X bones."""
    if obj is None or obj.type != 'ARMATURE':
        return False
    bones = obj.data.bones
    return all(n in bones for n in ("pelvis", "left_wrist", "right_pinky3", "jaw", "right_eye_smplhf")) and len(bones) >= 55


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def _tree(arm) -> tuple[list, list[int], list[str]]:
    """Bones of the main tree (the root with most descendants), parents first -> (bones,
    parents, dropped root names)."""
    roots = [b for b in arm.bones if b.parent is None]
    if not roots:
        return [], [], []
    size = {r.name: len(r.children_recursive) for r in roots}
    root = max(roots, key=lambda b: size[b.name])
    bones, parents = [root], [-1]
    index = {root.name: 0}
    k = 0
    while k < len(bones):
        for c in bones[k].children:
            index[c.name] = len(bones)
            bones.append(c)
            parents.append(k)
        k += 1
    return bones, parents, [r.name for r in roots if r is not root]


def _columns(buf: np.ndarray, n: int) -> np.ndarray:
    """foreach_get of a matrix property (column-major floats) -> [n, 4, 4] row-major."""
    return buf.reshape(n, 4, 4).transpose(0, 2, 1)


def armature_skeleton_layout(obj):
    """Names, parents, bones and the leaf-tip list of an armature, in Skeleton order."""
    bones, parents, dropped = _tree(obj.data)
    if not bones:
        from ..errors import AddonError

        raise AddonError(f"{obj.name} has no bones")
    names = [b.name for b in bones]
    leaves = [j for j, b in enumerate(bones) if not b.children]
    names += [f"{names[j]}{_END}" for j in leaves]
    parents = list(parents) + leaves
    return names, parents, bones, leaves, dropped


def _with_tips(m: np.ndarray, bones, leaves) -> np.ndarray:
    """Append tip matrices to [..., B, 4, 4] world matrices: each leaf bone's matrix moved to
    its tail (head + y axis * length; the y column carries the object / pose scale, as in
    Blender's own tail computation)."""
    if not leaves:
        return m
    lengths = np.array([bones[j].length for j in leaves])
    tips = m[..., leaves, :, :].copy()
    tips[..., :3, 3] += tips[..., :3, 1] * lengths[:, None]
    return np.concatenate([m, tips], axis=-3)


def armature_units(height_blender_units: float, scene) -> tuple[str, float]:
    """(unit name, metres per Blender unit) that make the armature person-sized: Blender's BVH
    importer keeps the file's units (CMU clips come in ~30 units tall), FBX rigs come in
    metres. Uses idol_core's BVH unit guess on the world-space rest height."""
    from idol_core.motion.bvh import UNITS, detect_units

    unit_scale = float(scene.unit_settings.scale_length) or 1.0
    units = detect_units(height_blender_units * unit_scale)
    return units, UNITS[units] * unit_scale


def armature_frames(obj, scene, fps: float | None = None) -> tuple[np.ndarray, float]:
    """The scene frames to sample: the action's frame range (else the scene's), every k-th
    frame when the requested fps divides the scene rate (so no second resampling is needed;
    otherwise all frames are taken and idol_core slerps). -> (frames, fps of the samples)."""
    ad = obj.animation_data
    if ad is not None and ad.action is not None:
        start, end = (float(v) for v in ad.action.frame_range)
    elif ad is not None and len(ad.nla_tracks):
        start, end = float(scene.frame_start), float(scene.frame_end)
    else:
        from ..errors import AddonError

        raise AddonError(f"{obj.name} has no animation (no action) to retarget")
    src_fps = scene_fps(scene)
    step = 1
    if fps is not None and fps > 0:
        ratio = src_fps / fps
        if ratio >= 1.5 and abs(ratio - round(ratio)) < 1e-3 * ratio:
            step = int(round(ratio))
    frames = np.arange(int(round(start)), int(round(end)) + 1, step)
    # Within 0.1 % the scene rate is step * fps (fps_base round-off, e.g. 120 / 0.999996):
    # the samples are then at exactly the requested rate and idol_core need not resample.
    return frames, (float(fps) if step > 1 else src_fps)


def animation_from_armature(obj, scene=None, fps: float | None = None, units: str | float = "auto", progress=None):
    """Sample `obj`'s world bone matrices over its action's frame range into an idol_core
    Animation (SMPL-X world, metres, the rig's own rest frames; leaf bones get `<bone>_End`
    tips at their tails like BVH End Sites). fps: the rate the caller will retarget to (lets
    the sampler skip frames when it divides the scene rate). progress(fraction) now and then.
    Sampling runs in a scratch scene holding only the armature, so nothing else is evaluated
    per frame (not the avatar's splats) and the user's scene keeps its current frame.
    Units: "auto" (person-sized, see armature_units), a name of idol_core's BVH UNITS or
    metres per Blender unit."""
    from ..background import run_to_end

    return run_to_end(iter_armature_samples(obj, scene, fps, units), progress)


def iter_armature_samples(obj, scene=None, fps: float | None = None, units: str | float = "auto", chunk: int = 64):
    """Generator form of animation_from_armature: yields the fraction sampled every `chunk`
    frames, returns the Animation."""
    import bpy

    from idol_core.motion.bvh import UNITS
    from idol_core.motion.skeleton import from_world_transforms

    scene = scene or bpy.context.scene
    if obj is None or obj.type != 'ARMATURE':
        from ..errors import AddonError

        raise AddonError("pick an armature to retarget from")
    names, parents, bones, leaves, dropped = armature_skeleton_layout(obj)
    frames, sample_fps = armature_frames(obj, scene, fps)
    nb = len(bones)
    order = np.array([obj.pose.bones.find(b.name) for b in bones])
    buf = np.empty(len(obj.pose.bones) * 16, dtype=np.float32)
    obj.data.bones.foreach_get("matrix_local", buf)
    rest_local = _columns(buf, len(obj.pose.bones))  # data.bones and pose.bones share the order
    rest_local = rest_local[[obj.data.bones.find(b.name) for b in bones]].astype(np.float64)

    world = np.empty((len(frames), nb, 4, 4))
    mw0 = None
    pose_position = obj.data.pose_position
    # A scratch scene holding only the source armature: frame changes there evaluate the
    # armature (and what it depends on), not the avatar's splats or anything else in the
    # user's scene, whose current frame stays as it is.
    tmp = bpy.data.scenes.new("IDOL retarget sampling")
    try:
        obj.data.pose_position = 'POSE'
        tmp.collection.objects.link(obj)
        tmp.render.fps, tmp.render.fps_base = scene.render.fps, scene.render.fps_base
        view_layer = tmp.view_layers[0]
        for k0 in range(0, len(frames), chunk):
            with bpy.context.temp_override(scene=tmp, view_layer=view_layer):
                depsgraph = bpy.context.evaluated_depsgraph_get()
                for k in range(k0, min(k0 + chunk, len(frames))):
                    tmp.frame_set(int(frames[k]))
                    ev = obj.evaluated_get(depsgraph)
                    ev.pose.bones.foreach_get("matrix", buf)
                    mw = np.asarray(ev.matrix_world, dtype=np.float64)
                    world[k] = mw @ _columns(buf, len(obj.pose.bones))[order]
                    if mw0 is None:
                        mw0 = mw
            yield min(k0 + chunk, len(frames)) / len(frames)
    finally:
        obj.data.pose_position = pose_position
        bpy.data.scenes.remove(tmp)
    rest_world = _with_tips(mw0 @ rest_local, bones, leaves)
    world = _with_tips(world, bones, leaves)

    height = float(np.ptp(rest_world[:, 2, 3]))  # Blender up = z
    if units == "auto":
        unit_name, factor = armature_units(height, scene)
    else:
        unit_name = units if isinstance(units, str) else "custom"
        factor = UNITS[units] if isinstance(units, str) else float(units)
    rest_world[:, :3, 3] *= factor
    world[..., :3, 3] *= factor
    meta = {"source": obj.name, "kind": "armature", "units": unit_name, "metres_per_unit": factor,
            "frames": (int(frames[0]), int(frames[-1])), "frame_step": int(frames[1] - frames[0]) if len(frames) > 1 else 1,
            "notes": [f"{obj.name}: other root bones ignored: {', '.join(dropped[:5])}"] if dropped else []}
    anim = from_world_transforms(names, parents, rest_world, world, sample_fps, z_up=True, meta=meta)
    anim.skeleton.is_end[nb:] = True
    return anim


def armature_rest_animation(obj, scene=None):
    """The armature's rest pose only, as a one-frame Animation (for bone-map detection: no
    frames sampled). Same skeleton as animation_from_armature gives."""
    import bpy

    from idol_core.motion.skeleton import from_world_transforms

    scene = scene or bpy.context.scene
    names, parents, bones, leaves, _ = armature_skeleton_layout(obj)
    rest_local = np.array([np.asarray(b.matrix_local, dtype=np.float64) for b in bones])
    rest_world = _with_tips(np.asarray(obj.matrix_world, dtype=np.float64) @ rest_local, bones, leaves)
    unit_name, factor = armature_units(float(np.ptp(rest_world[:, 2, 3])), scene)
    rest_world[:, :3, 3] *= factor
    anim = from_world_transforms(names, parents, rest_world, rest_world[None], 1.0, z_up=True,
                                 meta={"source": obj.name, "kind": "armature", "units": unit_name})
    anim.skeleton.is_end[len(bones):] = True
    return anim


def rig_rest_joints(rig) -> np.ndarray:
    """The avatar rig's rest joints [55, 3] in the SMPL-X frame (armature space: the bone
    heads, i.e. the shaped T-pose the rig was built with)."""
    from idol_core import conventions as C
    from idol_core.body import joints as J

    heads = np.array([rig.data.bones[n].head_local for n in J.JOINT_NAMES], dtype=np.float64)
    return C.points_blender_to_smplx(heads)
