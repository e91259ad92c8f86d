"""A small stage around a posed avatar, for looking at the Gaussian mode in an ordinary scene:
a floor under its feet, a pillar in front of it that hides part of it, a sun with shadows and a
camera (scripts/demo_scene_occluder.py builds, renders and saves it; docs/BLENDER_SCENE.md).

Blender frame: the avatar faces -y, z up. Everything is placed from the avatar's posed bounding
box, so any avatar gets the same composition."""
from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Vector

FLOOR_COLOR = (0.55, 0.55, 0.55)  # linear base colours
PILLAR_COLOR = (0.08, 0.22, 0.55)


@dataclass(frozen=True)
class DemoStage:
    floor: bpy.types.Object
    pillar: bpy.types.Object
    camera: bpy.types.Object
    sun: bpy.types.Object


def _box(name: str, lo, hi) -> bpy.types.Mesh:
    """An axis-aligned box mesh from corner lo to corner hi (outward faces)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    verts = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    return mesh


def _diffuse(name: str, color) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeBsdfPrincipled')
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.8
    mat.diffuse_color = (*color, 1.0)
    return mat


def _object(scene, name: str, data, material=None) -> bpy.types.Object:
    obj = bpy.data.objects.new(name, data)
    if material is not None:
        data.materials.append(material)
    scene.collection.objects.link(obj)
    return obj


def build_demo_stage(scene, lo: np.ndarray, hi: np.ndarray, size: tuple[int, int] = (480, 640)) -> DemoStage:
    """lo, hi: [3] the posed avatar's bounding box (Blender world). A floor at its lowest point,
    a pillar between it and the camera hiding the avatar's right-hand third in the picture up to
    55 % of its height, a sun (shadows on) from the front left, and the scene camera (50 mm,
    `size` px) slightly above and to the side, framing avatar, pillar and the shadow. Returns
    the new objects."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre, extent = (lo + hi) / 2, hi - lo
    h = float(extent[2])
    floor = _object(scene, "stage_floor", _box("stage_floor", (centre[0] - 8 * h, centre[1] - 8 * h, lo[2] - 0.02),
                                                (centre[0] + 8 * h, centre[1] + 8 * h, lo[2])),
                    _diffuse("stage_floor", FLOOR_COLOR))
    px0 = centre[0] + extent[0] / 6  # the pillar hides x > px0 (the picture's right-hand third) from the camera
    py = lo[1] - 0.2 * h
    pillar = _object(scene, "stage_pillar", _box("stage_pillar", (px0, py - 0.1 * h, lo[2]), (px0 + 0.2 * h, py, lo[2] + 0.55 * h)),
                     _diffuse("stage_pillar", PILLAR_COLOR))

    sun_data = bpy.data.lights.new("stage_sun", 'SUN')
    sun_data.energy = 3.0
    sun_data.use_shadow = True
    if hasattr(sun_data, "angle"):
        sun_data.angle = np.radians(2.0)
    sun = _object(scene, "stage_sun", sun_data)
    sun.rotation_euler = (np.radians(45), 0.0, np.radians(-35))  # from the front left, shadows fall back right

    cam_data = bpy.data.cameras.new("stage_camera")
    cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = 50.0, 36.0, 'AUTO'
    camera = _object(scene, "stage_camera", cam_data)
    w, hgt = size
    fov_v = 2 * np.arctan(36.0 / 2 / 50.0 * min(1.0, hgt / w))  # the shorter side sees 36 mm * (short / long)
    dist = 1.6 * h / 2 / np.tan(fov_v / 2) + extent[1] / 2
    yaw = np.radians(12.0)
    target = Vector((centre[0], centre[1], lo[2] + 0.5 * h))
    camera.location = target + Vector((np.sin(yaw) * dist, -np.cos(yaw) * dist, 0.3 * h))
    camera.rotation_euler = (target - camera.location).to_track_quat('-Z', 'Y').to_euler()
    scene.camera = camera
    scene.render.resolution_x, scene.render.resolution_y = w, hgt
    scene.render.resolution_percentage = 100
    return DemoStage(floor, pillar, camera, sun)
