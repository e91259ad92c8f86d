"""Retarget panel operators: Detect (fill the bone-map list), Bake (mocap -> Action on the
avatar rig, progress bar, Esc / Cancel, one undo step, rig untouched on failure), Cancel.

The work is idol_blender.anim.retarget.iter_retarget, a generator of small steps: the modal
operator advances it on a timer (the UI stays live and shows the stage), execute() (scripts,
background mode, tests) runs it to the end."""
import time
from dataclasses import dataclass

import bpy

from ..errors import AddonError
from .base import IDOLOperator
from .modal import CancelJob, ModalProgress, SceneJobs, StepProgress

_running: SceneJobs[StepProgress] = SceneJobs()


def job_for(scene):
    return _running.get(scene)


def target_rig(context, rs):
    from ..anim.source import is_idol_rig

    rig = rs.target
    if rig is None:
        obj = context.active_object
        rig = obj if is_idol_rig(obj) else None
        if rig is None and obj is not None and is_idol_rig(obj.parent):  # the splats are parented to the rig
            rig = obj.parent
    if rig is None:
        raise AddonError("select the avatar's <name>_rig (or set Avatar Rig in the Retarget panel)")
    return rig


def source_key_of(rs) -> str:
    """The identity of the panel's current source (what a detected map belongs to)."""
    import os

    if rs.source_type == 'FILE':
        return "file:" + (os.path.abspath(bpy.path.abspath(rs.filepath)) if rs.filepath else "")
    if rs.source_type == 'VIDEO':
        return "video:" + (os.path.abspath(bpy.path.abspath(rs.video_path)) if rs.video_path else "")
    return "armature:" + (rs.armature.name if rs.armature is not None else "")


def build_request(context, with_map: bool = True):
    """scene.idol.retarget -> anim.retarget.RetargetRequest."""
    from ..anim.retarget import RetargetRequest, source_key

    rs = context.scene.idol.retarget
    if rs.source_type == 'FILE':
        path = bpy.path.abspath(rs.filepath) if rs.filepath else ""
        if not path:
            raise AddonError("pick a motion file (BVH, .npz, .npy, .json)")
        src = dict(motion_path=path)
    elif rs.source_type == 'VIDEO':
        path = bpy.path.abspath(rs.video_path) if rs.video_path else ""
        if not path:
            raise AddonError("pick a video of the person (mp4, mov, mkv, webm...)")
        if rs.video_end and rs.video_end <= rs.video_start:
            raise AddonError("the video's End must be after its Start (or 0 for the end)")
        src = dict(video_path=path, video_person=int(rs.video_person), video_start=float(rs.video_start),
                   video_end=float(rs.video_end) or None)
    else:
        if rs.armature is None:
            raise AddonError("pick the animated source armature")
        src = dict(armature_name=rs.armature.name)
    req = RetargetRequest(
        rig_name=target_rig(context, rs).name, fps=None if rs.use_scene_fps else float(rs.fps),
        foot_cleanup=rs.foot_cleanup, root_scale=None if rs.root_scale_mode == 'AUTO' else float(rs.root_scale),
        frame_start=float(rs.frame_start), set_scene_range=rs.set_scene_range, **src)
    if with_map and rs.map_source == source_key(req) == source_key_of(rs) and len(rs.bone_map):
        from dataclasses import replace

        req = replace(req, bone_map={item.name: item.source for item in rs.bone_map})
    return req


def fill_bone_map(rs, bone_map, source_names, key: str) -> None:
    """Write a detected BoneMap into the UI list (all 55 SMPL-X joints, in joint order)."""
    from idol_core.body import joints as J

    rs.source_bones.clear()
    for n in source_names:
        rs.source_bones.add().name = n
    rs.bone_map.clear()
    for t in J.JOINT_NAMES:
        item = rs.bone_map.add()
        item.name = t
        item.source = bone_map.mapping.get(t, "")
        item.how = bone_map.how.get(t, "") if t in bone_map.mapping else ""
    rs.map_source = key
    rs.map_preset = bone_map.preset
    rs.bone_map_index = 0


@dataclass(frozen=True)
class RetargetOpSettings:
    request: object  # anim.retarget.RetargetRequest


