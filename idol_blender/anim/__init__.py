"""Mocap onto the avatar in Blender (bpy): sample scene armatures, bake idol_core's
retargeting results as Actions (4.2 fcurves / 4.4+ channelbags). See docs/MOTION.md,
section "Blender".

- bake.py      bake_result(rig, RetargetResult) -> Action (foreach_set, one F-curve per channel)
- source.py    animation_from_armature(obj) -> idol_core Animation; the rig's rest joints
- retarget.py  retarget_to_rig(rig, path | armature) / iter_retarget (operator, runner)
- compat.py    Action F-curve containers across Blender versions
- settings.py  scene.idol.retarget (panel inputs, the editable bone map)
"""
from __future__ import annotations


def __getattr__(name):  # lazy: importing the package must not import bpy-heavy modules or idol_core
    if name in ("bake_result", "iter_bake"):
        from . import bake

        return getattr(bake, name)
    if name in ("retarget_to_rig", "iter_retarget", "run_request", "RetargetRequest"):
        from . import retarget

        return getattr(retarget, name)
    if name in ("animation_from_armature",):
        from . import source

        return getattr(source, name)
    raise AttributeError(name)
