"""Headless entry point for scripted work: info, retarget, dataset generation, scan renders, scenes,
training, fine-tuning and evaluation (the commands below).

    python -m idol_blender.runner info [--json]
    python -m idol_blender.runner retarget --blend FILE --rig NAME --motion FILE [--fps F] -o OUT.blend
    python -m idol_blender.runner dataset --out DIR --num-subjects N [--resolution 320x448]
        [--shard i --num-shards n] [--seed S] [--renderer workbench|cycles] [--contact-sheet]
    python -m idol_blender.runner render-scans DIR --out OUT [--fit JSON]
    python -m idol_blender.runner build-scene --avatar avatar.npz [--motion FILE --fps F] -o scene.blend
    python -m idol_blender.runner train --config FILE [--data DIR] [-o RUN]      (= idol train)
    python -m idol_blender.runner finetune --from CKPT --data DIR -o RUN         (= idol finetune)
    python -m idol_blender.runner eval --data DIR --model ... -o DIR             (= idol eval)
    blender --background --factory-startup --python-exit-code 1 \\
        --python idol_blender/runner.py -- info [--json]

Inside Blender the runner's arguments are the ones after `--`. Importing this module does
nothing; `main()` returns the exit code (0 ok, 1 error with a one-line message on stderr,
2 bad arguments).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from typing import Callable, Sequence

PROG = "idol_blender.runner"


def runner_argv(argv: Sequence[str] | None = None) -> list[str]:
    """The runner's own arguments: after `--` if present; inside a Blender binary without
    `--` there are none (Blender's own flags are not ours); else argv[1:]."""
    argv = list(sys.argv if argv is None else argv)
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    bpy = sys.modules.get("bpy")
    if bpy is not None and getattr(bpy.app, "binary_path", ""):
        return []
    return argv[1:]


# --------------------------------------------------------------------------- info

def gather_info() -> dict[str, object]:
    """Versions and dependency status, without importing any heavy module."""
    import importlib.util

    from . import deps, paths

    blender: dict[str, object] = {"available": False}
    if "bpy" in sys.modules or importlib.util.find_spec("bpy") is not None:
        import bpy

        blender = {
            "available": True,
            "version": bpy.app.version_string,
            "binary": bpy.app.binary_path or "bpy module",
            "background": bool(bpy.app.background),
        }

    paths.activate_idol_core()
    try:
        import idol_core

        core: dict[str, object] = {"version": idol_core.__version__, "path": str(idol_core.__path__[0])}
    except ImportError as ex:
        core = {"version": None, "error": str(ex)}

    # What the add-on installed for this Blender version (it is not enabled here).
    private = deps.existing_private_site_dirs() if blender["available"] else []
    for folder in reversed(private):
        deps.activate_private_site_dir(folder)

    return {
        "blender": blender,
        "python": {"version": platform.python_version(), "executable": sys.executable},
        "idol_core": core,
        "idol_blender": {"version": _manifest_version(), "package": paths.PACKAGE},
        "dependencies": deps.detect().as_dict(),
        "private_site_packages": [str(p) for p in private],
    }


def _manifest_version() -> str | None:
    import tomllib

    from . import paths

    try:
        with open(paths.ADDON_DIR / "blender_manifest.toml", "rb") as f:
            return tomllib.load(f).get("version")
    except OSError:
        return None


def format_info(info: dict) -> str:
    b, core, deps_ = info["blender"], info["idol_core"], info["dependencies"]
    lines = [
        f"Blender:      {b['version'] + ' (' + b['binary'] + ')' if b['available'] else 'not available (no bpy)'}",
        f"Python:       {info['python']['version']} ({info['python']['executable']})",
        f"idol_core:    {core['version'] or 'NOT importable: ' + core.get('error', '')}",
        f"idol_blender: {info['idol_blender']['version']}",
        "Dependencies:",
    ]
    for name, d in deps_.items():
        state = (d["version"] or "found") if d["found"] else "MISSING"
        lines.append(f"  {name:<12} {state}")
    for folder in info["private_site_packages"]:
        lines.append(f"Private site-packages: {folder}")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    info = gather_info()
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


# --------------------------------------------------------------------------- dataset

def cmd_dataset(args: argparse.Namespace) -> int:
    """Synthetic HuGe100K-style subjects (docs/DATASET.md)."""
    from . import paths

    paths.activate_idol_core()
    from idol_core.data.cameras import parse_resolution

    from .dataset.generate import DatasetSettings, run_dataset

    s = DatasetSettings(
        out=args.out, num_subjects=args.num_subjects, resolution=parse_resolution(args.resolution), shard=args.shard,
        num_shards=args.num_shards, seed=args.seed, renderer=args.renderer, num_views=args.num_views,
        contact_sheet=args.contact_sheet, texture_size=args.texture_size, apose_fraction=args.apose_fraction,
        shape_range=args.shape_range, motion=args.motion, offsets=not args.no_offsets, samples=args.samples,
        supersample=args.supersample, views_format=args.views_format, lens_scale=args.lens_scale, limit=args.limit)
    summary = run_dataset(s)
    if args.json:
        print(json.dumps(summary))
    return 0


def cmd_render_scans(args: argparse.Namespace) -> int:
    """User scans (textured obj / glb / gltf / ply) rendered into the dataset layout."""
    from . import paths

    paths.activate_idol_core()
    from idol_core.data.cameras import parse_resolution

    from .dataset.scans import ScanSettings, run_scans

    s = ScanSettings(src=args.dir, out=args.out, fit=args.fit, resolution=parse_resolution(args.resolution),
                     renderer=args.renderer, num_views=args.num_views, contact_sheet=args.contact_sheet,
                     up=args.up, yaw_deg=args.yaw, height=args.height, samples=args.samples, supersample=args.supersample)
    summary = run_scans(s)
    if args.json:
        print(json.dumps(summary))
    return 0


def _add_render_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="dataset folder (created)")
    p.add_argument("--resolution", default="320x448", help="WIDTHxHEIGHT of the views (HuGe100K: 640x896)")
    p.add_argument("--renderer", choices=("workbench", "cycles"), default="workbench",
                   help="workbench (default: fastest on CPU) or cycles (CPU here; slower, path traced + denoised)")
    p.add_argument("--num-views", type=int, default=24, help="ring views, 360/N degrees apart (HuGe100K: 24)")
    p.add_argument("--contact-sheet", action="store_true", help="also write <subject>/contact_sheet.png")
    p.add_argument("--samples", type=int, default=8, help="Cycles samples per pixel (denoised)")
    p.add_argument("--supersample", type=int, default=0,
                   help="render N times larger and box-filter down (0: Workbench 2, Cycles 1)")
    p.add_argument("--json", action="store_true", help="print a JSON summary at the end")


