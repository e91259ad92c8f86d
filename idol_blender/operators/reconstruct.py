"""IDOL_OT_reconstruct: the sidebar's Reconstruct button.

photo (scene.idol.image) -> idol_core.pipeline.reconstruct in a worker thread (progress bar,
stage text, Esc cancels) -> on the main thread: <name>_rig + <name>_splats built in one
undo step (Ctrl+Z removes them), optionally posed like the photo. A failed or cancelled run
leaves the scene untouched. Avatar files go to //idol_<name>/ next to the saved .blend
(or Blender's temp folder for an unsaved file)."""
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..background import BackgroundJob
from ..errors import AddonError
from ..scene import layout as L
from .base import IDOLOperator
from .modal import CancelJob, ModalProgress, SceneJobs

_jobs: SceneJobs[BackgroundJob] = SceneJobs()
PROP_SOURCE_PHOTOS = "idol_source_photos"  # rig custom property: the avatar's photo names, main photo first
MAX_EXTRA_PHOTOS = 8  # idol_core.limits.MAX_EXTRA_PHOTOS (not imported: idol_core may be missing)


@dataclass(frozen=True)
class ReconstructSettings:
    image_path: str
    name: str
    output_dir: str
    model: str
    body: str
    smplx_dir: str | None
    device: str
    num_gaussians: int
    pose_to_photo: bool
    clothing_layer: bool = True
    extra_paths: tuple[str, ...] = ()  # more photos of the same person (idol_core.fit.multi)


def photo_path(image) -> str:
    """A file on disk with the Image's pixels (its own file, or a PNG copy of packed/generated ones)."""
    path = bpy.path.abspath(image.filepath_raw or image.filepath) if (image.filepath_raw or image.filepath) else ""
    if path and os.path.isfile(path) and not image.packed_file and not image.is_dirty:
        return path
    if not image.has_data and path and not image.packed_file and image.source == 'FILE':
        raise AddonError(f"the photo's file is missing or unreadable: {path}")
    folder = tempfile.mkdtemp(prefix="idol_photo_")
    copy = os.path.join(folder, bpy.path.clean_name(image.name) + ".png")
    try:
        image.save_render(copy)
    except RuntimeError as ex:  # e.g. "does not have any image data"
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
        raise AddonError(f"cannot read the photo '{image.name}': {str(ex).removeprefix('Error: ').strip()}") from None
    return copy


def output_folder(name: str) -> str:
    base = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else bpy.app.tempdir or tempfile.gettempdir()
    return os.path.join(base, f"idol_{bpy.path.clean_name(name)}")


def job_for(scene) -> BackgroundJob | None:
    return _jobs.get(scene)


def build_in_scene(context, settings: ReconstructSettings, result) -> tuple:
    """Main thread: objects from a finished ReconstructResult (on the body it was made for)."""
    from ..scene.build import build_avatar_objects
    from ..scene.pose import smplx_pose_to_pose_bones

    rig, splats = build_avatar_objects(result.avatar, settings.name, context.collection, body=result.body)
    if settings.pose_to_photo:
        smplx_pose_to_pose_bones(rig, result.fit.params.pose_tensor()[0].numpy(), None)
        add_photo_camera(context, rig, result.fit)
    rig[L.PROP_AVATAR_FILE] = result.files.get("avatar.npz", "")
    from idol_core.avatar.sources import source_photos

    rig[PROP_SOURCE_PHOTOS] = [s.name for s in source_photos(result.avatar.meta)]  # the panel lists them
    for obj in context.view_layer.objects.selected:
        obj.select_set(False)
    rig.select_set(True)
    context.view_layer.objects.active = rig
    return rig, splats


