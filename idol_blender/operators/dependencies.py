"""Operators of the preferences' dependency box: install (background pip), cancel, check, copy.

The install never runs at register time and never by itself: only the button. It picks the
pinned set for this Blender's Python and platform (`deps.lock_choice()`; one line when there is
none), leaves out what this Blender already has (OpenImageIO in 4.5+), removes from the private
folder what would shadow Blender's own (a numpy an earlier version installed), and runs
`python -I -m pip install --isolated --no-deps --only-binary=:all: --target <private site
folder> ...` (`deps.pip_commands`: on Linux the CPU build of torch alone from the PyTorch CPU
index, then `-r requirements-blender-py3XX.txt` less torch from PyPI alone; numpy is never
installed: Blender's own is used) as subprocesses in a clean environment (`deps.pip_env`),
polled by a modal timer so the UI stays live; Esc or Cancel stops it. In background mode (no
window) it blocks until pip is done.
"""
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import bpy

from .. import deps
from ..errors import AddonError
from ..preferences import addon_settings
from .base import IDOLOperator

POLL_SECONDS = 0.25


@dataclass(frozen=True)
class InstallSettings:
    commands: tuple[tuple[str, ...], ...]   # the pip runs, in order (deps.pip_commands)
    target: Path
    requirements: Path
    expected: int                  # lines pip installs here (for the progress bar)
    online_access: bool


def install_settings(context) -> InstallSettings:
    """The pip command for this Blender; AddonError (one line) where there is no pinned set."""
    prefs = addon_settings(context)
    choice = deps.lock_choice()
    if not choice.ok:
        raise AddonError(choice.problem)
    if (deps.needs_cpu_index(choice.lines) and not prefs.use_pytorch_cpu_index
            and not deps.names_an_index(prefs.pip_extra_args)):
        raise AddonError(f"The {choice.platform.label} set pins the CPU build of torch (+cpu), which only "
                        f"{deps.PYTORCH_CPU_INDEX} has: turn 'CPU-only torch' on, or give --find-links/--index-url")
    target = deps.private_site_dir(create=False)
    lines, _ = deps.install_lines(choice, target)   # less what this Blender has (OpenImageIO 4.5+)
    torch_cpu = deps.cpu_index_lines(lines, prefs.use_pytorch_cpu_index)  # from the CPU index alone
    rest = tuple(ln for ln in lines if ln not in torch_cpu)
    requirements = deps.install_requirements(choice, target, rest)
    cmds = deps.pip_commands(target, python=sys.executable, requirements=requirements,
                             cpu_index_requirements=[ln.requirement for ln in torch_cpu],
                             require_hashes=deps.all_hashed(choice, rest), extra_args=prefs.pip_extra_args)
    # bpy.app.online_access: Preferences > System > Network > Allow Online Access (4.2+).
    return InstallSettings(tuple(tuple(c) for c in cmds), target, requirements, len(lines),
                           bool(getattr(bpy.app, "online_access", True)))


def command_text(cmds) -> str:
    """The pip runs as one line for this platform's shell (joined with &&)."""
    def one(cmd) -> str:
        return subprocess.list2cmdline(list(cmd)) if os.name == "nt" else shlex.join(cmd)
    return " && ".join(one(c) for c in cmds)


def _redraw_all(context) -> None:
    wm = context.window_manager
    for window in wm.windows:
        for area in window.screen.areas:
            if area.type in {'PREFERENCES', 'VIEW_3D'}:
                area.tag_redraw()


