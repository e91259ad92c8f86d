"""Reading an avatar's Gaussians and the scene camera back out of Blender, for Render Splats,
Export, Shape and Texture (bpy + numpy; idol_core imported on first use). The posing maths is
idol_core's (avatar.deform.sparse_blend_quats / sparse_skin_points); this module only reads.

Posed Gaussians (`gaussian_arrays(..., posed=True)`):
- positions: the EVALUATED splat object (depsgraph): the display's instances (splats mode) or
  points (points mode), i.e. exactly what the viewport shows, Armature modifier and painted
  vertex groups included. When the display carries no per-Gaussian points (Realize on, the
  modifier off, Blender < 4.4 without Object.evaluated_geometry), the same linear blend
  skinning is computed here from the evaluated pose bones and the rotation weights.
- rotations: recomputed from the evaluated pose bones: per Gaussian the blended skinning
  matrix sum_k w_k A_{j_k} (weights = the mesh's idol_j*/idol_w* attributes), its rotation by
  idol_core's own extraction (avatar.deform.sparse_blend_quats, numpy, in the SMPL-X frame),
  times the canonical orientation. This is idol_core's AvatarDeformer rule, so it matches idol_core to
  float precision (the display's Gram-Schmidt blend differs by up to a few degrees on strongly
  blended Gaussians, see docs/BLENDER_SCENE.md), works in every display mode, and needs
  neither the avatar file nor the Gaussians to be the avatar's original set.
- colours: the colour attribute is scene-linear; returned as sRGB (what the avatar and the
  renderer use).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import AddonError
from . import layout as L
from .splats import num_gaussians, read_attribute, read_positions

if TYPE_CHECKING:
    from idol_core.io.ply import PlyGaussians

FRAMES = ("SMPLX", "BLENDER")


# ----------------------------------------------------------------------------- finding avatars

def is_splat_object(obj) -> bool:
    """An IDOL `<name>_splats` mesh (built by idol_blender.scene)."""
    if obj is None or obj.type != 'MESH' or L.PROP_AVATAR not in obj:
        return False
    attrs = obj.data.attributes
    return all(a in attrs for a in (L.ATTR_ROTATION, L.ATTR_SCALE, L.ATTR_OPACITY, L.ATTR_COLOR)) \
        and len(obj.data.vertices) > L.num_probe_verts()


def rig_of(splats):
    """The armature deforming the splats (its Armature modifier's object), or None."""
    for m in splats.modifiers:
        if m.type == 'ARMATURE' and m.object is not None:
            return m.object
    return splats.parent if splats.parent is not None and splats.parent.type == 'ARMATURE' else None


def avatar_of(obj):
    """(rig, splats) of the avatar `obj` belongs to (either of its objects), or (None, None)."""
    if obj is None:
        return None, None
    if is_splat_object(obj):
        return rig_of(obj), obj
    if obj.type == 'ARMATURE':
        for child in obj.children:
            if is_splat_object(child) and rig_of(child) == obj:
                return obj, child
    return None, None


def active_avatar(context):
    """(rig, splats) of the active object, else of the only avatar in the view layer."""
    rig, splats = avatar_of(context.active_object)
    if splats is not None:
        return rig, splats
    found = [o for o in context.view_layer.objects if is_splat_object(o)]
    if len(found) == 1:
        return rig_of(found[0]), found[0]
    raise AddonError("select an IDOL avatar (its _rig or _splats object)" if found
                    else "no IDOL avatar in the scene (Reconstruct one first)")


def render_objects(context) -> list:
    """The splat objects a render shows: in the view layer, render-visible, not hidden."""
    return [o for o in context.view_layer.objects if is_splat_object(o) and not o.hide_render and not o.hide_get()]


# ----------------------------------------------------------------------------- Gaussians

def _read_static(mesh, n: int) -> tuple[np.ndarray, ...]:
    from idol_core.io.images import linear_to_srgb

    quats = read_attribute(mesh, L.ATTR_ROTATION, 4, n)
    quats /= np.maximum(np.linalg.norm(quats, axis=1, keepdims=True), 1e-12)
    scales = read_attribute(mesh, L.ATTR_SCALE, 3, n)
    opac = np.clip(read_attribute(mesh, L.ATTR_OPACITY, 1, n), 0.0, 1.0)
    colors = np.clip(linear_to_srgb(read_attribute(mesh, L.ATTR_COLOR, 4, n)[:, :3]), 0.0, 1.0)
    return quats, scales, opac, colors


def _rotation_weights(mesh, n: int) -> tuple[np.ndarray, np.ndarray]:
    idx = np.stack([read_attribute(mesh, a, 1, n) for a in L.ATTR_WEIGHT_JOINT], 1).astype(np.int64)
    val = np.stack([read_attribute(mesh, a, 1, n) for a in L.ATTR_WEIGHT_VALUE], 1)
    return np.clip(idx, 0, L.joints().NUM_JOINTS - 1), val


def joint_transforms(depsgraph, splats, rig) -> np.ndarray:
    """[55, 4, 4] per joint: splat object space (rest) -> world (posed), from the evaluated pose
    and object matrices: rig_world @ (pose @ rest^-1) @ rig_world^-1 @ splats_world."""
    J = L.joints()
    obj_mw = np.array(splats.evaluated_get(depsgraph).matrix_world)
    if rig is None:
        return np.broadcast_to(obj_mw, (J.NUM_JOINTS, 4, 4)).copy()
    rig_eval = rig.evaluated_get(depsgraph)
    rig_mw = np.array(rig_eval.matrix_world)
    a = np.empty((J.NUM_JOINTS, 4, 4))
    for j, name in enumerate(J.JOINT_NAMES):
        pb = rig_eval.pose.bones.get(name)
        if pb is None:
            raise AddonError(f"{rig.name} has no bone {name}: not an IDOL rig")
        a[j] = np.array(pb.matrix) @ np.linalg.inv(np.array(pb.bone.matrix_local))
    return rig_mw @ a @ np.linalg.inv(rig_mw) @ obj_mw


def _evaluated_positions(depsgraph, splats, n: int) -> np.ndarray | None:
    """[n, 3] object-space positions of the evaluated display, or None where it has none."""
    ev = splats.evaluated_get(depsgraph)
    if not hasattr(ev, "evaluated_geometry"):  # Blender < 4.4
        return None
    geom = ev.evaluated_geometry()
    inst = geom.instances_pointcloud()
    if inst is not None and len(inst.points) == n and "instance_transform" in inst.attributes:
        m = np.empty(n * 16, dtype=np.float32)
        inst.attributes["instance_transform"].data.foreach_get("value", m)
        return m.reshape(n, 4, 4)[:, 3, :3].astype(np.float64)  # stored column-major
    pc = geom.pointcloud
    if pc is not None and len(pc.points) == n:
        p = np.empty(n * 3, dtype=np.float32)
        pc.attributes["position"].data.foreach_get("vector", p)
        return p.reshape(n, 3).astype(np.float64)
    return None


def gaussian_arrays(depsgraph, splats, posed: bool = True, frame: str = "SMPLX",
                    use_display_positions: bool = True) -> PlyGaussians:
    """The splat object's Gaussians (colours sRGB, quats wxyz local axes -> world) in `frame`:
    'SMPLX' (idol_core, splat viewers) or 'BLENDER'. posed=False: the canonical (shaped rest)
    Gaussians as stored in the mesh, object transforms ignored; posed=True: posed in the world as
    evaluated by `depsgraph` (see the module docstring)."""
    from idol_core import conventions as C
    from idol_core.avatar.deform import sparse_blend_quats, sparse_skin_points
    from idol_core.io.ply import PlyGaussians

    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}")
    mesh = splats.data
    n = num_gaussians(splats)
    if n <= 0:
        raise AddonError(f"{splats.name} has no Gaussians")
    quats_b, scales, opac, colors = _read_static(mesh, n)
    co = read_positions(mesh)[:n]
    if not posed:
        orient_s = C.orientation_quat_blender_to_smplx(quats_b)
        means_b, orient_s = co, orient_s / np.maximum(np.linalg.norm(orient_s, axis=1, keepdims=True), 1e-12)
    else:
        t = joint_transforms(depsgraph, splats, rig_of(splats))
        s = float(np.cbrt(np.abs(np.linalg.det(t[:, :3, :3]))).mean())  # the objects' uniform scale
        # Blend in the SMPL-X frame (C^T A C per joint, 55 small products), float32: 8 gathers.
        rot_s = (C.BLENDER_TO_SMPLX @ (t[:, :3, :3] / max(s, 1e-12)) @ C.SMPLX_TO_BLENDER).astype(np.float32)
        idx, val = _rotation_weights(mesh, n)
        orient_s = sparse_blend_quats(rot_s, idx, val, C.orientation_quat_blender_to_smplx(quats_b))
        pos = _evaluated_positions(depsgraph, splats, n) if use_display_positions else None
        if pos is not None:
            mw = np.array(splats.evaluated_get(depsgraph).matrix_world)
            means_b = pos @ mw[:3, :3].T + mw[:3, 3]
        else:  # the same linear blend skinning, from the rotation weights
            means_b = sparse_skin_points(co, t, idx, val)
        scales = scales * s
    if frame == "SMPLX":
        return PlyGaussians(C.points_blender_to_smplx(means_b), orient_s, scales, opac, colors)
    return PlyGaussians(means_b, C.orientation_quat_smplx_to_blender(orient_s), scales, opac, colors)


