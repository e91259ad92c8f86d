"""Inside a real Blender window (see eevee_viewport_time.sh): viewport frame time of the
avatar in the Gaussian mode, Material Preview (EEVEE), looking through the scene camera.

    blender SCENE.blend --python scripts/eevee_viewport_time.py -- OUT_DIR [draws [noimage]]

Waits for the shaders to compile, then times `wm.redraw_timer(type='DRAW')` of the 3D view's
main region (one EEVEE viewport sample per draw; the first draws after a change are the cost of
a new frame), writes OUT_DIR/viewport_time.json and, after the timed draws, a viewport render
(render.opengl: the same Material Preview drawing at the render resolution) as viewport.png.
"""
import json
import os
import sys
import time

import bpy

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
OUT = argv[0] if argv else "/tmp"
DRAWS = int(argv[1]) if len(argv) > 1 else 8
IMAGE = len(argv) < 3 or argv[2] != "noimage"  # the viewport render takes minutes in software GL
T0 = time.perf_counter()
state = {"phase": "setup", "times": []}


def log(msg):
    print(f"[eevee-viewport] {time.perf_counter() - T0:7.1f} s {msg}", flush=True)


def view3d():
    win = bpy.context.window_manager.windows[0]
    area = max((a for a in win.screen.areas if a.type == 'VIEW_3D'), key=lambda a: a.width * a.height)
    region = next(r for r in area.regions if r.type == 'WINDOW')
    return win, area, region


def compiling():
    try:
        return bpy.app.is_job_running('SHADER_COMPILATION')
    except (TypeError, ValueError):
        return False


def step():
    win, area, region = view3d()
    space = area.spaces.active
    if state["phase"] == "setup":
        with bpy.context.temp_override(window=win, area=area):
            bpy.ops.screen.screen_full_area()
        win, area, region = view3d()
        space = area.spaces.active
        space.shading.type = 'MATERIAL'
        space.overlay.show_overlays = False
        space.region_3d.view_perspective = 'CAMERA'
        with bpy.context.temp_override(window=win, area=area, region=region):
            bpy.ops.view3d.view_center_camera()
        state["phase"], state["t_setup"] = "compile", time.perf_counter()
        log(f"Material Preview through the camera, {area.width}x{area.height} px view")
        return 1.0
    with bpy.context.temp_override(window=win, area=area, region=region):
        t = time.perf_counter()
        bpy.ops.wm.redraw_timer(type='DRAW', iterations=1)
        dt = time.perf_counter() - t
    if state["phase"] == "compile":
        if compiling() or time.perf_counter() - state["t_setup"] < 5:
            log(f"compiling (draw {dt * 1000:.0f} ms)")
            return 2.0
        state["phase"], state["compiled_s"] = "time", time.perf_counter() - state["t_setup"]
        log(f"shaders ready after {state['compiled_s']:.1f} s")
        return 0.1
    state["times"].append(dt)
    log(f"draw {len(state['times'])}: {dt * 1000:.0f} ms")
    if len(state["times"]) < DRAWS:
        return 0.01
    # The window's own pixels read back black under llvmpipe/Xvfb (docs/BLENDER_GUI.md): the
    # image is a viewport render instead (View > Viewport Render Image: the same EEVEE
    # Material Preview drawing, at the render resolution, the scene's viewport samples).
    state["viewport_render_s"] = None
    if IMAGE:
        t = time.perf_counter()
        with bpy.context.temp_override(window=win, area=area, region=region):
            bpy.ops.render.opengl(write_still=False)
        state["viewport_render_s"] = time.perf_counter() - t
        bpy.data.images["Render Result"].save_render(os.path.join(OUT, "viewport.png"))
    sp = [o for o in bpy.data.objects if o.type == 'MESH' and "IDOL Splats" in o.modifiers]
    res = {"blender": bpy.app.version_string, "view_px": [area.width, area.height], "draw_s": state["times"],
           "median_draw_s": sorted(state["times"])[len(state["times"]) // 2], "shader_compile_s": state["compiled_s"],
           "viewport_render_s": state["viewport_render_s"], "viewport_samples": bpy.context.scene.eevee.taa_samples,
           "gaussians": [o.data.get("idol_num_gaussians") for o in sp], "renderer": bpy.app.build_platform.decode() if isinstance(bpy.app.build_platform, bytes) else ""}
    try:
        import gpu
        res["gpu"] = [gpu.platform.vendor_get(), gpu.platform.renderer_get(), gpu.platform.version_get()]
    except Exception as ex:  # noqa: BLE001
        res["gpu"] = str(ex)
    with open(os.path.join(OUT, "viewport_time.json"), "w") as f:
        json.dump(res, f, indent=2)
    log(f"done: median {res['median_draw_s'] * 1000:.0f} ms per draw")
    bpy.ops.wm.quit_blender()
    return None


bpy.app.timers.register(step, first_interval=3.0)
