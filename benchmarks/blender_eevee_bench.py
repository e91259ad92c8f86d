"""EEVEE render of the Gaussian display mode vs Render Splats (not a test; the bpy module, headless).

Reconstructs the bundled photo (the embedded `tiny` network, --gaussians Gaussians), builds the
avatar in an empty scene posed to the photo, puts a camera in front of it (or --yaw degrees
around it), then renders the same camera and frame twice at --size px square:
  * Render Splats (idol_core's exact Gaussian rasteriser, white background), and
  * EEVEE (F12, `render.render`) with the display in Gaussian mode, white world, Standard view
    transform, --samples render samples, material render method --method (DITHERED | BLENDED),
and prints the PSNR (sRGB 8-bit, whole image and inside the avatar's bounding box: pixels not white in Render Splats), the
EEVEE seconds per frame (first frame = shader compilation + render; then a re-render with the
same samples, and one with 1 sample: the cost of drawing the quads once) and writes both images
and a side-by-side PNG to --out.

    python benchmarks/blender_eevee_bench.py [--gaussians 50000] [--size 512] [--samples 64]
        [--method DITHERED] [--yaw 0] [--out out/eevee] [--json out.json] [--skip-eevee-timing]
        [--no-dilation] [--save scene.blend [--display POINTS] [--save-only]]

Headless EEVEE in the bpy module runs on whatever OpenGL it finds (here: Mesa's llvmpipe over
EGL, software): seconds per frame are that machine's, not a GPU's.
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
sys.path[:0] = [str(ROOT)]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 10 * np.log10(1.0 / max(mse, 1e-12))


def _read_png(path: Path) -> np.ndarray:
    from idol_core.io.images import read_image

    return np.asarray(read_image(str(path)).rgb, dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaussians", type=int, default=50_000)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--method", default="DITHERED", choices=("DITHERED", "BLENDED"))
    ap.add_argument("--yaw", type=float, default=0.0, help="camera azimuth around the avatar, degrees (0 = front)")
    ap.add_argument("--photo", type=Path, default=ROOT / "examples/photos/pose2sim_cam01_frame000.jpg")
    ap.add_argument("--out", type=Path, default=ROOT / "out/eevee")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--save", type=Path, help="also save the scene (camera, Gaussian mode, EEVEE settings) as this .blend")
    ap.add_argument("--no-dilation", action="store_true", help="Gaussian mode without the 0.3 px^2 low-pass")
    ap.add_argument("--skip-eevee-timing", action="store_true", help="only the first EEVEE frame")
    ap.add_argument("--display", default="GAUSSIAN", choices=("GAUSSIAN", "POINTS", "SPLATS"),
                    help="display mode of the saved scene (--save; the renders always use GAUSSIAN)")
    ap.add_argument("--save-only", action="store_true", help="with --save: save the scene and stop (no renders)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    import bpy
    import tempfile

    from idol_blender.operators import render as R
    from idol_blender.scene import build_avatar_objects, nodes, smplx_pose_to_pose_bones
    from idol_core.io.images import write_image
    from idol_core.fit.api import FIT_THREADS
    from idol_core.pipeline.reconstruct import ReconstructOptions, reconstruct

    bpy.ops.wm.read_factory_settings(use_empty=True)
    with tempfile.TemporaryDirectory() as tmp:
        opts = ReconstructOptions(model="tiny", num_gaussians=args.gaussians, fit_threads=FIT_THREADS)
        res = reconstruct(args.photo, Path(tmp) / "run", opts)
    rig, sp = build_avatar_objects(res.avatar, "avatar", bpy.context.collection, body=res.body, points_mode=False)
    smplx_pose_to_pose_bones(rig, res.fit.params.pose_tensor()[0].numpy(), None)
    mat = nodes.ensure_gaussian_material()
    nodes.set_transparent_render_method(mat, args.method)
    scene = bpy.context.scene
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()

    # A camera framing the posed avatar (Blender -y = the character's front), rotated by --yaw.
    from idol_blender.scene.readback import gaussian_arrays
    g = gaussian_arrays(dg, sp, posed=True, frame="BLENDER")
    lo, hi = np.percentile(g.means, 0.5, 0), np.percentile(g.means, 99.5, 0)
    centre, height = (lo + hi) / 2, float(hi[2] - lo[2])
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    cam.data.lens, cam.data.sensor_width = 50.0, 36.0
    dist = 1.15 * height / (36.0 / 50.0)
    yaw = np.radians(args.yaw)
    cam.location = centre + dist * np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    cam.rotation_euler = (np.radians(90), 0.0, yaw)
    scene.camera = cam
    r = scene.render
    r.resolution_x = r.resolution_y = args.size
    r.resolution_percentage = 100
    nodes.set_display_mode(sp, 'GAUSSIAN')  # after the camera: its pixel size sets the low-pass
    if args.no_dilation:
        nodes.set_display_input(sp, "Pixel Angle", 0.0)
    dg.update()

    # Render Splats of this camera and frame (the operator's own two steps, foreground).
    settings = R.RenderSettings(frames=(scene.frame_current,), restore_frame=None, to_image=False, to_files=False,
                                directory=str(args.out), file_prefix="x", background='WHITE', blocking=True)
    t = time.perf_counter()
    ref = R.rasterize(R.prepare_frame(bpy.context, settings, scene.frame_current))
    t_splats = time.perf_counter() - t
    ref_rgb = np.round(ref.rgb * 255) / 255
    write_image(str(args.out / "render_splats.png"), ref.rgb)

    # EEVEE, the same camera: white world, no view transform look, unlit emission.
    engines = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    r.engine = 'BLENDER_EEVEE_NEXT' if 'BLENDER_EEVEE_NEXT' in engines else 'BLENDER_EEVEE'
    scene.eevee.taa_render_samples = args.samples
    scene.view_settings.view_transform = 'Standard'
    scene.view_settings.look = 'None'
    world = bpy.data.worlds.new("white")
    world.color = (1.0, 1.0, 1.0)
    if world.node_tree is None:
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        bg.inputs["Strength"].default_value = 1.0
    scene.world = world
    r.film_transparent = False
    r.image_settings.file_format = 'PNG'
    r.image_settings.color_mode = 'RGB'
    times = {}

    def eevee(path: Path, samples: int) -> float:
        scene.eevee.taa_render_samples = samples
        r.filepath = str(path)
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        return time.perf_counter() - t0

    if args.save:
        nodes.set_display_mode(sp, args.display)
        bpy.ops.wm.save_as_mainfile(filepath=str(args.save), copy=True)
        nodes.set_display_mode(sp, 'GAUSSIAN')
        if args.save_only:
            return
    times["first_frame_s"] = eevee(args.out / "eevee.png", args.samples)
    if not args.skip_eevee_timing:
        times[f"again_{args.samples}_samples_s"] = eevee(args.out / "eevee_again.png", args.samples)
        times["one_sample_s"] = eevee(args.out / "eevee_1.png", 1)
    got = _read_png(args.out / "eevee.png")

    alpha = ref_rgb.min(-1) < 0.98  # the avatar (white background: the rasteriser's alpha is all ones)
    ys, xs = np.nonzero(alpha)
    box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
    out = {"gaussians": args.gaussians, "size": args.size, "samples": args.samples, "method": args.method, "dilation": not args.no_dilation,
           "engine": r.engine, "yaw_deg": args.yaw, "blender": bpy.app.version_string,
           "psnr_db": psnr(got, ref_rgb), "psnr_avatar_box_db": psnr(got[box], ref_rgb[box]),
           "render_splats_s": t_splats, "eevee": times, "load_average": os.getloadavg()[0]}
    side = np.concatenate([ref_rgb, np.ones((args.size, 8, 3)), got], axis=1)
    write_image(str(args.out / "side_by_side.png"), side)
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