# --------------------------------------------------------------------------- retarget

def _rebase_avatar_files(new_dir: Path) -> None:
    """Rigs' "//"-relative avatar-file paths, re-relativised for a .blend saved into `new_dir`
    (Blender remaps its own file paths on Save As, not custom properties)."""
    import bpy

    from .scene import layout as L

    for obj in bpy.data.objects:
        path = obj.get(L.PROP_AVATAR_FILE)
        if isinstance(path, str) and path:
            obj[L.PROP_AVATAR_FILE] = bpy.path.relpath(bpy.path.abspath(path), start=str(new_dir))


def cmd_retarget(args: argparse.Namespace) -> int:
    """Mocap onto an avatar rig in a .blend: retarget + bake an Action, save a new .blend."""
    from . import paths

    paths.activate_idol_core()
    try:
        import bpy
    except ImportError:
        from .errors import AddonError

        raise AddonError("retarget needs Blender (run it with Blender's Python or the bpy module)") from None
    from pathlib import Path

    from .anim.retarget import RetargetRequest, run_request

    _check_blend_output(args.output)
    bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()), load_ui=False)
    scene = bpy.context.scene
    bone_map = None
    if args.bone_map:
        from idol_core.errors import IdolError
        from idol_core.io.safe_files import load_json

        doc = load_json(args.bone_map, max_bytes=1 << 20, what="bone map")
        if not isinstance(doc, dict) or not isinstance(doc.get("mapping"), dict):
            raise IdolError(f"{args.bone_map}: a bone map is {{\"mapping\": {{smplx_joint: source_bone}}}}")
        bone_map = doc["mapping"]
    req = RetargetRequest(
        rig_name=args.rig, motion_path=str(Path(args.motion).resolve()) if args.motion else None,
        armature_name=args.armature, fps=args.fps, foot_cleanup=args.foot_cleanup, root_scale=args.root_scale,
        frame_start=args.frame_start, bone_map=bone_map, set_scene_range=not args.keep_scene_range,
        action_name=args.action)
    action, result = run_request(scene, req)
    out = Path(args.output).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    _rebase_avatar_files(out.parent)
    bpy.ops.wm.save_as_mainfile(filepath=str(out))
    summary = {"action": action.name, "frames": result.num_frames, "fps": result.fps, "root_scale": result.root_scale,
               "bone_map_preset": result.bone_map.preset, "mapped": len(result.bone_map.mapping), "output": str(out)}
    print(json.dumps(summary) if args.json else
          f"{action.name}: {result.num_frames} frames at {result.fps:g} fps on {args.rig} -> {out}")
    return 0