class IDOL_OT_install_dependencies(IDOLOperator, bpy.types.Operator):
    """Download and install torch and the other pinned Python packages into the add-on's
    private folder (pip runs in the background; large download)"""
    bl_idname = "idol.install_dependencies"
    bl_label = "Install Dependencies"
    bl_options = {'REGISTER', 'INTERNAL'}

    @classmethod
    def poll(cls, context) -> bool:
        return deps.current_job() is None

    def to_settings(self, context) -> InstallSettings:
        return install_settings(context)

    def run(self, context, settings: InstallSettings) -> set[str]:
        if not settings.requirements.is_file():
            raise AddonError(f"Missing {settings.requirements.name}: the add-on is incomplete, reinstall it")
        if deps.needs_network(settings.commands) and not settings.online_access:
            raise AddonError("Online access is off (Preferences > System > Network): allow it, "
                            "or add '--no-index --find-links <wheel folder>' to the pip arguments")
        python = settings.commands[0][0]
        if not deps.pip_available(python):
            raise AddonError(f"pip is missing in Blender's Python; run '{python} -m ensurepip' "
                            "once, or point 'External Python site-packages' at a ready folder")
        settings.target.mkdir(parents=True, exist_ok=True)
        for p in deps.remove_shadowing(settings.target):  # would shadow Blender's own numpy & co
            print("IDOL: removed", p, "(Blender's own copy is used)")
        self._job = deps.start_job(settings.commands, expected=settings.expected)
        self._target = settings.target
        print("IDOL: installing dependencies:", command_text(settings.commands))

        if bpy.app.background or context.window is None:  # no event loop to poll from: wait
            return self._finish(context, self._job.wait())
        wm = context.window_manager
        self._timer = wm.event_timer_add(POLL_SECONDS, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def invoke(self, context, event) -> set[str]:
        return self.execute(context)

    def modal(self, context, event) -> set[str]:
        def step() -> set[str]:
            if event.type == 'ESC' and event.value == 'PRESS':
                self._job.cancel()
            elif event.type != 'TIMER':
                return {'PASS_THROUGH'}
            status = self._job.poll()
            _redraw_all(context)
            if status.running:
                return {'RUNNING_MODAL'}
            context.window_manager.event_timer_remove(self._timer)
            return self._finish(context, status)
        return self.guarded(context, step)

    def cancel(self, context) -> None:  # Blender closing / operator cancelled by the window manager
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
        deps.cancel_job()

    def _finish(self, context, status: deps.JobStatus) -> set[str]:
        if status.cancelled:
            deps.finish_job("Install cancelled")
            self.report({'WARNING'}, "Dependency install cancelled")
            return {'CANCELLED'}
        if status.returncode != 0:
            for line in status.tail:
                print("IDOL pip:", line, file=sys.stderr)
            errors = [ln for ln in status.tail if ln.strip().startswith("ERROR")]
            line = (errors or [ln for ln in status.tail if ln.strip()] or [f"exit code {status.returncode}"])[-1]
            deps.finish_job(f"pip failed: {line.strip()}")
            raise AddonError(f"pip failed (exit {status.returncode}): {line.strip()} - full log in the system console")
        deps.activate_private_site_dir(self._target)
        report = deps.report(refresh=True)
        if report.missing:
            deps.finish_job("Installed, but: " + report.missing_line())
            self.report({'WARNING'}, "pip finished, but: " + report.missing_line())
        else:
            deps.finish_job("Installed. Restart Blender if a module was imported before")
            self.report({'INFO'}, "IDOL dependencies installed")
        _redraw_all(context)
        return {'FINISHED'}


class IDOL_OT_cancel_dependency_install(IDOLOperator, bpy.types.Operator):
    """Stop the running dependency install"""
    bl_idname = "idol.cancel_dependency_install"
    bl_label = "Cancel Install"
    bl_options = {'REGISTER', 'INTERNAL'}

    @classmethod
    def poll(cls, context) -> bool:
        return deps.current_job() is not None

    def run(self, context, settings) -> set[str]:
        job = deps.current_job()
        if job is not None:
            job.cancel()  # the install operator's next timer tick reports it
        return {'FINISHED'}


class IDOL_OT_check_dependencies(IDOLOperator, bpy.types.Operator):
    """Look again for the required Python modules (after installing them yourself)"""
    bl_idname = "idol.check_dependencies"
    bl_label = "Check Again"
    bl_options = {'REGISTER', 'INTERNAL'}

    def run(self, context, settings) -> set[str]:
        deps.set_external_site_dir(addon_settings(context).external_site_packages)
        report = deps.report(refresh=True)
        if report.missing:
            self.report({'WARNING'}, report.missing_line())
        else:
            self.report({'INFO'}, "All IDOL dependencies found")
        return {'FINISHED'}


class IDOL_OT_copy_pip_command(IDOLOperator, bpy.types.Operator):
    """Copy the pip command to the clipboard, to run it yourself in a terminal"""
    bl_idname = "idol.copy_pip_command"
    bl_label = "Copy pip Command"
    bl_options = {'REGISTER', 'INTERNAL'}

    def run(self, context, settings) -> set[str]:
        text = command_text(install_settings(context).commands)
        context.window_manager.clipboard = text
        self.report({'INFO'}, "pip command copied to the clipboard")
        return {'FINISHED'}