# ----------------------------------------------------------------------------- camera

@dataclass(frozen=True)
class CameraData:
    """The scene camera as OpenCV data (SMPL-X world), for idol_core.render.Camera."""

    K: np.ndarray  # [3, 3]
    world_to_camera: np.ndarray  # [4, 4]
    width: int
    height: int
    near: float
    far: float


def render_size(scene) -> tuple[int, int]:
    r = scene.render
    return r.resolution_x * r.resolution_percentage // 100, r.resolution_y * r.resolution_percentage // 100


def scene_camera(scene, depsgraph=None) -> CameraData:
    """The scene's active camera at the current (evaluated) frame."""
    from idol_core import conventions as C

    cam = scene.camera
    if cam is None or cam.type != 'CAMERA':
        raise AddonError("the scene has no active camera (add one and make it active)")
    if depsgraph is not None:
        cam = cam.evaluated_get(depsgraph)
    d = cam.data
    if d.type != 'PERSP':
        raise AddonError(f"camera {cam.name} is {d.type.lower()}: only perspective cameras are supported")
    w, h = render_size(scene)
    if w < 1 or h < 1:
        raise AddonError("render resolution is zero")
    r = scene.render
    k = C.opencv_intrinsics_from_blender(d.lens, d.sensor_width, d.sensor_height, d.sensor_fit, d.shift_x, d.shift_y,
                                         w, h, r.pixel_aspect_x, r.pixel_aspect_y)
    w2c = C.blender_camera_world_to_opencv(np.array(cam.matrix_world))
    return CameraData(k, w2c, w, h, float(d.clip_start), float(max(d.clip_end, d.clip_start * 1.001)))


