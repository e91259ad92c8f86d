"""IDOL_OT_export_ply: the active avatar as a standard 3D Gaussian Splatting .ply
(idol_core.io.ply.write_ply: x y z, f_dc, logit opacity, log scales, wxyz rotation; atomic).

What: the current posed frame, the scene's frame range (one file per frame:
<name>_0001.ply, ...), or the canonical Gaussians (the shaped rest pose stored in the mesh).
Frame: SMPL-X (y up, what idol_core and most splat viewers expect; default) or Blender (z up).
Posed Gaussians are read as Render Splats reads them (scene.readback.gaussian_arrays).
Also in File > Export as "IDOL Gaussians (.ply)".
"""
import os
from dataclasses import dataclass

import bpy
from bpy_extras.io_utils import ExportHelper

from ..errors import AddonError
from .base import IDOLOperator


@dataclass(frozen=True)
class ExportSettings:
    filepath: str
    what: str  # 'CURRENT' | 'RANGE' | 'CANONICAL'
    frame_space: str  # 'SMPLX' | 'BLENDER'
    splats: str  # object name
    frames: tuple[int, ...]
    restore_frame: int


def range_path(filepath: str, frame: int) -> str:
    """name.ply -> name_0001.ply"""
    stem, ext = os.path.splitext(filepath)
    return f"{stem}_{frame:04d}{ext or '.ply'}"


class IDOL_OT_export_ply(IDOLOperator, bpy.types.Operator, ExportHelper):
    """Export the active IDOL avatar's Gaussians as a standard 3D Gaussian Splatting .ply"""

    bl_idname = "idol.export_ply"
    bl_label = "Export IDOL Gaussians"
    bl_options = {'REGISTER'}

    filename_ext = ".ply"
    filter_glob: bpy.props.StringProperty(default="*.ply", options={'HIDDEN'})
    what: bpy.props.EnumProperty(
        name="Export", items=[('CURRENT', "Current Frame", "The Gaussians posed as in the current frame"),
                              ('RANGE', "Frame Range", "One file per frame of the scene's range: <name>_0001.ply, ..."),
                              ('CANONICAL', "Canonical", "The rest (T-pose) Gaussians, the avatar's own shape")],
        default='CURRENT')
    frame_space: bpy.props.EnumProperty(
        name="Axes", items=[('SMPLX', "SMPL-X (Y up)", "idol_core's frame; what splat viewers expect"),
                            ('BLENDER', "Blender (Z up)", "Blender's world axes")],
        default='SMPLX')

    def to_settings(self, context) -> ExportSettings:
        from ..scene.readback import active_avatar

        _, splats = active_avatar(context)
        path = bpy.path.abspath(self.filepath)
        if not path or os.path.isdir(path):
            raise AddonError("choose a .ply file name")
        if not path.lower().endswith(".ply"):
            path += ".ply"
        scene = context.scene
        if self.what == 'RANGE':
            if scene.frame_end < scene.frame_start:
                raise AddonError("the frame range is empty (End < Start)")
            frames = tuple(range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step)))
        else:
            frames = (scene.frame_current,)
        from idol_core.io.atomic import check_output_file

        # before any work: not under a file, its folder writable (one line, the scene untouched)
        check_output_file(range_path(path, frames[0]) if self.what == 'RANGE' else path, what=".ply file")
        return ExportSettings(path, self.what, self.frame_space, splats.name, frames, scene.frame_current)

    def invoke(self, context, event):
        if not self.filepath:
            try:
                from ..scene.readback import active_avatar

                name = active_avatar(context)[1].get("idol_avatar", "avatar")
            except AddonError:
                name = "avatar"
            base = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else ""
            self.filepath = os.path.join(base, bpy.path.clean_name(str(name)) + ".ply")
        return ExportHelper.invoke(self, context, event)

    def draw(self, context):
        col = self.layout.column()
        col.use_property_split = True
        col.prop(self, "what")
        col.prop(self, "frame_space")

    def run(self, context, settings: ExportSettings) -> set:
        from idol_core.io.ply import write_ply

        from ..scene.readback import gaussian_arrays

        splats = bpy.data.objects[settings.splats]
        scene, wm = context.scene, context.window_manager
        if settings.what == 'CANONICAL':
            g = gaussian_arrays(None, splats, posed=False, frame=settings.frame_space)
            write_ply(settings.filepath, g)
            self.report({'INFO'}, f"{len(g)} canonical Gaussians -> {settings.filepath}")
            return {'FINISHED'}
        written = []
        wm.progress_begin(0, len(settings.frames))
        try:
            for i, frame in enumerate(settings.frames):
                if settings.what == 'RANGE':
                    scene.frame_set(frame)
                g = gaussian_arrays(context.evaluated_depsgraph_get(), splats, posed=True, frame=settings.frame_space)
                path = range_path(settings.filepath, frame) if settings.what == 'RANGE' else settings.filepath
                write_ply(path, g)
                written.append(path)
                wm.progress_update(i + 1)
        finally:
            wm.progress_end()
            if scene.frame_current != settings.restore_frame:
                scene.frame_set(settings.restore_frame)
        what = written[0] if len(written) == 1 else f"{len(written)} files {os.path.basename(written[0])} .. " \
                                                    f"{os.path.basename(written[-1])}"
        self.report({'INFO'}, f"{len(g)} Gaussians -> {what}")
        return {'FINISHED'}


def menu_export(self, context):
    self.layout.operator(IDOL_OT_export_ply.bl_idname, text="IDOL Gaussians (.ply)")


def register_menu() -> None:
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister_menu() -> None:
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)


classes = (IDOL_OT_export_ply,)
