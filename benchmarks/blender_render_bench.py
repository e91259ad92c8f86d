"""Benchmark for Render Splats (not a test; the bpy module, headless).

Seconds per frame of `bpy.ops.idol.render_splats` over a keyframed frame range (default 50K
Gaussians, 640 x 896, PNG files written), and where the time goes, per frame:
  frame_set scene.frame_set: animation + depsgraph evaluation (Armature modifier, GN display)
  read      reading the posed Gaussians and the camera (main thread)
  raster    idol_core.render (the CPU "fast" C++ kernel when it builds, else pure torch)
  png       writing the PNG (atomic)
Wall times are medians; on a shared machine they mostly measure the neighbours (the load
average is printed).

    python benchmarks/blender_render_bench.py [--gaussians 50000] [--frames 5] [--size 640 896] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "addon_tests"), str(ROOT / "benchmarks")]
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="idol-render-bench-"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaussians", type=int, default=50_000)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--size", type=int, nargs=2, default=(640, 896), metavar=("W", "H"))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import bpy
    import torch
    from mathutils import Matrix

    import idol_blender
    from blender_pose_bench import _avatar
    from idol_blender.operators import render as R
    from idol_blender.scene import build_avatar_objects, smplx_pose_to_pose_bones
    from idol_core import conventions as C
    from idol_core.avatar.preview import orbit_camera
    from idol_core.body import joints as J
    from idol_core.io.images import write_image
    from idol_core.render import fast_kernel_available

    bpy.ops.wm.read_factory_settings(use_empty=True)
    idol_blender.register()
    try:
        av, body, source = _avatar(args.gaussians)
        rig, sp = build_avatar_objects(av, "bench", body=body, points_mode=False)
        scene = bpy.context.scene
        w, h = args.size
        lo, hi = av.means.min(0), av.means.max(0)
        cam = orbit_camera((lo + hi) / 2, float(hi[1] - lo[1]), 20.0, w, h)
        obj = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
        scene.collection.objects.link(obj)
        obj.matrix_world = Matrix(C.opencv_to_blender_camera_world(cam.world_to_camera.numpy()).tolist())
        for key, value in C.blender_intrinsics(cam.K.numpy(), w, h).items():
            setattr(obj.data, key, value)
        scene.camera = obj
        scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
        rng = np.random.default_rng(0)
        for f in range(1, args.frames + 1):
            smplx_pose_to_pose_bones(rig, rng.normal(0, 0.2, (J.NUM_JOINTS, 3)), rng.normal(0, 0.05, 3), keyframe=f)
        scene.frame_start, scene.frame_end = 1, args.frames
        kernel = fast_kernel_available()  # builds the C++ rasterizer once, outside the timings
        out = Path(tempfile.mkdtemp(prefix="idol-render-bench-out-"))

        # warm-up (first evaluation, torch start-up), then the operator end to end
        bpy.ops.idol.render_splats(frames='CURRENT', to_image=True, to_files=False)
        t, c = time.perf_counter(), time.process_time()
        bpy.ops.idol.render_splats(frames='RANGE', to_image=True, to_files=True, directory=str(out), file_prefix="b_")
        op_wall = (time.perf_counter() - t) / args.frames
        op_cpu = (time.process_time() - c) / args.frames

        settings = R.RenderSettings(tuple(range(1, args.frames + 1)), None, False, False, str(out), "x_", 'WHITE', True)
        parts = {"frame_set": [], "read": [], "raster": [], "png": []}
        for f in settings.frames:
            t = time.perf_counter()
            scene.frame_set(f)
            parts["frame_set"].append(time.perf_counter() - t)
            t = time.perf_counter()
            inp = R.prepare_frame(bpy.context, settings, f)
            parts["read"].append(time.perf_counter() - t)
            t = time.perf_counter()
            res = R.rasterize(inp)
            parts["raster"].append(time.perf_counter() - t)
            t = time.perf_counter()
            write_image(out / f"x_{f:04d}.png", res.rgb)
            parts["png"].append(time.perf_counter() - t)
        med = {k: float(np.median(v)) for k, v in parts.items()}
    finally:
        idol_blender.unregister()

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"avatar: {av.num_gaussians} Gaussians on the {source}; {w} x {h}; {args.frames} frames; "
          f"C++ kernel {'yes' if kernel else 'no (torch fallback)'}; torch threads {torch.get_num_threads()}; "
          f"bpy {bpy.app.version_string}, {os.cpu_count()} CPUs, load average {load:.1f}")
    print(f"Render Splats operator: {op_wall:.3f} s per frame wall ({op_cpu:.3f} s CPU, all threads)")
    print("per frame (median): " + ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in med.items()))
    if args.json:
        args.json.write_text(json.dumps({"gaussians": av.num_gaussians, "size": [w, h], "frames": args.frames,
                                         "operator_s_per_frame": op_wall, "operator_cpu_s_per_frame": op_cpu,
                                         "parts_median_s": med, "cpp_kernel": kernel, "load_average": load,
                                         "cpus": os.cpu_count(), "blender": bpy.app.version_string}, indent=2))


if __name__ == "__main__":
    main()
