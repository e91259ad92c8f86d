"""register()/unregister() are symmetric: twice in a row, nothing left behind."""
import sys

import addon_utils
import bpy
import pytest

import idol_blender
from conftest import ADDON, _raise
from idol_blender import paths


def _scene_props() -> set[str]:
    return {p.identifier for p in bpy.types.Scene.bl_rna.properties}


def _classes():
    from idol_blender import registration
    return registration.classes


def _assert_registered(registered: bool) -> None:
    for cls in _classes():
        assert cls.is_registered is registered, cls.__name__
    assert hasattr(bpy.types.Scene, "idol") is registered
    assert hasattr(bpy.types, "IDOL_OT_install_dependencies") is registered
    assert hasattr(bpy.types, "IDOL_PT_main") is registered


def test_enable_disable_twice_leaves_nothing(factory_scene):
    scene_props = _scene_props()
    path_before = list(sys.path)
    for _ in range(2):
        assert addon_utils.enable(ADDON, default_set=True, handle_error=_raise) is not None
        _assert_registered(True)
        assert _scene_props() - scene_props == {"idol"}, "exactly one Scene property"
        assert bpy.context.scene.idol.avatar_name == "avatar"
        assert ADDON in bpy.context.preferences.addons
        assert set(paths.added()) <= set(sys.path)

        addon_utils.disable(ADDON, default_set=True, handle_error=_raise)
        _assert_registered(False)
        assert _scene_props() == scene_props
        assert ADDON not in bpy.context.preferences.addons
        assert paths.added() == ()
        assert sys.path == path_before


def test_register_unregister_called_directly_twice(factory_scene):
    path_before = list(sys.path)
    for _ in range(2):
        idol_blender.register()
        _assert_registered(True)
        idol_blender.unregister()
        _assert_registered(False)
        assert sys.path == path_before


def test_names_follow_blender_conventions():
    for cls in _classes():
        base = cls.__mro__
        if issubclass(cls, bpy.types.Operator):
            assert cls.__name__.startswith("IDOL_OT_") and cls.bl_idname.startswith("idol.")
        elif issubclass(cls, bpy.types.Panel):
            assert cls.__name__.startswith("IDOL_PT_")
        elif issubclass(cls, bpy.types.UIList):
            assert cls.__name__.startswith("IDOL_UL_")
        elif issubclass(cls, bpy.types.AddonPreferences):
            assert cls.bl_idname == paths.PACKAGE == __import__("idol_blender").__name__
        else:
            assert issubclass(cls, bpy.types.PropertyGroup), base


def test_panel_lives_in_the_idol_sidebar_tab(addon):
    pt = bpy.types.IDOL_PT_main
    assert (pt.bl_space_type, pt.bl_region_type, pt.bl_category) == ('VIEW_3D', 'UI', "IDOL")


@pytest.mark.parametrize("name", ["image", "avatar_name", "pose_to_photo"])
def test_scene_settings_fields(addon, name):
    assert name in bpy.context.scene.idol.bl_rna.properties
