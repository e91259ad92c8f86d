"""Blender-side half of scripts/blender_gui_screenshots.sh: drive a REAL Blender window and
save screenshots of the IDOL add-on (a developer tool; not run by CI or the tests).

    blender SCENE.blend --python scripts/blender_gui_screenshots.py -- --out DIR --photo PHOTO \
        [--frame 459] [--shots prefs,sidebar,viewport,reconstruct,prefs_again] [--shading MATERIAL]

Needs an X display (Xvfb is fine), xwd + ImageMagick's convert, xdotool, and the add-on
installed and enabled as an extension. Everything runs from a timer on Blender's main loop, so
the window really draws between steps (shots in this order, each optional):

- prefs:       Preferences > Add-ons, search "IDOL", the add-on expanded (dependency status);
               with get_extensions also Preferences > Get Extensions;
- sidebar:     the avatar posed by its baked clip at --frame, the N sidebar on the IDOL tab
               (clicked with xdotool: Region.active_panel_category is read-only), photo picked;
- viewport:    the same view, sidebar closed, bones as wires;
- reconstruct: Reconstruct pressed (INVOKE_DEFAULT) with the photo, shot after 3 x --settle;
- prefs_again: the Preferences page once more (Blender computes the extension policy warnings
               on the first display, so this one lists what the session imported meanwhile);
               with --import-core idol_core and its sub-modules are imported first (as
               Reconstruct would) and the warnings Blender computes are written to the log;
- press:       Reconstruct really pressed in the window, for a scene with no avatar yet: the
               sidebar on the IDOL tab with the photo picked (shot `ready`), the Reconstruct
               button found under the mouse (moved with xdotool; `ui.copy_python_command_button`
               names the button it hovers, as Ctrl+Shift+C would) and clicked with xdotool
               (a real X button event: Blender invokes the operator itself, INVOKE_DEFAULT, in
               the sidebar's context). Then, while the modal job runs: `progress` (sidebar +
               status bar) after --progress-after s; its stages and the seconds from the click
               to the end go to the log; `done_1` .. `done_6` once a second after the job ends
               (the operator's report in the status bar; the reports are also read from an Info editor into the log),
               or `error` if no avatar was made; the new avatar framed, bones as wires, the
               sidebar open: `reconstructed_solid` after --settle s, then `reconstructed` in
               --shading after --final-settle s.

Shots are the X server's framebuffer (xwd): bpy.ops.screen.screenshot reads the GL front
buffer, which is black with Mesa llvmpipe on Xvfb. Blender quits when done; exit code 1 on
failure (the log is DIR/gui_shots.log).

The IDOL sub-panels are registered DEFAULT_CLOSED (collapsed). For the sidebar shot they are
re-registered without that flag before the sidebar first draws them, which is what clicking
their headers would do (Blender has no Python API for a panel's open state).
"""
from __future__ import annotations

import argparse
import math
import shlex
import subprocess
import sys
import time
import traceback
from pathlib import Path

import bpy
from mathutils import Matrix, Vector


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="blender_gui_screenshots.py")
    p.add_argument("--out", required=True)
    p.add_argument("--photo", required=True)
    p.add_argument("--frame", type=int, default=None, help="the scene frame for the avatar shots (default: as is)")
    p.add_argument("--shots", default="prefs,sidebar,viewport",
                   help="comma list of prefs, get_extensions, sidebar, viewport, reconstruct, press, prefs_again "
                        "(run in this order)")
    p.add_argument("--prefix", default="blender_gui_")
    p.add_argument("--shading", default="SOLID", choices=("SOLID", "MATERIAL"))
    p.add_argument("--view-yaw", type=float, default=-30.0, help="degrees about Z from the avatar's front")
    p.add_argument("--zoom", type=float, default=1.4, help="view distance / avatar height")
    p.add_argument("--settle", type=float, default=8.0, help="seconds of redraws before each shot")
    p.add_argument("--progress-after", type=float, default=20.0,
                   help="press: seconds after the click for the progress shot")
    p.add_argument("--final-settle", type=float, default=90.0,
                   help="press: seconds of redraws before the `reconstructed` shot (Material Preview "
                        "of 50K splats takes about a minute to draw with software GL)")
    p.add_argument("--job-timeout", type=float, default=900.0, help="press: give up after this many seconds")
    p.add_argument("--import-core", action="store_true",
                   help="before prefs_again: import idol_core's modules and log the extension policy warnings")
    return p.parse_args(argv)


