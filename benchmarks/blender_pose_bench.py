"""Benchmark for the avatar in the Blender scene (not a test; the bpy module, headless).

(a) seconds to build `<name>_rig` + `<name>_splats` from an Avatar (build_avatar_objects: shape
    baking, armature, mesh, vertex groups, attributes, display). Target: a few seconds.
(b) seconds per frame for the depsgraph to evaluate a NEW pose of the splat object (a random
    SMPL-X pose set on the rig, then depsgraph.update()), for the three display modes (splats =
    oriented instanced ellipsoids, points = point cloud, gaussian = the Gaussian mode's posed
    icosahedron proxies with the camera's low-pass; a scene camera is added for it), plus the Armature-modifier-only
    baseline. Target <= 40 ms at 200K Gaussians (rotation records: docs/BLENDER_SCENE.md). Wall time (median, min) and process CPU time
    (all threads) are both printed: on a shared machine the wall time mostly measures the
    neighbours; the load average is printed too. Viewport drawing is NOT included.
(c) with --photo: reconstruct-to-scene, what the Reconstruct button does without its worker
    thread: idol_core's reconstruct (default model, the add-on's default Gaussian count) + the
    objects built and posed to the photo, in seconds per stage.

    python benchmarks/blender_pose_bench.py [--gaussians 200000] [--frames 20] [--photo JPG]
        [--model tiny] [--json out.json]

The avatar is built with idol_core (UV-sampled surface, computed skinning weights, a shape) on
the free body when its asset exists, else on the synthetic body of addon_tests/test_scene_build.py.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "addon_tests")]


def _avatar(n: int, seed: int = 0):
    from idol_core.avatar.build import build_avatar
    from idol_core.body.free_body import ASSET_PATH
    from idol_core.body.sampling import sample_surface_by_uv

    if ASSET_PATH.is_file():
        from idol_core.body import load_body

        body, source = load_body("free"), "free body"
    else:
        from test_scene_build import synthetic_body

        body, source = synthetic_body(), "synthetic body (free body asset not built)"
    rng = np.random.default_rng(seed)
    s = sample_surface_by_uv(body, n, seed=seed)
    betas = rng.uniform(-1, 1, body.num_betas)
    av = build_avatar(body, s, colors=s.uv[:, [0, 1, 0]], betas=betas, offsets=rng.normal(0, 0.003, (len(s), 3)),
                      rotation_aa=rng.normal(0, 1, (len(s), 3)))
    return av, body, source


def _frames(dg, rig, frames: int, rng) -> dict[str, float]:
    from idol_blender.scene import smplx_pose_to_pose_bones
    from idol_core.body import joints as J

    dg.update()
    wall, cpu = [], []
    for _ in range(frames):
        smplx_pose_to_pose_bones(rig, rng.normal(0, 0.25, (J.NUM_JOINTS, 3)), rng.normal(0, 0.1, 3))
        t0, c0 = time.perf_counter(), time.process_time()
        dg.update()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"wall_median_ms": 1000 * float(np.median(wall)), "wall_min_ms": 1000 * float(np.min(wall)),
            "cpu_median_ms": 1000 * float(np.median(cpu))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaussians", type=int, default=200_000)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--photo", type=Path, help="also time reconstruct-to-scene on this photo")
    ap.add_argument("--model", default="tiny", help="model for --photo (default: the embedded tiny network)")
    args = ap.parse_args()

    import bpy

    from idol_blender.scene import build_avatar_objects, nodes
    from idol_blender.scene.splats import num_records

    bpy.ops.wm.read_factory_settings(use_empty=True)
    t = time.perf_counter()
    av, body, source = _avatar(args.gaussians)
    t_avatar = time.perf_counter() - t
    t, c = time.perf_counter(), time.process_time()
    rig, sp = build_avatar_objects(av, "bench", body=body, points_mode=False)
    build = {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c}
    t = time.perf_counter()
    dg = bpy.context.evaluated_depsgraph_get()  # evaluates the new objects
    dg.update()
    first_eval = time.perf_counter() - t

    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0.0, -4.0, 1.0), (np.radians(90), 0.0, 0.0)
    bpy.context.scene.camera = cam
    rng = np.random.default_rng(1)
    mod = sp.modifiers["IDOL Splats"]
    results = {}
    for label in ("armature only", "splats", "points", "gaussian", "splats (again)"):
        mod.show_viewport = label != "armature only"
        nodes.set_display_mode(sp, {"points": 'POINTS', "gaussian": 'GAUSSIAN'}.get(label, 'SPLATS'))
        results[label] = _frames(dg, rig, args.frames, rng)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"avatar: {av.num_gaussians} Gaussians on the {source} (made in {t_avatar:.1f} s, not timed below); "
          f"bpy {bpy.app.version_string}, {os.cpu_count()} CPUs, load average {load:.1f}")
    print(f"build_avatar_objects: {build['wall_s']:.2f} s wall, {build['cpu_s']:.2f} s CPU; first evaluation {first_eval:.2f} s; "
          f"{num_records(sp.data)} rotation records")
    print(f"{'per new pose':18s} {'wall median':>12s} {'wall min':>10s} {'CPU median':>11s}   (target <= 40 ms)")
    for label, r in results.items():
        print(f"{label:18s} {r['wall_median_ms']:9.1f} ms {r['wall_min_ms']:7.1f} ms {r['cpu_median_ms']:8.1f} ms")
    to_scene = _reconstruct_to_scene(args.photo, args.model) if args.photo else None
    if args.json:
        args.json.write_text(json.dumps({"gaussians": av.num_gaussians, "body": source, "build": build, "first_eval_s": first_eval,
                                         "per_frame": results, "load_average": load, "cpus": os.cpu_count(),
                                         "blender": bpy.app.version_string, "reconstruct_to_scene": to_scene}, indent=2))


def _reconstruct_to_scene(photo: Path, model: str) -> dict:
    """(c): reconstruct + build_avatar_objects + pose to the photo, as the operator runs them."""
    import tempfile

    import bpy

    from idol_blender.preferences import DEFAULTS
    from idol_blender.scene import build_avatar_objects, smplx_pose_to_pose_bones
    from idol_core.body import load_body
    from idol_core.fit.api import FIT_THREADS
    from idol_core.pipeline.reconstruct import ReconstructOptions, reconstruct

    n = DEFAULTS.num_gaussians
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with tempfile.TemporaryDirectory() as tmp:
        reconstruct(photo, Path(tmp) / "warm", ReconstructOptions(model=model, num_gaussians=n, fit_threads=FIT_THREADS))  # imports, graphs
        t0 = time.perf_counter()
        res = reconstruct(photo, Path(tmp) / "run", ReconstructOptions(model=model, num_gaussians=n, fit_threads=FIT_THREADS))
        t1 = time.perf_counter()
        rig, _ = build_avatar_objects(res.avatar, "photo", bpy.context.collection, body=load_body("free"))
        smplx_pose_to_pose_bones(rig, res.fit.params.pose_tensor()[0].numpy(), None)
        bpy.context.evaluated_depsgraph_get().update()
        t2 = time.perf_counter()
    out = {"gaussians": n, "model": res.avatar.meta.get("model"), "reconstruct_s": t1 - t0, "scene_s": t2 - t1,
           "total_s": t2 - t0, "stages_s": res.timings}
    print(f"reconstruct-to-scene ({photo.name}, {out['model']}, {n} Gaussians): {out['total_s']:.1f} s = "
          f"reconstruct {out['reconstruct_s']:.1f} s (" + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items())
          + f") + objects, pose, first evaluation {out['scene_s']:.1f} s")
    return out


if __name__ == "__main__":
    main()
