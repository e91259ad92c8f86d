"""`<name>_rig`: an armature with the 55 SMPL-X bones (names and parents from
idol_core.body.joints), rest pose = the person's shaped canonical T-pose.

Bone heads sit at the rest joints (Blender frame). Bones point at their child for a readable
display, rolled so their Z axis faces the character's front; their rest rotations are therefore
NOT the SMPL-X identity frames, and pose.py converts SMPL-X rotations with each bone's actual
rest matrix (idol_core.conventions.bone_basis_from_smplx), which keeps the posing exact.
"""
from __future__ import annotations

from contextlib import contextmanager

import bpy
import numpy as np
from mathutils import Vector

from . import layout as L


@contextmanager
def _edit_mode(obj):
    """Edit mode on `obj` (made active) for the block; restores the previous active object.
    Links obj to the scene's master collection for the duration if it is not in the view
    layer (mode switching needs that)."""
    ctx = bpy.context
    view_layer = ctx.view_layer
    prev_active = view_layer.objects.active
    if ctx.mode != 'OBJECT' and prev_active is not None:
        bpy.ops.object.mode_set(mode='OBJECT')
    temp_link = obj.name not in view_layer.objects
    if temp_link:
        ctx.scene.collection.objects.link(obj)
    view_layer.objects.active = obj
    hidden = obj.hide_get(), obj.hide_viewport
    obj.hide_set(False)
    obj.hide_viewport = False
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        yield obj.data
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
        obj.hide_set(hidden[0])
        obj.hide_viewport = hidden[1]
        if temp_link:
            ctx.scene.collection.objects.unlink(obj)
        view_layer.objects.active = prev_active


def build_rig(name: str, heads: np.ndarray, collection) -> bpy.types.Object:
    """Armature object `name` with data `name`; heads [55, 3] Blender-frame rest joints."""
    J = L.joints()
    heads = np.asarray(heads, dtype=np.float64)
    assert heads.shape == (J.NUM_JOINTS, 3), heads.shape
    tails = L.bone_tails(heads)
    arm = bpy.data.armatures.new(name)
    arm.display_type = 'OCTAHEDRAL'
    rig = bpy.data.objects.new(name, arm)
    collection.objects.link(rig)
    with _edit_mode(rig) as data:
        bones = []
        for j, bone_name in enumerate(J.JOINT_NAMES):
            eb = data.edit_bones.new(bone_name)
            eb.head = Vector(heads[j])
            eb.tail = Vector(tails[j])
            eb.align_roll(Vector(L.roll_reference(tails[j] - heads[j])))
            eb.use_deform = True
            eb.use_connect = False  # keeps every bone's location free (and heads exact)
            eb.inherit_scale = 'FULL'
            eb.use_inherit_rotation = True
            eb.use_local_location = True
            bones.append(eb)
        for j, p in enumerate(J.PARENTS):
            if p >= 0:
                bones[j].parent = bones[p]
    for pb in rig.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    rig.show_in_front = True
    return rig


def bone_rest_rotations(rig) -> np.ndarray:
    """[55, 3, 3] armature-space rest rotations (Bone.matrix_local, normalised) in SMPL-X order."""
    J = L.joints()
    out = np.empty((J.NUM_JOINTS, 3, 3))
    bones = rig.data.bones
    for j, name in enumerate(J.JOINT_NAMES):
        m = np.array(bones[name].matrix_local.to_3x3().normalized())
        # re-orthonormalise (float32 storage): nearest rotation via SVD
        u, _, vt = np.linalg.svd(m)
        out[j] = u @ vt
    return out


def missing_bones(rig) -> list[str]:
    """SMPL-X joint names the armature lacks (a renamed or foreign rig)."""
    return [n for n in L.joints().JOINT_NAMES if n not in rig.data.bones]
