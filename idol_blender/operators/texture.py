"""The avatar's colours as a UV colour map, for painting.

IDOL_OT_export_texture: every Gaussian has a UV coordinate on the body's UV layout (avatar
file `uv`, v up; kept on the mesh as the point attribute "idol_uv" from then on). Its sRGB
colour is written into the texel it falls in (texels with several Gaussians take their mean),
and every other texel takes the colour of the nearest filled texel (Euclidean nearest fill,
scipy's distance transform), so painting anywhere near a Gaussian's texel reaches it. Saved as
an 8-bit sRGB PNG (atomic) and loaded as an Image: paint it in the Image Editor's Paint mode
(or any program, then Image > Reload).
IDOL_OT_apply_texture: samples the (edited) Image at each Gaussian's UV (nearest texel, the
same mapping) and writes the colour attribute (scene-linear).
"""
import os
import tempfile
from dataclasses import dataclass

import bpy
import numpy as np

from ..errors import AddonError
from .base import IDOLOperator

ATTR_UV = "idol_uv"  # FLOAT2 point attribute: each Gaussian's UV (probes: 0)
PROP_TEXTURE = "idol_texture"  # on the splat object: the exported Image


def bake_uv_colors(uv: np.ndarray, colors: np.ndarray, size: int) -> np.ndarray:
    """[size, size, 3] colour map, rows bottom-up (Blender's pixel order); idol_core bakes it."""
    from idol_core.avatar.texture import bake_uv_colors as bake

    return bake(uv, colors, size)[::-1]