class IDOL_OT_retarget_detect(IDOLOperator, bpy.types.Operator):
    """Detect which source bone drives each SMPL-X joint (name presets + topology); edit the list afterwards"""

    bl_idname = "idol.retarget_detect"
    bl_label = "Detect Bone Map"
    bl_options = {'REGISTER', 'UNDO'}

    def to_settings(self, context) -> RetargetOpSettings:
        return RetargetOpSettings(build_request(context, with_map=False))

    def run(self, context, settings: RetargetOpSettings) -> set:
        from ..anim.retarget import detect_map, source_key

        bone_map, names = detect_map(context.scene, settings.request)
        fill_bone_map(context.scene.idol.retarget, bone_map, names, source_key(settings.request))
        self.report({'INFO'}, f"Bone map: {len(bone_map.mapping)} of 55 joints mapped ({bone_map.preset})")
        return {'FINISHED'}


class IDOL_OT_retarget_bake(ModalProgress, IDOLOperator, bpy.types.Operator):
    """Retarget the motion onto the avatar rig and bake it as an Action (<rig>_<clip>); Esc cancels"""

    bl_idname = "idol.retarget_bake"
    bl_label = "Bake"
    bl_options = {'REGISTER', 'UNDO'}

    _gen = None

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "idol", None) is not None and job_for(context.scene) is None

    def to_settings(self, context) -> RetargetOpSettings:
        return RetargetOpSettings(build_request(context))

    def _begin(self, context, settings):
        from ..anim.retarget import iter_retarget

        self._settings = settings
        self._gen = iter_retarget(context.scene, settings.request)
        self._state = _running.start(context.scene, StepProgress())

    def _step(self, budget_s: float):
        """Advance the work for about budget_s; returns (action, result) when finished, else None."""
        t_end = time.perf_counter() + budget_s
        while True:
            try:
                stage, f = next(self._gen)
            except StopIteration as stop:
                return stop.value
            self._state.stage, self._state.fraction = stage, f
            if time.perf_counter() > t_end:
                return None

    def run(self, context, settings: RetargetOpSettings) -> set:
        """Blocking path (scripts, background mode, tests)."""
        wm = context.window_manager
        self._begin(context, settings)
        wm.progress_begin(0, 100)
        try:
            out = None
            while out is None:
                out = self._step(0.1)
                wm.progress_update(round(100 * self._state.fraction))
        finally:
            wm.progress_end()
            self._gen.close()
            _running.end(context.scene)
        return self._finish(context, *out)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)

        def start():
            self._begin(context, self.to_settings(context))
            self._modal_begin(context, 0.05)
            return {'RUNNING_MODAL'}

        return self.guarded(context, start)

    def modal(self, context, event):
        if event.type == 'ESC' or self._state.cancelled:
            self._cleanup(context)
            self.report({'WARNING'}, "Bake cancelled; the rig is unchanged")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}

        def step():
            out = self._step(0.08)
            st = self._state
            self._modal_status(context, st.fraction,
                               f"IDOL retarget: {st.stage} ({100 * st.fraction:.0f} %) - Esc to cancel")
            if out is None:
                return {'RUNNING_MODAL'}
            self._cleanup(context)
            result = self._finish(context, *out)
            self._modal_outcome(context, f"IDOL: {self._outcome}")  # stays in the status bar
            return result

        result = self.guarded(context, step)
        if result == {'CANCELLED'}:
            self._cleanup(context)
        return result

    def _cleanup(self, context) -> None:
        if self._gen is not None:
            self._gen.close()  # a half-built action is removed by the bake's own clean-up
        self._modal_end(context)
        _running.end(context.scene)

    def _finish(self, context, action, result) -> set:
        from ..anim.retarget import source_key

        rs = context.scene.idol.retarget
        req = self._settings.request
        if req.bone_map is None:  # detected on the fly: show what was used
            fill_bone_map(rs, result.bone_map, _source_names(context.scene, req), source_key(req))
        self._outcome = (f"{action.name}: {result.num_frames} frames at {result.fps:g} fps, "
                         f"root scale {result.root_scale:.3f}, {len(result.bone_map.mapping)} joints mapped")
        self.report({'INFO'}, self._outcome)
        return {'FINISHED'}


def _source_names(scene, req) -> list:
    from ..anim.retarget import source_rest

    return list(source_rest(scene, req).skeleton.names)


class IDOL_OT_retarget_cancel(CancelJob, bpy.types.Operator):
    """Stop the running bake (the rig stays as it was)"""

    bl_idname = "idol.retarget_cancel"
    bl_label = "Cancel"
    jobs = _running


classes = (IDOL_OT_retarget_detect, IDOL_OT_retarget_bake, IDOL_OT_retarget_cancel)