def add_photo_camera(context, rig, fit) -> object:
    """A camera object '<rig>_photo_camera' that sees the photo-posed rig as the photo did: the
    fit's focal, principal point, pitch and roll (smplx.json camera_info), relative to the rig
    (the rig carries the pose, not the fit's translation). Not made the scene camera."""
    C = L.conventions()
    w, h = fit.image_size
    w2c = np.asarray(fit.world_to_camera, dtype=np.float64).copy()
    w2c[:3, 3] = w2c[:3, :3] @ np.asarray(fit.params.transl, dtype=np.float64) + w2c[:3, 3]  # rig at the origin
    data = bpy.data.cameras.new(f"{rig.name}_photo_camera")
    lens = C.blender_intrinsics(fit.intrinsics, w, h)
    data.sensor_fit, data.sensor_width, data.lens = 'AUTO', lens["sensor_width"], lens["lens"]
    data.shift_x, data.shift_y = lens["shift_x"], lens["shift_y"]
    cam = bpy.data.objects.new(data.name, data)
    cam.matrix_world = Matrix((rig.matrix_world @ Matrix(C.opencv_to_blender_camera_world(w2c).tolist())))
    cam["idol_photo_size"] = [int(w), int(h)]  # render at this size (or its aspect) to match the photo
    (context.collection or context.scene.collection).objects.link(cam)
    return cam


class IDOL_OT_reconstruct(ModalProgress, IDOLOperator, bpy.types.Operator):
    """Reconstruct an animatable Gaussian avatar from the photo (runs in the background; Esc cancels)"""

    bl_idname = "idol.reconstruct"
    bl_label = "Reconstruct"
    bl_options = {'REGISTER', 'UNDO'}


    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "idol", None)
        return s is not None and s.image is not None and job_for(context.scene) is None

    def to_settings(self, context) -> ReconstructSettings:
        from .. import deps
        from ..preferences import addon_settings

        deps.require()  # one line naming what is missing, before anything imports it
        s, prefs = context.scene.idol, addon_settings(context)
        if s.image is None:
            raise AddonError("pick a photo first")
        name = s.avatar_name.strip() or "avatar"
        extras = [e.image for e in s.extra_photos if e.image is not None]
        if len(extras) > MAX_EXTRA_PHOTOS:
            raise AddonError(f"at most {MAX_EXTRA_PHOTOS} extra photos, got {len(extras)}: remove some")
        if any(e == s.image for e in extras):
            raise AddonError("an extra photo is the main photo itself: pick another photo of the person")
        return ReconstructSettings(
            image_path=photo_path(s.image), name=name, output_dir=output_folder(name),
            model=str(prefs.checkpoint) if prefs.checkpoint else "tiny",
            body="smplx" if prefs.smplx_dir else "free", smplx_dir=str(prefs.smplx_dir) if prefs.smplx_dir else None,
            device=prefs.device, num_gaussians=prefs.num_gaussians, pose_to_photo=s.pose_to_photo,
            clothing_layer=s.clothing_layer, extra_paths=tuple(photo_path(e) for e in extras),
        )

    def _start(self, settings: ReconstructSettings, scene) -> BackgroundJob:
        from idol_core.fit.api import FIT_THREADS
        from idol_core.pipeline.reconstruct import ReconstructOptions, reconstruct

        # fit_threads: the operator's explicit choice (torch's setting is process-wide; only this
        # add-on runs torch in Blender, and only for the fit's few seconds: 4x faster on a busy CPU)
        opts = ReconstructOptions(model=settings.model, body=settings.body, smplx_dir=settings.smplx_dir,
                                  device=settings.device, num_gaussians=settings.num_gaussians,
                                  clothing=settings.clothing_layer, fit_threads=FIT_THREADS)
        job = BackgroundJob(lambda progress: reconstruct(settings.image_path, settings.output_dir, opts, progress,
                                                         extras=settings.extra_paths))
        _jobs.start(scene, job)
        return job.start()

    def run(self, context, settings: ReconstructSettings) -> set:
        """Blocking path (background mode, scripts, tests): same job, waited for."""
        job = self._start(settings, context.scene)
        try:
            job.join()
        finally:
            _jobs.end(context.scene)
        return self._finish(context, settings, job)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)

        def start():
            self._settings = self.to_settings(context)
            self._job = self._start(self._settings, context.scene)
            self._modal_begin(context, 0.2)
            return {'RUNNING_MODAL'}

        return self.guarded(context, start)

    def modal(self, context, event):
        if event.type == 'ESC':
            self._job.cancel()
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        st = self._job.state()
        self._modal_status(context, st.fraction, f"IDOL: {st.stage} ({100 * st.fraction:.0f} %) - Esc to cancel")
        if not st.done:
            return {'RUNNING_MODAL'}
        self._cleanup(context)
        self._outcome = None
        result = self.guarded(context, lambda: self._finish(context, self._settings, self._job))
        self._modal_outcome(context, self._outcome)  # the "done" line stays in the status bar
        return result

    def _cleanup(self, context) -> None:
        self._modal_end(context)
        _jobs.end(context.scene)

    def _finish(self, context, settings: ReconstructSettings, job: BackgroundJob) -> set:
        st = job.state()
        if st.cancelled:
            self.report({'WARNING'}, "Reconstruct cancelled; the scene is unchanged")
            return {'CANCELLED'}
        if st.error is not None:
            raise st.error
        rig, splats = build_in_scene(context, settings, st.result)
        n = st.result.avatar.num_gaussians
        done = (f"{rig.name} + {splats.name}: {n} Gaussians in {st.result.timings['total']:.1f} s "
                f"(files in {Path(settings.output_dir).name})")
        self.report({'INFO'}, done)
        from idol_core.fit.api import attention_warnings

        warnings = attention_warnings(st.result.fit)
        for w in warnings:  # e.g. an implausible fit: say so, not a silent success
            self.report({'WARNING'}, w)
        for name, f in zip(st.result.extra_names, st.result.extra_fits):
            for w in attention_warnings(f):
                self.report({'WARNING'}, f"extra photo {name}: {w}")
        self._outcome = f"IDOL: {done}" + (f" - warning: {warnings[0]}" if warnings else "")
        return {'FINISHED'}