def sample_uv_colors(pixels: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """pixels [H, W, C] rows bottom-up (Blender) -> [N, C] at each UV's texel."""
    from idol_core.avatar.texture import sample_uv_colors as sample

    return sample(pixels[::-1], uv)


def read_uv(splats, avatar_path: str | None) -> np.ndarray:
    """[N, 2] the Gaussians' UVs: the mesh attribute, else the avatar file's (count checked)."""
    from ..scene.splats import num_gaussians

    n = num_gaussians(splats)
    attr = splats.data.attributes.get(ATTR_UV)
    if attr is not None and attr.data_type == 'FLOAT2' and attr.domain == 'POINT':
        out = np.empty(len(attr.data) * 2, dtype=np.float32)
        attr.data.foreach_get("vector", out)
        return out.reshape(-1, 2)[:n].astype(np.float64)
    if not avatar_path:
        raise AddonError(f"{splats.name} has no UVs ({ATTR_UV}) and its rig no avatar file")
    from idol_core.avatar.avatar import load_avatar

    avatar = load_avatar(avatar_path)
    if avatar.num_gaussians != n:
        raise AddonError(f"{splats.name} has {n} Gaussians, its avatar file {avatar.num_gaussians}: "
                        "cannot match their UVs")
    return np.asarray(avatar.uv, dtype=np.float64)


def write_uv(splats, uv: np.ndarray) -> None:
    mesh = splats.data
    full = np.zeros((len(mesh.vertices), 2), dtype=np.float32)
    full[:len(uv)] = uv
    attr = mesh.attributes.get(ATTR_UV) or mesh.attributes.new(ATTR_UV, 'FLOAT2', 'POINT')
    attr.data.foreach_set("vector", full.ravel())


def _avatar_path_or_none(rig) -> str | None:
    from .shape import PROP_AVATAR_FILE

    path = str(rig.get(PROP_AVATAR_FILE, "") or "") if rig is not None else ""
    return bpy.path.abspath(path) if path else None


def default_texture_path(splats) -> str:
    name = bpy.path.clean_name(str(splats.get("idol_avatar", splats.name)))
    if bpy.data.filepath:
        return bpy.path.abspath(f"//idol_{name}_texture.png")
    return os.path.join(bpy.app.tempdir or tempfile.gettempdir(), f"idol_{name}_texture.png")


@dataclass(frozen=True)
class ExportTextureSettings:
    splats: str
    filepath: str
    size: int
    avatar_file: str | None


class IDOL_OT_export_texture(IDOLOperator, bpy.types.Operator):
    """Bake the splat colours into a UV colour map (PNG) and open it as an Image to paint"""

    bl_idname = "idol.export_texture"
    bl_label = "Export Texture"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: bpy.props.StringProperty(name="File", subtype='FILE_PATH', default="",
                                       description="PNG to write (empty: idol_<name>_texture.png next to the .blend)")
    size: bpy.props.IntProperty(name="Size", default=1024, min=64, max=8192, description="Width and height in pixels")

    def to_settings(self, context) -> ExportTextureSettings:
        from ..scene.readback import active_avatar

        rig, splats = active_avatar(context)
        path = bpy.path.abspath(self.filepath) if self.filepath else default_texture_path(splats)
        if not path.lower().endswith(".png"):
            path += ".png"
        from idol_core.io.atomic import check_output_file

        check_output_file(path, what="texture file")  # before the bake: one line, the scene untouched
        return ExportTextureSettings(splats.name, path, int(self.size), _avatar_path_or_none(rig))

    def run(self, context, settings: ExportTextureSettings) -> set:
        from idol_core.io.images import linear_to_srgb, write_image

        from ..scene import layout as L
        from ..scene.splats import num_gaussians, read_attribute

        splats = bpy.data.objects[settings.splats]
        uv = read_uv(splats, settings.avatar_file)
        n = num_gaussians(splats)
        colors = np.clip(linear_to_srgb(read_attribute(splats.data, L.ATTR_COLOR, 4, n)[:, :3]), 0, 1)
        img = bake_uv_colors(uv, colors, settings.size)
        write_image(settings.filepath, img[::-1])  # files go top-down
        # The file is written: from here on only cheap scene edits.
        if ATTR_UV not in splats.data.attributes:
            write_uv(splats, uv)
        image = next((im for im in bpy.data.images if im.filepath and
                      os.path.normpath(bpy.path.abspath(im.filepath)) == os.path.normpath(settings.filepath)), None)
        if image is None:
            image = bpy.data.images.load(settings.filepath)
        else:
            image.reload()
        image.colorspace_settings.name = 'sRGB'
        image["idol_avatar"] = str(splats.get("idol_avatar", ""))
        splats[PROP_TEXTURE] = image
        for area in (context.screen.areas if context.screen else ()):
            if area.type == 'IMAGE_EDITOR':
                area.spaces.active.image = image
        self.report({'INFO'}, f"Texture {settings.size} x {settings.size} -> {settings.filepath} (Image '{image.name}')")
        return {'FINISHED'}


@dataclass(frozen=True)
class ApplyTextureSettings:
    splats: str
    image: str
    avatar_file: str | None


class IDOL_OT_apply_texture(IDOLOperator, bpy.types.Operator):
    """Take the splat colours from the (painted) UV colour map"""

    bl_idname = "idol.apply_texture"
    bl_label = "Apply Texture"
    bl_options = {'REGISTER', 'UNDO'}

    image: bpy.props.StringProperty(name="Image", default="",
                                    description="Image to read (empty: the one Export Texture made for this avatar)")

    def to_settings(self, context) -> ApplyTextureSettings:
        from ..scene.readback import active_avatar

        rig, splats = active_avatar(context)
        name = self.image
        if not name:
            image = splats.get(PROP_TEXTURE)
            if image is None or not isinstance(image, bpy.types.Image):
                raise AddonError(f"{splats.name} has no exported texture: Export Texture first (or name an Image)")
            name = image.name
        if name not in bpy.data.images:
            raise AddonError(f"no Image named '{name}'")
        return ApplyTextureSettings(splats.name, name, _avatar_path_or_none(rig))

    def run(self, context, settings: ApplyTextureSettings) -> set:
        from idol_core.io.images import linear_to_srgb, srgb_to_linear

        from ..scene import layout as L
        from ..scene.splats import num_gaussians, read_attribute

        splats, image = bpy.data.objects[settings.splats], bpy.data.images[settings.image]
        w, h = image.size[:]
        if w < 1 or h < 1 or len(image.pixels) != w * h * image.channels:
            raise AddonError(f"Image '{image.name}' has no pixels (file missing?)")
        uv = read_uv(splats, settings.avatar_file)
        px = np.empty(w * h * image.channels, dtype=np.float32)
        image.pixels.foreach_get(px)
        px = px.reshape(h, w, image.channels).astype(np.float64)
        if image.channels < 3:
            px = np.repeat(px[..., :1], 3, axis=-1)
        rgb = sample_uv_colors(px[..., :3], uv)
        # Byte images hold sRGB-encoded values; float buffers are scene-linear already.
        linear = np.clip(rgb, 0, None) if image.is_float else srgb_to_linear(np.clip(rgb, 0, 1))
        mesh, n = splats.data, num_gaussians(splats)
        cols = read_attribute(mesh, L.ATTR_COLOR, 4)
        cols[:n, :3] = linear
        mesh.attributes[L.ATTR_COLOR].data.foreach_set("color", cols.astype(np.float32).ravel())
        if ATTR_UV not in mesh.attributes:
            write_uv(splats, uv)
        mesh.update()
        splats.color = (*np.clip(linear_to_srgb(linear).mean(0), 0, 1), 1.0)  # Workbench 'OBJECT' colour
        self.report({'INFO'}, f"{splats.name}: {n} Gaussian colours from '{image.name}'")
        return {'FINISHED'}


classes = (IDOL_OT_export_texture, IDOL_OT_apply_texture)