ARGS = parse_args()
OUT = Path(ARGS.out)
OUT.mkdir(parents=True, exist_ok=True)
LOG = []


def log(msg: str) -> None:
    line = f"[gui-shots {time.strftime('%H:%M:%S')}] {msg}"
    LOG.append(line)
    print(line, flush=True)


def addon_module() -> str:
    for name in bpy.context.preferences.addons.keys():
        if name.endswith("idol_blender"):
            return name
    raise RuntimeError("the IDOL add-on is not enabled (install it as an extension first)")


def main_window_and_view():
    win = bpy.context.window_manager.windows[0]
    for area in win.screen.areas:
        if area.type == 'VIEW_3D':
            region = next(r for r in area.regions if r.type == 'WINDOW')
            return win, area, region
    raise RuntimeError("no 3D viewport in the first window")


def open_idol_subpanels() -> None:
    """Re-register the IDOL sub-panels without DEFAULT_CLOSED (= clicking their headers)."""
    mod = sys.modules[addon_module()]
    from importlib import import_module

    reg = import_module(mod.__name__ + ".registration")
    panels = [c for c in reg.classes if issubclass(c, bpy.types.Panel) and getattr(c, "bl_parent_id", "")]
    for cls in reversed(panels):
        bpy.utils.unregister_class(cls)
    for cls in panels:
        cls.bl_options = set(cls.bl_options) - {'DEFAULT_CLOSED'}
        bpy.utils.register_class(cls)
    log(f"sub-panels opened: {[c.__name__ for c in panels]}")


def frame_avatar(area, region, shading: str | None = None) -> None:
    """3/4 front view of the posed avatar, the sidebar open on the IDOL tab."""
    scene = bpy.context.scene
    shading = shading or ARGS.shading
    if ARGS.frame is not None:
        scene.frame_set(ARGS.frame)
    rig = next(o for o in scene.objects if o.type == 'ARMATURE')
    splats = next(o for o in scene.objects if o.type == 'MESH' and o.name.endswith("_splats"))
    heads = [rig.matrix_world @ pb.head for pb in rig.pose.bones]
    lo = Vector((min(h.x for h in heads), min(h.y for h in heads), min(h.z for h in heads)))
    hi = Vector((max(h.x for h in heads), max(h.y for h in heads), max(h.z for h in heads)))
    centre = (lo + hi) / 2
    space = area.spaces.active
    space.show_region_ui = True
    space.overlay.show_bones = True
    space.shading.type = shading
    if shading == 'SOLID':
        space.shading.light = 'FLAT'  # the splat colours already contain the lighting
        space.shading.color_type = 'OBJECT'  # = the avatar's mean colour (docs/BLENDER_SCENE.md)
    r3d = space.region_3d
    r3d.view_perspective = 'PERSP'
    # Look at the avatar's front from its front-left, slightly above. Facing = left x up (the
    # SMPL-X body's left is its +X; at rest that gives Blender's front, -Y).
    pb = rig.pose.bones
    left = (rig.matrix_world @ pb["left_hip"].head) - (rig.matrix_world @ pb["right_hip"].head)
    left.z = 0.0
    front = left.normalized().cross(Vector((0.0, 0.0, 1.0)))
    eye_dir = Matrix.Rotation(math.radians(ARGS.view_yaw), 3, 'Z') @ front
    eye_dir.z = math.tan(math.radians(8))
    r3d.view_rotation = eye_dir.normalized().to_track_quat('Z', 'Y')
    r3d.view_location = centre
    r3d.view_distance = max(2.2, ARGS.zoom * (hi.z - lo.z + 0.3))
    for o in scene.objects:
        o.select_set(False)
    rig.select_set(True)
    bpy.context.view_layer.objects.active = rig
    log(f"frame {scene.frame_current}, {shading}, rig {rig.name}, splats {splats.name}, view centre {tuple(round(c, 2) for c in centre)}")


def pick_photo() -> None:
    img = bpy.data.images.load(str(Path(ARGS.photo).resolve()), check_existing=True)
    bpy.context.scene.idol.image = img
    img.preview_ensure()
    log(f"photo: {img.name} {tuple(img.size)}")


