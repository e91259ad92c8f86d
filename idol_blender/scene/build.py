"""build_avatar_objects(): an idol_core Avatar -> `<name>_rig` + `<name>_splats` in the scene.

The rest pose of both is the person's SHAPED canonical T-pose (idol_core.avatar.deform.shaped_rest):
the avatar's betas are baked into the splat centres (AvatarDeformer's per-point shape offsets at
zero pose) and into the rig's rest joints (BodyModel.rest_shape). Pose-corrective offsets (SMPL-X posedirs) are not
reproduced in Blender (the free body has none).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import bpy
import numpy as np

from . import layout as L
from .nodes import add_display_modifier
from .rig import build_rig
from .splats import build_splat_object

if TYPE_CHECKING:
    from idol_core.avatar.avatar import Avatar


def _unique_name(base: str, collection) -> str:
    if base not in collection:
        return base
    i = 1
    while f"{base}.{i:03d}" in collection:
        i += 1
    return f"{base}.{i:03d}"


def build_avatar_objects(avatar: Avatar, name: str, collection=None, body=None,
                         points_mode: bool | None = None) -> tuple[bpy.types.Object, bpy.types.Object]:
    """Create `<name>_rig` (armature, 55 SMPL-X bones, rest = shaped T-pose) and `<name>_splats`
    (one vertex per Gaussian + joint frame probes, attributes, vertex groups, Armature modifier,
    "IDOL Splats" display) in `collection` (default: the scene's active collection).

    body: the avatar's BodyModelData (see idol_core.avatar.deform.shaped_rest). points_mode: start
    the display in the fast points mode (default: on above 300K Gaussians). Returns (rig, splats). Names get a
    .001 suffix when taken. Leaves the scene untouched if it raises."""
    from idol_core.avatar.deform import shaped_rest
    from idol_core.io.images import srgb_to_linear

    C = L.conventions()
    collection = collection or bpy.context.collection or bpy.context.scene.collection
    rest = shaped_rest(avatar, body)
    heads = C.points_smplx_to_blender(rest.joints)
    centres = C.points_smplx_to_blender(rest.means)
    quats = np.asarray(avatar.quats, dtype=np.float64)
    quats = quats / np.maximum(np.linalg.norm(quats, axis=1, keepdims=True), 1e-12)
    orientations = C.orientation_quat_smplx_to_blender(quats)
    colors = srgb_to_linear(np.asarray(avatar.colors, dtype=np.float64))

    created: list[tuple[str, str]] = []  # (bpy.data collection, name), removed again on failure
    try:
        rig = build_rig(_unique_name(f"{name}_rig", bpy.data.objects), heads, collection)
        created += [("objects", rig.name), ("armatures", rig.data.name)]
        splats = build_splat_object(
            _unique_name(f"{name}_splats", bpy.data.objects), collection, centres, orientations,
            np.asarray(avatar.scales, dtype=np.float64), np.asarray(avatar.opacities, dtype=np.float64), colors,
            np.asarray(avatar.weight_idx), np.asarray(avatar.weight_val, dtype=np.float64), heads,
        )
        created += [("objects", splats.name), ("meshes", splats.data.name)]
        arm = splats.modifiers.new("Armature", 'ARMATURE')
        arm.object = rig
        arm.use_vertex_groups = True
        arm.use_bone_envelopes = False
        arm.use_deform_preserve_volume = False
        add_display_modifier(splats, avatar.num_gaussians > 300_000 if points_mode is None else points_mode)
        splats.parent = rig  # moves with the rig object; deformation is relative (no double transform)
        splats.color = (*np.clip(np.asarray(avatar.colors).mean(0), 0, 1), 1.0)  # Workbench 'OBJECT' colour
        for obj in (rig, splats):
            obj[L.PROP_AVATAR] = name
            obj[L.PROP_LAYOUT_VERSION] = L.LAYOUT_VERSION
            obj["idol_body"] = avatar.body_name
    except BaseException:
        for kind in ("objects", "meshes", "armatures"):  # objects first, then their data
            for k, idname in created:
                data = getattr(bpy.data, k)
                if k == kind and idname in data:
                    data.remove(data[idname])
        raise
    return rig, splats