def _check_blend_output(path: str) -> None:
    """-o: a .blend file name whose folder can be written, checked before any work."""
    from idol_core.errors import IdolError
    from idol_core.io.atomic import check_output_file

    if not str(path).lower().endswith(".blend"):
        raise IdolError(f"-o {path}: give a .blend file name")
    check_output_file(path, "-o")


def cmd_build_scene(args: argparse.Namespace) -> int:
    """avatar.npz -> a .blend with <name>_rig + <name>_splats, optionally a motion baked onto the
    rig, a front camera and a light (the main job's scene.blend)."""
    from . import paths

    paths.activate_idol_core()
    try:
        import bpy
    except ImportError:
        from .errors import AddonError

        raise AddonError("build-scene needs Blender (run it with Blender's Python or the bpy module)") from None
    from pathlib import Path

    import numpy as np
    from idol_core import conventions as C
    from mathutils import Matrix
    from idol_core.avatar.avatar import load_avatar
    from idol_core.avatar.preview import framing, orbit_camera
    from idol_core.body import load_body_named

    from .scene import build_avatar_objects
    from .scene import layout as L

    _check_blend_output(args.output)
    avatar = load_avatar(args.avatar)
    body = load_body_named(avatar.body_name, args.smplx_dir)
    if args.motion:  # read and checked before the scene is touched
        from idol_core.motion import read_motion

        read_motion(args.motion)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    rig, splats = build_avatar_objects(avatar, args.name, scene.collection, body=body)
    summary = {"rig": rig.name, "splats": splats.name, "gaussians": avatar.num_gaussians}
    if args.motion:
        from .anim.retarget import retarget_to_rig

        scene.render.fps = round(args.fps or 30)
        action, result = retarget_to_rig(rig, str(Path(args.motion).resolve()), fps=args.fps, set_scene_range=True)
        summary.update(action=action.name, frames=result.num_frames)
    # A front camera framing the whole clip (or the rest pose), converted in idol_core.conventions.
    centre, height = framing(result.joint_positions() if args.motion else avatar.rest_joints)
    cv = orbit_camera(centre, height, 0.0, 640, 896)
    cam_data = bpy.data.cameras.new(f"{args.name}_camera")
    for key, value in C.blender_intrinsics(cv.K.numpy(), 640, 896).items():
        setattr(cam_data, key, value)
    cam = bpy.data.objects.new(cam_data.name, cam_data)
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(C.opencv_to_blender_camera_world(cv.world_to_camera.numpy()).tolist())
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 640, 896
    light = bpy.data.objects.new("key_light", bpy.data.lights.new("key_light", 'SUN'))
    light.rotation_euler = (np.radians(50), 0.0, np.radians(30))
    scene.collection.objects.link(light)
    scene.view_settings.view_transform = 'Standard'  # the photo's colours, not AgX's
    out = Path(args.output).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    # Edit Shape / Texture find the avatar through the rig, relative to the .blend ("//...").
    rig[L.PROP_AVATAR_FILE] = str(Path(args.avatar).resolve())
    _rebase_avatar_files(out.parent)
    bpy.ops.wm.save_as_mainfile(filepath=str(out))
    summary["output"] = str(out)
    print(json.dumps(summary) if args.json else f"{out}: " + ", ".join(f"{k}={v}" for k, v in summary.items() if k != "output"))
    return 0


# --------------------------------------------------------------------------- train / finetune / eval

TRAIN_COMMANDS = {
    "train": "train the IDOL network (= idol train; docs/TRAINING.md)",
    "finetune": "fine-tune a trained network on new data (= idol finetune)",
    "eval": "score models on a dataset's test split: metrics.json + grid.png (= idol eval)",
}


def cmd_train_family(args: argparse.Namespace) -> int:
    """train | finetune | eval: the same code and options as `idol train|finetune|eval`
    (idol_core.train); the arguments after the subcommand go there unchanged."""
    from . import paths

    paths.activate_idol_core()
    from idol_core.train.__main__ import main as train_main

    return train_main([args.command, *args.rest])


# --------------------------------------------------------------------------- main