def screenshot(name: str) -> None:
    """The X server's framebuffer (xwd | convert): bpy.ops.screen.screenshot reads back the GL
    front buffer, which is black with Mesa llvmpipe on Xvfb."""
    path = OUT / f"{ARGS.prefix}{name}.png"
    subprocess.run(f"xwd -root -silent | convert xwd:- png:{shlex.quote(str(path))}", shell=True, check=True)
    log(f"screenshot {path}")


def xdotool(*args: str) -> None:
    subprocess.run(["xdotool", *args], check=True)


def region_x11(win, region, fx: float, fy_from_top: float) -> tuple[int, int]:
    """A point in a region as X11 root coordinates (the window sits at 0,0 on the bare Xvfb)."""
    x = region.x + fx
    y = win.height - (region.y + region.height) + fy_from_top
    return int(x), int(y)


def park_mouse(win) -> None:
    """Over the status bar's empty middle: no tooltip or hover highlight in the shots."""
    xdotool("mousemove", str(win.width // 3), str(win.height - 4))


def select_sidebar_tab(win, area, category: str = "IDOL"):
    """Region.active_panel_category is read-only in 4.3: click down the sidebar's tab strip
    (real X events through xdotool) until the IDOL tab is the active one."""
    ui = next(r for r in area.regions if r.type == 'UI')
    scale = bpy.context.preferences.system.ui_scale
    for dy in range(int(12 * scale), int(420 * scale), int(16 * scale)):
        if ui.active_panel_category == category:
            log(f"sidebar tab: {category}")
            return
        x, y = region_x11(win, ui, ui.width - 10 * scale, dy)
        xdotool("mousemove", str(x), str(y), "click", "1")
        yield 0.5
    if ui.active_panel_category != category:
        raise RuntimeError(f"could not reach the sidebar tab {category!r} (now {ui.active_panel_category!r})")


def show_preferences(win) -> None:
    """Turn the 3D viewport area into the Preferences editor, Add-ons section, IDOL expanded."""
    module = addon_module()
    _, area, _ = main_window_and_view()
    area.ui_type = 'PREFERENCES'
    prefs = bpy.context.preferences
    prefs.active_section = 'ADDONS'
    wm = bpy.context.window_manager
    wm.addon_search = "IDOL"
    import addon_utils

    addon_utils.modules(refresh=False)  # what addon_expand reads and toggles
    mod = addon_utils.addons_fake_modules.get(module)
    expanded = mod is not None and addon_utils.module_bl_info(mod).get("show_expanded", False)
    if not expanded:  # addon_expand toggles: a second Preferences shot keeps the entry open
        with bpy.context.temp_override(window=win, area=area):
            try:
                bpy.ops.preferences.addon_expand(module=module)
            except Exception as e:  # noqa: BLE001 - report and go on with a collapsed entry
                log(f"addon_expand failed: {e}")
    # Maximise the Preferences area so the whole add-on entry fits.
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screen_full_area()
    log(f"preferences: Add-ons, search 'IDOL', {module} expanded")


def import_core_and_log_policy_warnings() -> None:
    """Import idol_core and every sub-module that imports here (missing optional modules such as
    mediapipe are skipped), then log where idol_core came from and Blender's policy warnings."""
    import importlib
    import pkgutil

    import addon_utils
    import idol_core

    done, failed = 0, []
    for m in pkgutil.walk_packages(idol_core.__path__, "idol_core."):
        try:
            importlib.import_module(m.name)
            done += 1
        except Exception as e:  # noqa: BLE001 - a missing optional dependency
            failed.append(f"{m.name} ({type(e).__name__})")
    log(f"idol_core {idol_core.__version__} from {idol_core.__file__}: {done} modules imported, "
        f"{len(failed)} not ({', '.join(failed[:6])}{'...' if len(failed) > 6 else ''})")
    addon_utils._extensions_warnings_get._is_first = True
    warnings = addon_utils._extensions_warnings_get()
    log(f"extension policy warnings: {dict(warnings) or 'none'}")


def press_reconstruct(win, area, region) -> None:
    with bpy.context.temp_override(window=win, area=area, region=region):
        r = bpy.ops.idol.reconstruct('INVOKE_DEFAULT')
    log(f"idol.reconstruct -> {r}")


def leave_preferences(win) -> None:
    """Back to Previous, then the Preferences area is a 3D viewport again (its view kept)."""
    area = next(a for a in win.screen.areas if a.ui_type == 'PREFERENCES')
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.back_to_previous()
    area = next(a for a in win.screen.areas if a.ui_type == 'PREFERENCES')
    area.ui_type = 'VIEW_3D'


def addon_submodule(name: str):
    from importlib import import_module

    return import_module(sys.modules[addon_module()].__name__ + "." + name)


def find_button(win, area, python_command: str):
    """Move the mouse (xdotool) down the middle of the sidebar until the button under it is the
    one whose Python command starts with `python_command` (ui.copy_python_command_button, what
    Ctrl+Shift+C over a button does, names the hovered button). Returns its X11 position."""
    ui = next(r for r in area.regions if r.type == 'UI')
    wm = bpy.context.window_manager
    scale = bpy.context.preferences.system.ui_scale
    step = max(6, int(8 * scale))
    for dy in range(int(30 * scale), ui.height - step, step):
        x, y = region_x11(win, ui, ui.width * 0.45, dy)
        xdotool("mousemove", str(x), str(y))
        yield 0.25
        wm.clipboard = ""
        try:
            with bpy.context.temp_override(window=win, area=area, region=ui):
                bpy.ops.ui.copy_python_command_button()
        except RuntimeError:  # poll: no button with an operator under the mouse
            continue
        if wm.clipboard.startswith(python_command):
            log(f"button {wm.clipboard!r} under the mouse at X11 ({x}, {y})")
            return x, y
    raise RuntimeError(f"no {python_command} button found in the sidebar")


def sidebar_with_photo(win, area, shot: str):
    """Pick the photo, show the sidebar's IDOL tab with its thumbnail, take the shot `shot`."""
    pick_photo()
    yield 2.0
    yield from select_sidebar_tab(win, area)
    park_mouse(win)
    yield ARGS.settle
    bpy.context.scene.idol.image.preview_ensure()
    yield ARGS.settle
    screenshot(shot)


def press_reconstruct_in_window(win, area):
    """The sidebar on the IDOL tab, the photo picked; Reconstruct clicked with xdotool; the modal
    job followed to its end with shots on the way (see the module docstring)."""
    scene = bpy.context.scene
    space = area.spaces.active
    space.show_region_ui = True
    yield from sidebar_with_photo(win, area, "ready")
    recon = addon_submodule("operators.reconstruct")
    before = {o.name for o in scene.objects}
    x, y = yield from find_button(win, area, "bpy.ops.idol.reconstruct")
    xdotool("mousemove", str(x), str(y), "click", "1")
    t0 = time.monotonic()
    yield 0.5
    park_mouse(win)
    yield 1.0
    job = recon.job_for(scene)
    if job is None:
        yield 3.0
        screenshot("error")
        raise RuntimeError("Reconstruct was clicked but no job is running (see the error shot)")
    log(f"Reconstruct clicked: job running, stage {job.state().stage!r}")
    shot_progress, last = False, ""
    while recon.job_for(scene) is not None:
        st = job.state()
        el = time.monotonic() - t0
        if st.stage != last:
            log(f"  {el:6.1f} s  {st.stage} ({100 * st.fraction:.0f} %)")
            last = st.stage
        if not shot_progress and el >= ARGS.progress_after:
            screenshot("progress")
            log(f"  progress shot at {el:.1f} s: {st.stage} ({100 * st.fraction:.0f} %)")
            shot_progress = True
        if el > ARGS.job_timeout:
            raise RuntimeError(f"Reconstruct still running after {el:.0f} s")
        yield 0.5
    t1 = time.monotonic() - t0
    st = job.state()
    new = sorted({o.name for o in scene.objects} - before)
    log(f"Reconstruct ended after {t1:.1f} s (click to the end of the modal job): new objects {new}, "
        f"error {st.error!r}, cancelled {st.cancelled}")
    if st.result is not None:
        r = st.result
        log(f"  result: {r.avatar.num_gaussians} Gaussians, timings "
            f"{ {k: round(v, 1) for k, v in r.timings.items()} }, files {sorted(r.files)}")
    # The operator's report shows in the status bar for a while: one shot per second (and a
    # synchronous redraw of the whole window before the first).
    with bpy.context.temp_override(window=win):
        bpy.ops.wm.redraw_timer(type='DRAW_WIN_SWAP', iterations=1)
    for i in range(1, 7):
        screenshot(f"done_{i}")
        yield 1.0
    if not any(n.endswith("_splats") for n in new):
        yield 2.0
        screenshot("error")
        raise RuntimeError("Reconstruct ended without an avatar (see the error shot)")
    log(f"reports: {info_reports(win)}")
    view = next(r for r in area.regions if r.type == 'WINDOW')
    frame_avatar(area, view, 'SOLID')
    for o in scene.objects:  # the bones as wires: the splats stay visible
        if o.type == 'ARMATURE':
            o.data.display_type = 'WIRE'
    park_mouse(win)
    yield ARGS.settle
    screenshot("reconstructed_solid")
    frame_avatar(area, view)
    t2 = time.monotonic()
    yield ARGS.final_settle
    screenshot("reconstructed")
    log(f"reconstructed shot {time.monotonic() - t2:.0f} s after switching to {ARGS.shading}")


def info_reports(win) -> list[str]:
    """The session's reports (what the status bar showed), read from an Info editor: the
    timeline area becomes one for a moment, Select All + Copy, the clipboard read."""
    area = next((a for a in win.screen.areas if a.type in {'DOPESHEET_EDITOR', 'TIMELINE'}), None)
    if area is None:
        return []
    old, wm = area.ui_type, bpy.context.window_manager
    area.ui_type = 'INFO'
    try:
        region = next(r for r in area.regions if r.type == 'WINDOW')
        wm.clipboard = ""
        with bpy.context.temp_override(window=win, area=area, region=region):
            bpy.ops.info.select_all(action='SELECT')
            bpy.ops.info.report_copy()
        return [line for line in wm.clipboard.splitlines() if line.strip() and not line.startswith("bpy.")]
    except Exception as e:  # noqa: BLE001 - only for the log
        return [f"(could not read the Info log: {e})"]
    finally:
        area.ui_type = old


def steps():
    """Generator of (seconds to wait before the next step). Order: preferences (as after
    installing the extension), sidebar, viewport, Reconstruct pressed, preferences again."""
    win, area, region = main_window_and_view()
    log(f"Blender {bpy.app.version_string}, window {win.width}x{win.height}, add-on {addon_module()}")
    shots = ARGS.shots.split(",")
    if "prefs" in shots:
        show_preferences(win)
        park_mouse(win)
        yield ARGS.settle
        screenshot("preferences")
        if "get_extensions" in shots:  # Preferences > Get Extensions (where Install from Disk is)
            bpy.context.preferences.active_section = 'EXTENSIONS'
            yield ARGS.settle
            screenshot("get_extensions")
        leave_preferences(win)
        win, area, region = main_window_and_view()
    if "sidebar" in shots:
        open_idol_subpanels()
        frame_avatar(area, region)
        yield from sidebar_with_photo(win, area, "sidebar")
    if "viewport" in shots:
        frame_avatar(area, region)
        area.spaces.active.show_region_ui = False
        for o in bpy.context.scene.objects:  # the bones as thin wires, nothing selected
            o.select_set(False)
            if o.type == 'ARMATURE':
                o.data.display_type = 'WIRE'
        park_mouse(win)
        yield ARGS.settle
        screenshot("viewport")
    if "reconstruct" in shots:
        space = area.spaces.active
        space.show_region_ui = True
        rig = next(o for o in bpy.context.scene.objects if o.type == 'ARMATURE')
        rig.data.display_type = 'OCTAHEDRAL'
        press_reconstruct(win, area, region)
        park_mouse(win)
        yield 3 * ARGS.settle
        screenshot("reconstruct")
    if "press" in shots:
        win, area, region = main_window_and_view()
        yield from press_reconstruct_in_window(win, area)
    if "prefs_again" in shots:
        if ARGS.import_core:
            import_core_and_log_policy_warnings()
        show_preferences(win)
        park_mouse(win)
        yield ARGS.settle
        screenshot("preferences_again")


_GEN = None
FAILED = False


def tick():
    global _GEN, FAILED
    try:
        if _GEN is None:
            _GEN = steps()
        return next(_GEN)
    except StopIteration:
        log("done")
    except Exception:  # noqa: BLE001 - a developer tool: print and quit with code 1
        FAILED = True
        log("FAILED:\n" + traceback.format_exc())
    (OUT / "gui_shots.log").write_text("\n".join(LOG) + "\n", encoding="utf-8")
    bpy.app.timers.register(_quit, first_interval=0.5)
    return None


def _quit():
    if FAILED:
        import os

        os._exit(1)
    bpy.ops.wm.quit_blender()
    return None


bpy.app.timers.register(tick, first_interval=3.0)