class IDOL_OT_cancel_reconstruct(CancelJob, bpy.types.Operator):
    """Stop the running reconstruction (the scene stays as it was)"""

    bl_idname = "idol.cancel_reconstruct"
    bl_label = "Cancel"
    jobs = _jobs


class IDOL_OT_extra_photo_add(bpy.types.Operator):
    """Add a slot for another photo of the same person (e.g. from behind)"""

    bl_idname = "idol.extra_photo_add"
    bl_label = "Add Extra Photo"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "idol", None)
        return s is not None and len(s.extra_photos) < MAX_EXTRA_PHOTOS and job_for(context.scene) is None

    def execute(self, context):
        s = context.scene.idol
        s.extra_photos.add()
        s.extra_photo_index = len(s.extra_photos) - 1
        return {'FINISHED'}


class IDOL_OT_extra_photo_remove(bpy.types.Operator):
    """Remove this extra photo from the list (the image stays in the file)"""

    bl_idname = "idol.extra_photo_remove"
    bl_label = "Remove Extra Photo"
    bl_options = {'REGISTER', 'UNDO'}

    index: bpy.props.IntProperty(name="Index", default=-1, min=-1)

    @classmethod
    def poll(cls, context):
        s = getattr(context.scene, "idol", None)
        return s is not None and len(s.extra_photos) > 0 and job_for(context.scene) is None

    def execute(self, context):
        s = context.scene.idol
        i = self.index if self.index >= 0 else s.extra_photo_index
        if not 0 <= i < len(s.extra_photos):
            self.report({'ERROR'}, f"no extra photo {i + 1} (the list has {len(s.extra_photos)})")
            return {'CANCELLED'}
        s.extra_photos.remove(i)
        s.extra_photo_index = max(0, min(s.extra_photo_index, len(s.extra_photos) - 1))
        return {'FINISHED'}
