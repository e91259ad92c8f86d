"""IDOL_OT_render_splats: a true Gaussian-splatting render (idol_core's rasterizer) of the
scene's active camera, for the current frame or the scene's frame range.

Per frame, on the main thread: frame_set, read every render-visible splat object posed
(scene.readback.gaussian_arrays: depsgraph positions, idol_core rotations, sRGB colours) and the
camera (OpenCV K from lens/sensor/shift/resolution/pixel aspect, world-to-camera via
conventions.blender_camera_world_to_opencv). In a worker thread (background.BackgroundJob):
rasterise (idol_core.render, SMPL-X world) and write the PNG (atomic). With a window the
operator is modal: progress bar + status text, Esc cancels (after the frame being rasterised).
Results: the Image "IDOL Render" (8-bit sRGB, the last frame rendered) and/or
<folder>/<prefix>####.png. The scene is left as it was except for the Image, which is only
written when every frame succeeded; the current frame is restored after a range.
"""
import os
import tempfile
from dataclasses import dataclass

import bpy
import numpy as np

from ..background import BackgroundJob
from ..errors import AddonError
from .base import IDOLOperator
from .modal import CancelJob, ModalProgress, SceneJobs

IMAGE_NAME = "IDOL Render"
_running: SceneJobs["RenderLoop"] = SceneJobs()


@dataclass(frozen=True)
class RenderSettings:
    frames: tuple[int, ...]
    restore_frame: int | None  # frame to go back to afterwards (ranges)
    to_image: bool
    to_files: bool
    directory: str
    file_prefix: str
    background: str  # 'WHITE' | 'WORLD' | 'TRANSPARENT'
    blocking: bool


@dataclass(frozen=True)
class FrameInput:
    frame: int
    gaussians: object  # idol_core.io.ply.PlyGaussians, SMPL-X frame, sRGB (scene.readback.gaussian_arrays)
    camera: object  # scene.readback.CameraData
    background: tuple[float, float, float]
    transparent: bool
    path: str | None  # PNG to write, or None


@dataclass(frozen=True)
class FrameResult:
    frame: int
    rgb: np.ndarray  # [H, W, 3] sRGB, straight colour where transparent
    alpha: np.ndarray  # [H, W]
    path: str | None


def default_directory() -> str:
    if bpy.data.filepath:
        return "//idol_render/"
    return os.path.join(bpy.app.tempdir or tempfile.gettempdir(), "idol_render") + os.sep


def frame_path(directory: str, prefix: str, frame: int) -> str:
    return os.path.join(directory, f"{prefix}{frame:04d}.png")


def prepare_frame(context, settings: RenderSettings, frame: int) -> FrameInput:
    """Main thread: the posed Gaussians of all render-visible avatars and the camera, now."""
    from idol_core.io.ply import PlyGaussians

    from ..scene.readback import gaussian_arrays, render_objects, scene_camera, world_color_srgb

    scene = context.scene
    dg = context.evaluated_depsgraph_get()
    objs = render_objects(context)
    if not objs:
        raise AddonError("no visible IDOL splat object to render")
    g = PlyGaussians.cat([gaussian_arrays(dg, o, posed=True, frame="SMPLX") for o in objs])
    cam = scene_camera(scene, dg)
    bg = {"WHITE": (1.0, 1.0, 1.0), "TRANSPARENT": (0.0, 0.0, 0.0)}.get(settings.background)
    if bg is None:
        bg = world_color_srgb(scene)
    path = frame_path(settings.directory, settings.file_prefix, frame) if settings.to_files else None
    return FrameInput(frame, g, cam, bg, settings.background == "TRANSPARENT", path)


def rasterize(inp: FrameInput, progress=None) -> FrameResult:
    """Worker thread (no bpy): idol_core render + the PNG file."""
    import torch

    from idol_core.io.images import write_image
    from idol_core.render import Camera, GaussianSet, render

    if progress is not None:
        progress(f"frame {inp.frame}: rasterising {len(inp.gaussians)} Gaussians", 0.0)
    g = GaussianSet.from_arrays(inp.gaussians)
    c = inp.camera
    cam = Camera(torch.as_tensor(c.K, dtype=torch.float32), torch.as_tensor(c.world_to_camera, dtype=torch.float32),
                 c.width, c.height, near=c.near, far=c.far)
    with torch.no_grad():
        out = render(g, cam, background=inp.background)
    rgb = out.image.clamp(0, 1).numpy().astype(np.float32)
    alpha = out.alpha.clamp(0, 1).numpy().astype(np.float32)
    if inp.transparent:  # premultiplied over black -> straight colour
        rgb = np.where(alpha[..., None] > 1e-6, rgb / np.maximum(alpha[..., None], 1e-6), 0.0).clip(0, 1)
    else:
        alpha = np.ones_like(alpha)
    if inp.path:
        if progress is not None:
            progress(f"frame {inp.frame}: writing {os.path.basename(inp.path)}", 0.9)
        write_image(inp.path, rgb, alpha if inp.transparent else None)
    return FrameResult(inp.frame, rgb, alpha, inp.path)


