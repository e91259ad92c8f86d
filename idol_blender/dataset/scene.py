"""The Blender render scene of the dataset runner: one subject mesh (replaced per subject), its
texture and material, lighting per recipe, one camera moved round the HuGe100K ring, film
transparent (the white background is composited afterwards, so the alpha is the mask).

Renderers:
- "workbench": textured studio lighting in world space (consistent across views), shadows and
  world-space cavity, specular off; anti-aliased by supersampling. Fast (OpenGL, software GL here).
- "cycles": Principled BSDF, a sun (key light) + white world (ambient), few samples +
  OpenImageDenoise; on a GPU when Cycles finds one (cycles_device), else the CPU.
"""
from __future__ import annotations

import math
from pathlib import Path

import bpy
import mathutils
import numpy as np

from idol_core import conventions as C
from idol_core.data.cameras import CameraRing
from idol_core.data.synthetic import Lighting

RENDERERS = ("workbench", "cycles")
_OBJ = "idol_dataset_subject"


def reset_scene() -> bpy.types.Scene:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


class RenderScene:
    """A scene that renders one subject at a time round a camera ring."""

    def __init__(self, ring: CameraRing, renderer: str = "workbench", samples: int = 8, reset: bool = True,
                 workbench_aa: str = "OFF"):
        if renderer not in RENDERERS:
            raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
        self.scene = reset_scene() if reset else bpy.context.scene
        self.ring = ring
        self.renderer = renderer
        sc = self.scene
        r = sc.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = ring.width, ring.height, 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        r.film_transparent = True
        r.use_motion_blur = False
        r.image_settings.file_format = "PNG"
        r.image_settings.color_mode = "RGBA"
        r.image_settings.color_depth = "8"
        r.image_settings.compression = 0  # raw frames are read back at once: no time on zlib
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.exposure = 0.0
        sc.view_settings.gamma = 1.0
        if sc.world is None:
            sc.world = bpy.data.worlds.new("idol_dataset_world")
        # one camera per ring view, bound to frames 1..V by timeline markers, so one animation
        # render does all views (Blender keeps its draw / BVH data between frames: ~30 % faster
        # than one render call per view)
        self.cameras = []
        for v in range(ring.num_views):
            cam_data = bpy.data.cameras.new(f"idol_dataset_camera_{v:03d}")
            cam_data.clip_start, cam_data.clip_end = 0.01, 100.0
            cam = bpy.data.objects.new(f"idol_dataset_camera_{v:03d}", cam_data)
            sc.collection.objects.link(cam)
            self._place_camera(cam, v)
            marker = sc.timeline_markers.new(f"view_{v:03d}", frame=v + 1)
            marker.camera = cam
            self.cameras.append(cam)
        sc.frame_start, sc.frame_end, sc.frame_step = 1, ring.num_views, 1
        sc.camera = self.cameras[0]
        self.sun = None
        if renderer == "workbench":
            self._setup_workbench(workbench_aa)
        else:
            self._setup_cycles(samples)
        self.obj: bpy.types.Object | None = None
        self.image: bpy.types.Image | None = None
        self.material = self._make_material()

    # ------------------------------------------------------------------ renderers
    def _setup_workbench(self, aa: str) -> None:
        """aa: Workbench's render_aa ("OFF", "FXAA", "5", "8", ...). Its multi-sample AA re-renders
        the scene (with shadows) per sample; supersampling (render larger, box-filter down) is
        cheaper here for the same quality, so the runner renders 2x with AA off."""
        sc = self.scene
        sc.render.engine = "BLENDER_WORKBENCH"
        sc.display.render_aa = aa
        sh = sc.display.shading
        sh.light = "STUDIO"
        sh.color_type = "TEXTURE"
        sh.use_world_space_lighting = True
        sh.show_specular_highlight = False
        sh.show_shadows = True
        sh.show_cavity = True
        sh.cavity_type = "WORLD"
        sh.show_object_outline = False
        sh.show_backface_culling = False

    def _setup_cycles(self, samples: int) -> None:
        sc = self.scene
        sc.render.engine = "CYCLES"
        cy = sc.cycles
        self.device = cycles_device()
        cy.device = self.device
        cy.samples = int(samples)
        cy.use_adaptive_sampling = False
        cy.use_denoising = True
        cy.denoiser = "OPENIMAGEDENOISE"
        cy.denoising_prefilter = "FAST"
        cy.denoising_quality = "FAST"
        cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces = 3, 2, 1
        cy.transmission_bounces = cy.volume_bounces = cy.transparent_max_bounces = 0
        cy.caustics_reflective = cy.caustics_refractive = False
        sc.render.use_persistent_data = True
        self.sun = bpy.data.objects.new("idol_dataset_sun", bpy.data.lights.new("idol_dataset_sun", "SUN"))
        sc.collection.objects.link(self.sun)
        self.sun.data.angle = math.radians(8.0)
        w = sc.world
        if w.node_tree is None:
            w.use_nodes = True
        self._world_bg = w.node_tree.nodes.get("Background") or w.node_tree.nodes.new("ShaderNodeBackground")
        out = next((n for n in w.node_tree.nodes if n.type == "OUTPUT_WORLD"), None) or w.node_tree.nodes.new("ShaderNodeOutputWorld")
        w.node_tree.links.new(self._world_bg.outputs[0], out.inputs[0])

    def _make_material(self) -> bpy.types.Material:
        mat = bpy.data.materials.new("idol_dataset_skin")
        if mat.node_tree is None:  # Blender < 5 (5.x materials always have nodes)
            mat.use_nodes = True
        nt = mat.node_tree
        bsdf = nt.nodes.get("Principled BSDF")
        bsdf.inputs["Roughness"].default_value = 0.75
        for key in ("Specular IOR Level", "Specular"):
            if key in bsdf.inputs:
                bsdf.inputs[key].default_value = 0.25
                break
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.interpolation = "Linear"
        nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        nt.nodes.active = tex  # Workbench's TEXTURE colour uses the active image node
        self._tex_node = tex
        mat.roughness = 0.75
        mat.metallic = 0.0
        return mat

    # ------------------------------------------------------------------ subject
    def set_mesh(self, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray, faces_uv: np.ndarray) -> bpy.types.Object:
        """Vertices [V, 3] in the SMPL-X world (converted to Blender's here); the topology is
        kept while it stays the same."""
        vb = C.points_smplx_to_blender(np.asarray(vertices, np.float64)).astype(np.float32)
        same = self.obj is not None and len(self.obj.data.vertices) == len(vb) and len(self.obj.data.polygons) == len(faces)
        if same:
            mesh = self.obj.data
            mesh.vertices.foreach_set("co", vb.ravel())
            mesh.update()
            return self.obj
        if self.obj is not None:
            old = self.obj.data
            bpy.data.objects.remove(self.obj)
            bpy.data.meshes.remove(old)
        mesh = bpy.data.meshes.new(_OBJ)
        mesh.from_pydata(vb.tolist(), [], np.asarray(faces, np.int64).tolist())
        layer = mesh.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.asarray(uv, np.float32)[np.asarray(faces_uv).reshape(-1)].ravel())
        mesh.shade_smooth()
        mesh.materials.append(self.material)
        mesh.update()
        self.obj = bpy.data.objects.new(_OBJ, mesh)
        self.scene.collection.objects.link(self.obj)
        return self.obj

    def set_texture(self, texture: np.ndarray) -> None:
        """[S, S, 3] float sRGB texture, row 0 at the top (flipped for Blender here)."""
        t = np.asarray(texture, np.float32)
        h, w = t.shape[:2]
        if self.image is not None:
            bpy.data.images.remove(self.image)
        img = bpy.data.images.new("idol_dataset_texture", w, h, alpha=False, float_buffer=False)
        img.colorspace_settings.name = "sRGB"
        rgba = np.concatenate([t[::-1], np.ones((h, w, 1), np.float32)], -1)
        img.pixels.foreach_set(rgba.ravel())
        img.update()
        img.pack()
        self.image = img
        self._tex_node.image = img

    def set_lighting(self, light: Lighting) -> None:
        sc = self.scene
        if self.renderer == "workbench":
            sh = sc.display.shading
            names = {s.name for s in bpy.context.preferences.studio_lights if s.type == "STUDIO"}
            sh.studio_light = light.studio_light if light.studio_light in names else sorted(names)[0]
            sh.studiolight_rotate_z = math.radians(light.studio_rotation_deg)
            sh.studiolight_intensity = 1.15 * float(light.ambient)
            sh.shadow_intensity = float(light.shadow)
            sh.cavity_ridge_factor = float(light.cavity)
            sh.cavity_valley_factor = float(light.cavity)
            sc.display.light_direction = tuple(_light_vector(light, camera_space=True))
            sc.display.shadow_shift = 0.1
            sc.display.shadow_focus = 0.4
        else:
            self._world_bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
            self._world_bg.inputs["Strength"].default_value = 0.55 * float(light.ambient)
            d = _light_vector(light, camera_space=False)  # Blender world, towards the light
            self.sun.rotation_mode = "QUATERNION"
            self.sun.rotation_quaternion = _quat_from_z(d)
            self.sun.data.energy = 3.2 * float(light.key_strength)
            self.sun.data.color = light.colour()

    # ------------------------------------------------------------------ rendering
    def _place_camera(self, cam: bpy.types.Object, view: int) -> None:
        m = C.opencv_to_blender_camera_world(self.ring.world_to_camera[view])
        cam.matrix_world = mathutils.Matrix(m.tolist())  # rows (a plain nested list would be read as columns)
        b = C.blender_intrinsics(self.ring.K(view), self.ring.width, self.ring.height)
        cam.data.sensor_fit = "AUTO"
        cam.data.sensor_width = b["sensor_width"]
        cam.data.lens = b["lens"]
        cam.data.shift_x, cam.data.shift_y = b["shift_x"], b["shift_y"]

    def render_view(self, view: int, path: Path) -> Path:
        """Render one ring view to an RGBA PNG (transparent background)."""
        self.scene.frame_set(view + 1)
        self.scene.camera = self.cameras[view]
        self.scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        return Path(path)

    def render_all(self, folder: Path) -> list[Path]:
        """Render every ring view (one animation render) to folder/0001.png ... (RGBA)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.scene.render.filepath = str(folder / "####")
        self.scene.render.use_file_extension = True
        bpy.ops.render.render(animation=True)
        paths = [folder / f"{v + 1:04d}.png" for v in range(self.ring.num_views)]
        missing = [p.name for p in paths if not p.is_file()]
        if missing:
            raise RuntimeError(f"Blender did not write views {missing[:3]}...")
        return paths


def cycles_device() -> str:
    """"GPU" when Cycles can use one (the user's configured compute backend, else the first of
    OptiX / CUDA / HIP / Metal / oneAPI that lists a GPU, which is then enabled), else "CPU"."""
    try:
        prefs = bpy.context.preferences.addons["cycles"].preferences
    except (KeyError, AttributeError):
        return "CPU"
    backends = [prefs.compute_device_type] if prefs.compute_device_type not in ("", "NONE") else []
    backends += [b for b in ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI") if b not in backends]
    for backend in backends:
        try:
            prefs.compute_device_type = backend
            prefs.get_devices()
        except (TypeError, ValueError, RuntimeError):  # backend not built into this Blender
            continue
        gpus = [d for d in prefs.devices if d.type == backend]
        if gpus:
            for d in gpus:
                d.use = True
            return "GPU"
    try:
        prefs.compute_device_type = "NONE"
    except (TypeError, ValueError):
        pass
    return "CPU"


def _light_vector(light: Lighting, camera_space: bool) -> np.ndarray:
    """Unit vector towards the key light: azimuth about +y from +z (the front), elevation up.
    World (Cycles' sun): converted to Blender. Workbench's shadow direction
    (scene.display.light_direction, x right / y up / z towards the viewer) gets the SMPL-X vector
    as it is; whether Workbench reads it in view or world space was not checked here (it only
    moves the soft shadows)."""
    az, el = math.radians(light.key_azimuth_deg), math.radians(light.key_elevation_deg)
    smplx = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    if camera_space:
        return smplx  # the front camera looks along -z with +y up: its axes are SMPL-X's
    return C.points_smplx_to_blender(smplx)


def _quat_from_z(d: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation (w, x, y, z) taking +z to the unit vector d (a sun shines along its -z)."""
    d = np.asarray(d, np.float64) / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, d))
    if c < -0.999999:
        return (0.0, 1.0, 0.0, 0.0)
    axis = np.cross(z, d)
    q = np.array([1.0 + c, *axis])
    q /= np.linalg.norm(q)
    return tuple(float(x) for x in q)  # type: ignore[return-value]