def world_color_srgb(scene) -> tuple[float, float, float]:
    """The world background colour as the camera sees it (colour x strength), sRGB. Black
    without a world (what Blender renders then)."""
    from idol_core.io.images import linear_to_srgb

    world = scene.world
    if world is None:
        return (0.0, 0.0, 0.0)
    rgb, strength = np.array(world.color[:3], dtype=np.float64), 1.0
    import bpy

    always_nodes = bpy.app.version >= (5, 0, 0)  # World.use_nodes is deprecated there: always on
    tree = world.node_tree if always_nodes or world.use_nodes else None
    if tree is not None:
        out = next((nd for nd in tree.nodes if nd.type == 'OUTPUT_WORLD' and nd.is_active_output), None) \
            or next((nd for nd in tree.nodes if nd.type == 'OUTPUT_WORLD'), None)
        links = out.inputs["Surface"].links if out is not None else ()
        bg = links[0].from_node if links else next((nd for nd in tree.nodes if nd.type == 'BACKGROUND'), None)
        if bg is not None and bg.type == 'BACKGROUND':
            rgb = np.array(bg.inputs["Color"].default_value[:3], dtype=np.float64)
            strength = float(bg.inputs["Strength"].default_value)
    return tuple(float(x) for x in np.clip(linear_to_srgb(rgb * strength), 0.0, 1.0))