def store_image(result: FrameResult) -> bpy.types.Image:
    """The Image "IDOL Render" holding `result` (8-bit sRGB RGBA, straight alpha)."""
    h, w = result.alpha.shape
    img = bpy.data.images.get(IMAGE_NAME)
    if img is not None and (img.source != 'GENERATED' or img.is_float):
        img.name = IMAGE_NAME + ".old"  # a user's image took the name: leave it alone
        img = None
    if img is None:
        img = bpy.data.images.new(IMAGE_NAME, w, h, alpha=True, float_buffer=False)
    elif tuple(img.size) != (w, h):
        img.scale(w, h)
    px = np.concatenate([result.rgb, result.alpha[..., None]], -1)[::-1]  # Blender rows go bottom-up
    img.pixels.foreach_set(np.ascontiguousarray(px, dtype=np.float32).ravel())
    img.update()
    img["idol_frame"] = result.frame
    return img


class RenderLoop:
    """The frame loop of one render, without bpy.types: the operator's modal() calls step() on
    a timer (each frame: frame_set + read on the main thread, rasterise + write in a worker);
    run_blocking() does the same in the foreground."""

    def __init__(self, settings: RenderSettings):
        self.settings = settings
        self.results: list[FrameResult] = []
        self.index = 0
        self.job: BackgroundJob | None = None
        self.cancelled = False
        self.stage = "starting"
        self.fraction = 0.0  # of the current frame

    @property
    def total_fraction(self) -> float:
        return min(1.0, (self.index + self.fraction) / len(self.settings.frames))

    def cancel(self) -> None:
        """Stop after the frame being rasterised (the rasteriser itself cannot be interrupted)."""
        self.cancelled = True
        if self.job is not None:
            self.job.cancel()

    def _prepare(self, context, frame: int) -> FrameInput:
        scene = context.scene
        if scene.frame_current != frame or self.settings.restore_frame is not None:
            scene.frame_set(frame)
        return prepare_frame(context, self.settings, frame)

    def restore(self, context) -> None:
        f = self.settings.restore_frame
        if f is not None and context.scene.frame_current != f:
            context.scene.frame_set(f)

    def run_blocking(self, context) -> None:
        try:
            for frame in self.settings.frames:
                self.results.append(rasterize(self._prepare(context, frame)))
                self.index += 1
        finally:
            self.restore(context)

    def step(self, context) -> str:
        """'RUNNING', 'DONE' or 'CANCELLED' (frame restored for both); raises the frame's error
        (frame restored)."""
        try:
            if self.job is not None:
                st = self.job.state()
                self.stage, self.fraction = st.stage, st.fraction
                if not st.done:
                    return 'RUNNING'
                self.job = None
                if st.error is not None:
                    raise st.error
                if not st.cancelled:
                    self.results.append(st.result)
                    self.index += 1
                    self.fraction = 0.0
            if self.cancelled or self.index >= len(self.settings.frames):
                self.restore(context)
                return 'CANCELLED' if self.cancelled else 'DONE'
            inp = self._prepare(context, self.settings.frames[self.index])
            self.job = BackgroundJob(lambda progress: rasterize(inp, progress), name="idol-render").start()
            self.stage = f"frame {inp.frame}"
            return 'RUNNING'
        except BaseException:
            self.restore(context)
            raise

    def deliver(self, context) -> str:
        """After 'DONE': the Image (the last frame) and a one-line summary."""
        s, res = self.settings, self.results
        where = []
        if s.to_image:
            img = store_image(res[-1])
            where.append(f"Image '{img.name}'")
            for area in (context.screen.areas if context.screen else ()):
                if area.type == 'IMAGE_EDITOR':
                    area.spaces.active.image = img
                    area.tag_redraw()
        if s.to_files:
            where.append(res[0].path if len(res) == 1 else os.path.join(s.directory, f"{s.file_prefix}####.png"))
        h, w = res[-1].alpha.shape
        return f"Rendered {len(res)} frame(s) at {w} x {h} to {' and '.join(where)}"


def running_render(scene) -> RenderLoop | None:
    return _running.get(scene)


