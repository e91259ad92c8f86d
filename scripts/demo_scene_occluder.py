"""The avatar in an ordinary scene: floor, sun, a pillar in front of it; F12 in EEVEE and Cycles.

    python scripts/demo_scene_occluder.py --avatar out/demo/avatar.npz [-o out/stage]
        [--samples 16] [--cycles-samples 32] [--size 480 640] [--no-eevee] [--no-cycles]

avatar.npz: e.g. `python -m idol_core.cli demo -o out/demo`; posed to its photo when the
smplx.json the reconstruction wrote lies next to it. Builds rig + splats (Gaussian mode), the
stage (idol_blender.scene.stage) and saves OUT/stage.blend; renders OUT/eevee.png and
OUT/cycles.png (bpy module, headless; EEVEE needs an OpenGL it finds: here Mesa llvmpipe over
EGL) and OUT/side_by_side.png, and prints seconds per render as JSON. Reproducible: the same
avatar gives the same scene.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def build(avatar_path: Path, size: tuple[int, int]):
    import bpy

    from idol_blender.scene.readback import gaussian_arrays
    from idol_blender.scene import build_avatar_objects, nodes, smplx_pose_to_pose_bones
    from idol_blender.scene.stage import build_demo_stage
    from idol_core.avatar.avatar import load_avatar
    from idol_core.body import load_body_named

    bpy.ops.wm.read_factory_settings(use_empty=True)
    avatar = load_avatar(avatar_path)
    scene = bpy.context.scene
    rig, sp = build_avatar_objects(avatar, "avatar", scene.collection, body=load_body_named(avatar.body_name, None),
                                   points_mode=False)
    fit = avatar_path.with_name("smplx.json")
    if fit.is_file():
        from idol_core.body.params import BodyParams
        from idol_core.fit.api import load_fit_json

        smplx_pose_to_pose_bones(rig, BodyParams.from_idol_json(load_fit_json(fit)).pose_tensor()[0].numpy(), None)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    means = gaussian_arrays(dg, sp, posed=True, frame="BLENDER").means
    lo, hi = np.percentile(means, 0.2, 0), np.percentile(means, 99.8, 0)
    lo[2] = means[:, 2].min()  # the floor under the lowest Gaussian
    stage = build_demo_stage(scene, lo, hi, size)
    nodes.set_display_mode(sp, 'GAUSSIAN')  # after the camera: its pixel size sets the low-pass
    scene.view_settings.view_transform = 'Standard'  # the photo's colours
    world = bpy.data.worlds.new("stage_world")
    if world.node_tree is None:
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = (0.45, 0.5, 0.6, 1.0)
    bg.inputs["Strength"].default_value = 0.6
    scene.world = world
    engines = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    scene.render.engine = 'BLENDER_EEVEE_NEXT' if 'BLENDER_EEVEE_NEXT' in engines else 'BLENDER_EEVEE'
    scene.cycles.transparent_max_bounces = 128  # the Gaussian mode: many overlapping proxies (docs/BLENDER_SCENE.md)
    scene.cycles.device = 'CPU'
    return stage


def render(path: Path, engine: str, samples: int) -> float:
    import bpy

    scene = bpy.context.scene
    scene.render.engine = engine
    if engine == 'CYCLES':
        scene.cycles.samples = samples
    else:
        scene.eevee.taa_render_samples = samples
    scene.render.image_settings.file_format = 'PNG'
    scene.render.image_settings.color_mode = 'RGB'
    scene.render.filepath = str(path)
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--avatar", type=Path, required=True)
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "out/stage")
    ap.add_argument("--size", type=int, nargs=2, default=(480, 640), metavar=("W", "H"))
    ap.add_argument("--samples", type=int, default=16, help="EEVEE render samples")
    ap.add_argument("--cycles-samples", type=int, default=32)
    ap.add_argument("--no-eevee", action="store_true")
    ap.add_argument("--no-cycles", action="store_true")
    args = ap.parse_args()
    if not args.avatar.is_file():
        sys.exit(f"error: {args.avatar}: no such avatar file")

    import bpy

    from idol_core.errors import IdolError

    try:
        build(args.avatar, tuple(args.size))
    except IdolError as ex:  # a bad avatar / fit file: one line, nothing written
        sys.exit(f"error: {ex}")
    args.out.mkdir(parents=True, exist_ok=True)
    eevee_engine = bpy.context.scene.render.engine
    bpy.ops.wm.save_as_mainfile(filepath=str(args.out / "stage.blend"), copy=True)
    times = {}
    if not args.no_eevee:
        times["eevee_s"] = render(args.out / "eevee.png", eevee_engine, args.samples)
    if not args.no_cycles:
        times["cycles_s"] = render(args.out / "cycles.png", 'CYCLES', args.cycles_samples)
    shots = [args.out / f for f in ("eevee.png", "cycles.png") if (args.out / f).is_file()]
    if len(shots) == 2:
        from idol_core.io.images import read_image, write_image

        a, b = (np.asarray(read_image(str(p)).rgb, dtype=np.float64) for p in shots)
        write_image(str(args.out / "side_by_side.png"), np.concatenate([a, np.ones((a.shape[0], 8, 3)), b], axis=1))
    print(json.dumps({"blend": str(args.out / "stage.blend"), "blender": bpy.app.version_string, **times,
                      "eevee_samples": args.samples, "cycles_samples": args.cycles_samples, "size": args.size}, indent=2))


if __name__ == "__main__":
    main()
