"""Draws the dependency status (shared by the preferences and the sidebar panel): what is
missing in one line, and one line when this Blender has no pinned set to install."""
from .. import deps, paths
from ..operators import dependencies as ops


def draw_install_progress(layout) -> bool:
    """Progress bar + Cancel while an install runs; returns True if one is running."""
    job = deps.current_job()
    if job is None:
        return False
    status = job.poll()
    row = layout.row(align=True)
    row.progress(factor=status.fraction, type='BAR', text=status.text)
    row.operator(ops.IDOL_OT_cancel_dependency_install.bl_idname, text="", icon='CANCEL')
    return True


def draw_dependencies(layout, context, *, detailed: bool) -> deps.DependencyReport:
    """Missing modules (and, if `detailed`, every module with its version and the buttons)."""
    report = deps.report()
    running = draw_install_progress(layout)

    choice = deps.lock_choice()
    if not choice.ok and (detailed or report.missing):
        # One line; the sidebar gets the short form (a long label is cut in the middle there).
        # With everything found (e.g. a distribution's Blender on its own packages) it is a note.
        layout.label(text=choice.problem if detailed else choice.short, icon='ERROR' if report.missing else 'INFO')

    if detailed:
        col = layout.column(align=True)
        for m in report.modules:
            if m.found:
                text = f"{m.module} {m.version or ''}".strip()
            else:
                text = f"{m.name}: missing"
            col.label(text=text, icon='CHECKMARK' if m.found else 'ERROR')
    elif report.missing:
        layout.label(text=report.missing_line(), icon='ERROR')
    else:
        layout.label(text="Python dependencies found", icon='CHECKMARK')

    if deps.last_result and not running:
        layout.label(text=deps.last_result, icon='INFO')

    if detailed:
        row = layout.row(align=True)
        if report.missing and not running and choice.ok:
            row.operator(ops.IDOL_OT_install_dependencies.bl_idname, icon='IMPORT')
        row.operator(ops.IDOL_OT_check_dependencies.bl_idname, icon='FILE_REFRESH')
        if choice.ok:
            row.operator(ops.IDOL_OT_copy_pip_command.bl_idname, icon='COPYDOWN')
        layout.label(text=f"Private folder: {deps.private_site_dir(create=False)}")
    elif report.missing:
        layout.operator("preferences.addon_show", text="Install in Preferences",
                        icon='PREFERENCES').module = paths.PACKAGE
    return report
