"""Body shape: the avatar's betas as sliders (rig["idol_betas"]) and IDOL_OT_apply_shape, which
re-binds the splats to the new shape.

Re-binding recomputes the shaped canonical rest with idol_core (avatar.deform.shaped_rest: the
avatar file's Gaussians + the body's per-face shape offsets at zero pose, and the shaped rest
joints) and writes it into the scene:
- the rig's edit bones: heads at the new rest joints, bone lengths from the new layout, bone
  ROTATIONS (direction and roll) kept exactly. A pose bone's basis means the same SMPL-X local
  rotation only for the same rest rotation (conventions.bone_basis_from_smplx), so keeping
  them keeps the current pose and every keyframed action valid;
- the splat mesh: the Gaussians' rest centres and the joint frame probes (rotation records stay).
Colours, scales, orientations, weights and the pose stay. Needs the avatar file
(rig["idol_avatar_file"]) and its body (the free body, or SMPL-X from the preferences), and
all of the avatar's Gaussians (none deleted).
"""
import dataclasses
import os
from dataclasses import dataclass

import bpy
import numpy as np

from ..errors import AddonError
from ..scene import layout as L
from .base import IDOLOperator

PROP_BETAS = "idol_betas"  # on the rig: the sliders (float array, one per shape component)
PROP_BETAS_APPLIED = "idol_betas_applied"  # on the rig: the shape baked into the rest pose now
PROP_AVATAR_FILE = L.PROP_AVATAR_FILE
SLIDERS_SHOWN = 10  # the panel shows the first ten, the rest under "More"


def avatar_file(rig) -> str:
    path = str(rig.get(PROP_AVATAR_FILE, "") or "") if rig is not None else ""
    if not path:
        raise AddonError(f"{getattr(rig, 'name', 'the rig')} has no avatar file (idol_avatar_file): "
                        "reconstruct it with the add-on")
    path = bpy.path.abspath(path)
    if not os.path.isfile(path):
        raise AddonError(f"avatar file not found: {path}")
    return path


def load_body_for(body_name: str, context):
    """The BodyModelData an avatar was made with."""
    from idol_core.body import body_kind_of, load_body_named

    from ..preferences import addon_settings

    try:
        kind, _ = body_kind_of(body_name)
    except ValueError as e:
        raise AddonError(str(e)) from None
    smplx_dir = addon_settings(context).smplx_dir if kind == "smplx" else None
    if kind == "smplx" and smplx_dir is None:
        raise AddonError("this avatar uses SMPL-X: set the SMPL-X model folder in the add-on preferences")
    return load_body_named(body_name, smplx_dir)


def init_betas(rig, betas) -> None:
    """Create the slider property (and the applied copy) on the rig."""
    betas = [float(b) for b in np.asarray(betas, dtype=np.float64).ravel()]
    rig[PROP_BETAS] = betas
    rig[PROP_BETAS_APPLIED] = betas
    ui = rig.id_properties_ui(PROP_BETAS)
    ui.update(min=-10.0, max=10.0, soft_min=-3.0, soft_max=3.0, step=10, precision=2,
              description="Body shape components (SMPL-X betas); Apply Shape re-binds the splats")


def has_betas(rig) -> bool:
    return rig is not None and PROP_BETAS in rig


def shape_dirty(rig) -> bool:
    if not has_betas(rig) or PROP_BETAS_APPLIED not in rig:
        return has_betas(rig)
    return not np.allclose(np.asarray(rig[PROP_BETAS], dtype=np.float64),
                           np.asarray(rig[PROP_BETAS_APPLIED], dtype=np.float64), atol=1e-7)


def _avatar_objects(context):
    from ..scene.readback import active_avatar

    rig, splats = active_avatar(context)
    if rig is None:
        raise AddonError(f"{splats.name} has no rig (Armature modifier object)")
    return rig, splats


class IDOL_OT_init_shape(IDOLOperator, bpy.types.Operator):
    """Show the avatar's body shape as sliders (read from its avatar file)"""

    bl_idname = "idol.init_shape"
    bl_label = "Edit Shape"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, settings) -> set:
        from idol_core.avatar.avatar import load_avatar

        rig, _ = _avatar_objects(context)
        avatar = load_avatar(avatar_file(rig))
        init_betas(rig, avatar.betas)
        self.report({'INFO'}, f"{rig.name}: {len(avatar.betas)} shape components")
        return {'FINISHED'}


