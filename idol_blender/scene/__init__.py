"""The avatar in the Blender scene: `<name>_rig` (55 SMPL-X bones) and `<name>_splats`
(Gaussians as vertices with attributes, vertex groups, Armature modifier, Geometry Nodes
display). See docs/BLENDER_SCENE.md.

- build.py   build_avatar_objects(avatar, name) -> (rig, splats); shaped rest pose
- rig.py     the armature (bone layout from layout.py)
- pose.py    SMPL-X pose <-> pose bones (exact for any bone orientation)
- splats.py  the splat mesh, its attributes and vertex groups
- nodes.py   the "IDOL Splats" node group and "IDOL Splat" material
- layout.py  bpy-free: vertex layout, attribute names, bone tails/rolls
"""
from .build import build_avatar_objects, shaped_rest
from .pose import pose_bones_to_smplx, smplx_pose_to_pose_bones

__all__ = ["build_avatar_objects", "pose_bones_to_smplx", "shaped_rest", "smplx_pose_to_pose_bones"]
