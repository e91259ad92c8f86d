"""The add-on's one `classes` tuple and its symmetric register()/unregister().

Add new bpy classes to `classes` (dependency order: property groups before what points
at them); unregister() takes them back in reverse.
"""
import bpy

from . import deps, paths
from .operators.dependencies import (
    IDOL_OT_cancel_dependency_install,
    IDOL_OT_check_dependencies,
    IDOL_OT_copy_pip_command,
    IDOL_OT_install_dependencies,
)
from .anim import settings as retarget_settings
from .operators import retarget as retarget_ops
from .operators import display as display_ops, export as export_ops, render as render_ops, shape as shape_ops, texture as texture_ops
from .operators.reconstruct import (
    IDOL_OT_cancel_reconstruct,
    IDOL_OT_extra_photo_add,
    IDOL_OT_extra_photo_remove,
    IDOL_OT_reconstruct,
)
from .preferences import IDOL_AddonPreferences, addon_preferences
from .props import IDOL_ExtraPhoto, IDOL_SceneSettings
from .ui import retarget_panel
from .ui import render_panel, shape_panel
from .ui.panels import IDOL_PT_main

classes = (
    *retarget_settings.classes,
    IDOL_ExtraPhoto,
    IDOL_SceneSettings,
    IDOL_AddonPreferences,
    IDOL_OT_install_dependencies,
    IDOL_OT_cancel_dependency_install,
    IDOL_OT_check_dependencies,
    IDOL_OT_copy_pip_command,
    IDOL_OT_reconstruct,
    IDOL_OT_cancel_reconstruct,
    IDOL_OT_extra_photo_add,
    IDOL_OT_extra_photo_remove,
    IDOL_PT_main,
    *display_ops.classes, *render_ops.classes, *export_ops.classes, *shape_ops.classes, *texture_ops.classes,
    *render_panel.classes, *shape_panel.classes,  # sub-panels of IDOL_PT_main: after it
    *retarget_ops.classes,
    *retarget_panel.classes,  # sub-panel of IDOL_PT_main: after it
)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    export_ops.register_menu()  # File > Export > IDOL Gaussians (.ply)
    bpy.types.Scene.idol = bpy.props.PointerProperty(type=IDOL_SceneSettings)

    # sys.path only; no pip, no network, no heavy imports (deps.report() uses find_spec).
    deps.activate_private_site_dir(deps.private_site_dir(create=True))
    prefs = addon_preferences()
    if prefs is not None and prefs.external_site_packages:
        deps.set_external_site_dir(bpy.path.abspath(prefs.external_site_packages))


def unregister() -> None:
    deps.cancel_job()
    deps.set_external_site_dir(None)
    del bpy.types.Scene.idol
    export_ops.unregister_menu()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
    paths.remove_all()
    # The extension's idol_core wheel lives in Blender's extensions site-packages
    # (<extensions>/.local/...): forget those modules so an upgrade imports the new wheel.
    paths.forget_idol_core(bpy.utils.user_resource('EXTENSIONS', path=".local"))
    deps.invalidate()