class IDOL_OT_render_splats(ModalProgress, IDOLOperator, bpy.types.Operator):
    """Render the IDOL avatars as Gaussian splats (idol_core's rasterizer) from the active camera,
    to the Image "IDOL Render" and/or PNG files (Esc cancels)"""

    bl_idname = "idol.render_splats"
    bl_label = "Render Splats"
    bl_options = {'REGISTER'}

    frames: bpy.props.EnumProperty(
        name="Frames", items=[('CURRENT', "Current Frame", "Render the current frame"),
                              ('RANGE', "Frame Range", "Render the scene's frame range (Start..End)")],
        default='CURRENT')
    to_image: bpy.props.BoolProperty(name="To Image", default=True,
                                     description=f"Show the result in the Image '{IMAGE_NAME}' (the last frame)")
    to_files: bpy.props.BoolProperty(name="To Files", default=False,
                                     description="Write <folder>/<prefix>####.png for every frame")
    directory: bpy.props.StringProperty(name="Folder", subtype='DIR_PATH', default="//idol_render/",
                                        description="Folder of the PNG files (// = next to the .blend)")
    file_prefix: bpy.props.StringProperty(name="Prefix", default="splats_", description="File names: <prefix>####.png")
    background: bpy.props.EnumProperty(
        name="Background", items=[('WHITE', "White", "White, as idol_core renders"),
                                  ('WORLD', "World", "The world's background colour"),
                                  ('TRANSPARENT', "Transparent", "Alpha channel; PNGs with straight alpha")],
        default='WHITE')
    blocking: bpy.props.BoolProperty(name="Wait", default=False, options={'HIDDEN', 'SKIP_SAVE'},
                                     description="Render in the foreground (scripts); default with no window")


    @classmethod
    def poll(cls, context):
        return context.scene is not None and running_render(context.scene) is None

    def to_settings(self, context) -> RenderSettings:
        scene = context.scene
        if not (self.to_image or self.to_files):
            raise AddonError("choose To Image and/or To Files")
        directory = self.directory or default_directory()
        if directory.startswith("//") and not bpy.data.filepath:
            directory = default_directory() if directory == "//idol_render/" else \
                os.path.join(bpy.app.tempdir or tempfile.gettempdir(), directory[2:])
        directory = bpy.path.abspath(directory)
        if self.frames == 'RANGE':
            if scene.frame_end < scene.frame_start:
                raise AddonError("the frame range is empty (End < Start)")
            frames = tuple(range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step)))
            restore = scene.frame_current
        else:
            frames, restore = (scene.frame_current,), None
        prefix = bpy.path.clean_name(self.file_prefix) if self.file_prefix else ""
        if self.to_files:  # before any frame: a folder under a file, a folder we cannot write in: one line
            from idol_core.io.atomic import check_output_file

            check_output_file(frame_path(directory, prefix, frames[0]), what="rendered frame")
        return RenderSettings(frames, restore, bool(self.to_image), bool(self.to_files), directory,
                              prefix, self.background, bool(self.blocking))

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        col = self.layout.column()
        col.use_property_split = True
        col.prop(self, "frames")
        col.prop(self, "background")
        col.prop(self, "to_image")
        col.prop(self, "to_files")
        sub = col.column()
        sub.enabled = self.to_files
        sub.prop(self, "directory")
        sub.prop(self, "file_prefix")

    # ------------------------------------------------------------------ the two drivers

    def run(self, context, settings: RenderSettings) -> set:
        loop = RenderLoop(settings)
        if settings.blocking or bpy.app.background or context.window is None:
            loop.run_blocking(context)
            self.report({'INFO'}, loop.deliver(context))
            return {'FINISHED'}
        self._loop = loop
        self._modal_begin(context, 0.1)
        _running.start(context.scene, loop)
        self._status(context)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC' and event.value == 'PRESS':
            self._loop.cancel()
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        return self.guarded(context, lambda: self._step(context))

    def _step(self, context) -> set:
        loop = self._loop
        try:
            state = loop.step(context)
        except BaseException:
            self._cleanup(context)
            raise
        if state == 'RUNNING':
            self._status(context)
            return {'RUNNING_MODAL'}
        self._cleanup(context)
        if state == 'CANCELLED':
            done, n = len(loop.results), len(loop.settings.frames)
            self.report({'WARNING'}, f"Render Splats cancelled after {done} of {n} frame(s)"
                        + ("; the files written are kept" if loop.settings.to_files and done else ""))
            return {'CANCELLED'}
        done = loop.deliver(context)
        self.report({'INFO'}, done)
        self._modal_outcome(context, f"IDOL: {done}")  # stays in the status bar
        return {'FINISHED'}

    def cancel(self, context):  # the window manager stops the operator (file closed, Blender quits)
        loop = getattr(self, "_loop", None)
        if loop is not None:
            loop.cancel()
        if self._timer is not None:
            self._cleanup(context)

    def _status(self, context) -> None:
        loop = self._loop
        n, total = len(loop.settings.frames), loop.total_fraction
        self._modal_status(context, total, f"IDOL Render Splats: {loop.stage} ({min(loop.index + 1, n)}/{n}, "
                                           f"{100 * total:.0f} %) - Esc to cancel")

    def _cleanup(self, context) -> None:
        self._modal_end(context)
        _running.end(context.scene)


class IDOL_OT_cancel_render_splats(CancelJob, bpy.types.Operator):
    """Stop the running Render Splats after the frame being rasterised"""

    bl_idname = "idol.cancel_render_splats"
    bl_label = "Cancel Render"
    jobs = _running


classes = (IDOL_OT_render_splats, IDOL_OT_cancel_render_splats)