@dataclass(frozen=True)
class ShapeSettings:
    rig: str
    splats: str
    avatar_file: str
    betas: tuple[float, ...]


class IDOL_OT_apply_shape(IDOLOperator, bpy.types.Operator):
    """Re-bind the splats to the body shape of the sliders: move the rig's rest joints and the
    Gaussians' rest positions (the pose and the animation stay)"""

    bl_idname = "idol.apply_shape"
    bl_label = "Apply Shape"
    bl_options = {'REGISTER', 'UNDO'}

    def to_settings(self, context) -> ShapeSettings:
        rig, splats = _avatar_objects(context)
        if not has_betas(rig):
            raise AddonError(f"{rig.name} has no shape sliders yet (Edit Shape)")
        return ShapeSettings(rig.name, splats.name, avatar_file(rig),
                             tuple(float(b) for b in rig[PROP_BETAS]))

    def run(self, context, settings: ShapeSettings) -> set:
        from idol_core import conventions as C
        from idol_core.avatar.avatar import load_avatar
        from idol_core.avatar.deform import shaped_rest

        from ..scene.splats import num_gaussians

        rig, splats = bpy.data.objects[settings.rig], bpy.data.objects[settings.splats]
        avatar = load_avatar(settings.avatar_file)
        n = num_gaussians(splats)
        if n != avatar.num_gaussians:
            raise AddonError(f"{splats.name} has {n} Gaussians, its avatar file {avatar.num_gaussians}: "
                            "re-binding needs the avatar's Gaussians unchanged (none deleted)")
        if len(settings.betas) != len(avatar.betas):
            raise AddonError(f"{len(settings.betas)} shape values for a body with {len(avatar.betas)} components")
        betas = np.asarray(settings.betas, dtype=np.float64)
        body = load_body_for(avatar.body_name, context)
        rest = shaped_rest(dataclasses.replace(avatar, betas=betas), body)  # computed before anything changes
        heads = C.points_smplx_to_blender(rest.joints)
        centres = C.points_smplx_to_blender(rest.means)
        old = np.array([rig.data.bones[name].head_local for name in L.joints().JOINT_NAMES])
        rebind(context, rig, splats, heads, centres)
        rig[PROP_BETAS_APPLIED] = list(settings.betas)
        moved = float(np.linalg.norm(heads - old, axis=1).max())
        self.report({'INFO'}, f"{splats.name}: re-bound to the new shape ({n} Gaussians; "
                              f"joints moved up to {1000 * moved:.0f} mm)")
        return {'FINISHED'}


def rebind(context, rig, splats, heads: np.ndarray, centres: np.ndarray) -> None:
    """Blender-frame rest joints [55, 3] and Gaussian centres [N, 3] -> the rig's edit bones
    (rotations kept) and the splat mesh (Gaussians, rotation records as they are, probes)."""
    from mathutils import Vector

    from ..scene.rig import _edit_mode
    from ..scene.splats import num_records, read_positions

    J = L.joints()
    mesh = splats.data
    if splats.mode == 'EDIT':
        raise AddonError(f"leave Edit Mode on {splats.name} first")
    n, r = len(centres), num_records(mesh)
    verts = np.concatenate([np.asarray(centres, dtype=np.float64), read_positions(mesh)[n:n + r], L.probe_vertices(heads)])
    if len(verts) != len(mesh.vertices):
        raise AddonError(f"{splats.name}: {len(mesh.vertices)} vertices, expected {len(verts)} (Gaussians + records + probes)")
    lengths = np.linalg.norm(L.bone_tails(heads) - heads, axis=1)
    prev_active = context.view_layer.objects.active
    prev_mode = prev_active.mode if prev_active is not None else 'OBJECT'
    with _edit_mode(rig) as arm:
        for j, name in enumerate(J.JOINT_NAMES):
            eb = arm.edit_bones[name]
            m = eb.matrix.copy()
            m.translation = Vector(heads[j])
            eb.matrix = m
            eb.length = max(float(lengths[j]), 1e-3)
    mesh.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    mesh.update()
    splats.update_tag()
    rig.update_tag()
    if prev_mode == 'POSE' and prev_active is not None and context.view_layer.objects.active == prev_active:
        bpy.ops.object.mode_set(mode='POSE')


classes = (IDOL_OT_init_shape, IDOL_OT_apply_shape)