class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr (exit status 2), like the `idol` command."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="IDOL headless runner")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    p = sub.add_parser("info", help="Blender version, importable dependencies, idol_core version")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("dataset", help="render synthetic multi-view subjects (HuGe100K layout), sharded, resumable")
    _add_render_args(p)
    p.add_argument("--num-subjects", type=int, required=True, help="dataset size (subjects 0..N-1)")
    p.add_argument("--shard", type=int, default=0, help="this process renders the subjects k with k %% num_shards == shard")
    p.add_argument("--num-shards", type=int, default=1)
    p.add_argument("--seed", type=int, default=0, help="dataset seed (subject k's recipe depends on seed and k only)")
    p.add_argument("--texture-size", type=int, default=1024, help="UV texture size (texels)")
    p.add_argument("--apose-fraction", type=float, default=0.8, help="share of A-poses (the rest: motion-clip poses)")
    p.add_argument("--shape-range", type=float, default=2.0, help="shape coefficients ~ U[-r, r] (standard deviations)")
    p.add_argument("--motion", default=None, help="motion file for the varied poses (default: examples/motion/cmu_01_01.bvh)")
    p.add_argument("--no-offsets", action="store_true", help="no geometry offsets for loose clothing")
    p.add_argument("--views-format", choices=("png", "mp4", "both"), default="png", help="views as PNGs and/or an mp4")
    p.add_argument("--lens-scale", type=float, default=1.0,
                   help="the ring's focal and radius times this: another lens from another distance, the person the "
                        "same size (default 1: HuGe100K's camera, 44 mm equivalent at 320x448)")
    p.add_argument("--limit", type=int, default=None, help="stop after rendering this many subjects")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("render-scans", help="render textured scans (obj/glb/gltf/ply) into the dataset layout")
    p.add_argument("dir", help="a scan file or a folder of scans")
    _add_render_args(p)
    p.add_argument("--fit", default=None,
                   help="SMPL-X fit JSON of the scan (a file, or a folder of <scan-name>.json); "
                        "default: estimated with idol fit on the rendered front view")
    p.add_argument("--up", choices=("auto", "y", "z"), default="auto",
                   help="the scan's up axis after import (auto: as the importer converts; obj/glb are y-up files)")
    p.add_argument("--yaw", type=float, default=0.0, help="turn the scan about the vertical by this many degrees first")
    p.add_argument("--height", type=float, default=0.0,
                   help="scale scans without a fit to this height in metres (0: keep plausible sizes, else 1.70)")
    p.set_defaults(func=cmd_render_scans)
    p = sub.add_parser("retarget", help="retarget mocap onto an avatar rig in a .blend and bake it as an Action")
    p.add_argument("--blend", required=True, help=".blend file with the avatar's <name>_rig")
    p.add_argument("--rig", required=True, help="the avatar rig object, e.g. me_rig")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--motion", help="BVH, AMASS / SMPL-X .npz, Motion-X .npy / .json or IDOL .json")
    src.add_argument("--armature", help="an animated armature in the .blend (e.g. from the FBX importer)")
    p.add_argument("--fps", type=float, default=None, help="bake rate (default: the scene's; slerp resampling)")
    p.add_argument("--foot-cleanup", action="store_true", help="pin the feet during ground contacts")
    p.add_argument("--root-scale", type=float, default=None, help="root motion scale (default: leg-length ratio)")
    p.add_argument("--frame-start", type=float, default=1.0, help="frame of the first key")
    p.add_argument("--bone-map", default=None, help="JSON with {\"mapping\": {smplx_joint: source_bone}} (default: detected)")
    p.add_argument("--action", default=None, help="action name (default <rig>_<clip>)")
    p.add_argument("--keep-scene-range", action="store_true", help="do not set the scene frame range to the clip")
    p.add_argument("-o", "--output", required=True, help="the .blend to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_retarget)
    p = sub.add_parser("build-scene", help="avatar.npz -> .blend with rig + splats (+ a baked motion, camera, light)")
    p.add_argument("--avatar", required=True, help="avatar.npz from `idol reconstruct`")
    p.add_argument("--name", default="avatar", help="object base name (<name>_rig, <name>_splats)")
    p.add_argument("--motion", help="mocap to retarget and bake onto the rig (BVH, AMASS npz, Motion-X, IDOL json)")
    p.add_argument("--fps", type=float, default=None, help="bake rate (default 30)")
    p.add_argument("--smplx-dir", help="SMPL-X folder (avatars made with --body smplx)")
    p.add_argument("-o", "--output", required=True, help="the .blend to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_build_scene)
    for name, text in TRAIN_COMMANDS.items():
        p = sub.add_parser(name, help=text, add_help=False)  # all options (--help too) go to idol_core's parser
        p.set_defaults(func=cmd_train_family)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; argv defaults to runner_argv(sys.argv)."""
    parser = build_parser()
    args, rest = parser.parse_known_args(runner_argv() if argv is None else list(argv))
    if rest and args.func is not cmd_train_family:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    args.rest = rest  # train | finetune | eval: passed on unchanged
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as ex:  # one line for the user; rerun with IDOL_DEBUG=1 for the traceback
        import os

        from .errors import one_line

        if os.environ.get("IDOL_DEBUG"):
            raise
        print(f"{PROG} {args.command}: error: {type(ex).__name__}: {one_line(ex)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    if not __package__:
        # Run as a script (`blender --python idol_blender/runner.py`): import the package
        # from the folder above so the relative imports work.
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from idol_blender.runner import main as _main
    else:
        _main = main
    sys.exit(_main())
