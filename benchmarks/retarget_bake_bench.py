"""Retarget + bake benchmark (not a test): seconds to read CMU 01_01 (2752 frames at 120 fps),
retarget it onto an avatar rig resampled to 30 fps (688 frames) and bake it as an Action
(223 F-curves x 688 keys) in headless Blender (the bpy module). Target: <= 5 s in total.

    .venv/bin/python benchmarks/retarget_bake_bench.py [--clip FILE] [--fps 30] [--reps 5]
        [--gaussians 20000] [--foot-cleanup] [--no-armature]
        [--avatar avatar.npz] [--picture docs/images/retarget_frames.png]

Timing: wall seconds, median of --reps warm runs (modules imported, one cold run first,
printed too) for each stage: read (idol_core.motion.read_motion, no cache), retarget
(idol_core.motion.retarget onto the rig's rest joints), bake (idol_blender.anim.bake). Also
the panel operator (bpy.ops.idol.retarget_bake; its file cache skips the read after the first
run) and the scene-armature path (Blender's own BVH importer, not timed, then sampling in a
scratch scene + retarget + bake). The avatar's size does not enter the bake (no frame is
evaluated); the rig comes from --avatar (an `idol reconstruct` avatar.npz) or a free-body
avatar with --gaussians splats. Last line: JSON.

--picture: a few frames of the baked clip, the source skeleton (file FK, grey) beside the
avatar posed by the pose READ BACK from the baked rig (pose_bones_to_smplx at that frame),
rendered with idol_core's Gaussian renderer, with the rig's evaluated bones drawn over it
(blue). The docs picture was made with

    idol reconstruct examples/photos/pose2sim_cam01_frame000.jpg -o /tmp/idol_av --num-gaussians 60000
    .venv/bin/python benchmarks/retarget_bake_bench.py --avatar /tmp/idol_av/avatar.npz \
        --picture docs/images/retarget_frames.png
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_CLIP = ROOT / "examples" / "motion" / "cmu_01_01.bvh"


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", default=str(DEFAULT_CLIP))
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--gaussians", type=int, default=20000)
    ap.add_argument("--foot-cleanup", action="store_true")
    ap.add_argument("--no-armature", action="store_true", help="skip the scene-armature path")
    ap.add_argument("--avatar", default=None, help="avatar.npz (idol reconstruct) for the rig and the picture")
    ap.add_argument("--picture", default=None, help="write a few frames: source skeleton beside the baked avatar")
    args = ap.parse_args(argv)

    t_import = time.perf_counter()
    import bpy  # first: it puts Blender's script modules (addon_utils) on sys.path
    import addon_utils
    import numpy as np

    from idol_core.avatar.build import build_avatar
    from idol_core.body import load_body
    from idol_core.body.sampling import sample_surface_by_uv
    from idol_core.motion import read_motion, retarget

    from idol_blender.anim.bake import bake_result
    from idol_blender.anim.retarget import retarget_to_rig
    from idol_blender.anim.source import rig_rest_joints, scene_fps
    from idol_blender.scene import build_avatar_objects
    t_import = time.perf_counter() - t_import

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("idol_blender", default_set=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(args.fps), 1.0
    t0 = time.perf_counter()
    body = load_body("free")
    if args.avatar:
        from idol_core.avatar.avatar import load_avatar

        avatar = load_avatar(args.avatar)
        if avatar.body_name != "free":
            raise SystemExit("--avatar: only free-body avatars here")
    else:
        s = sample_surface_by_uv(body, args.gaussians, seed=0)
        avatar = build_avatar(body, s, colors=np.stack([s.uv[:, 0], 0.3 + 0.4 * s.uv[:, 1], 1 - s.uv[:, 0]], 1),
                              betas=np.zeros(body.num_betas))
    rig, _ = build_avatar_objects(avatar, "bench", body=body)
    t_build = time.perf_counter() - t0
    rest = rig_rest_joints(rig)

    def once():
        t = [time.perf_counter()]
        anim = read_motion(args.clip)
        t.append(time.perf_counter())
        res = retarget(anim, rest, fps=args.fps, foot_cleanup=args.foot_cleanup)
        t.append(time.perf_counter())
        action = bake_result(rig, res, name="bench_action", frame_start=1.0, frame_step=scene_fps(scene) / res.fps)
        t.append(time.perf_counter())
        return np.diff(t), res, action

    cold, res, action = once()
    warm = []
    for _ in range(args.reps):
        d, res, action = once()
        warm.append(d)
    warm = np.array(warm)
    stages = dict(zip(("read", "retarget", "bake"), np.median(warm, axis=0)))
    total = float(np.median(warm.sum(1)))

    # the panel operator (blocking path), file cached after its first run
    rs = scene.idol.retarget
    rs.source_type, rs.filepath, rs.target, rs.foot_cleanup = 'FILE', args.clip, rig, args.foot_cleanup
    op_times = []
    for _ in range(max(1, args.reps)):
        t = time.perf_counter()
        assert bpy.ops.idol.retarget_bake() == {'FINISHED'}
        op_times.append(time.perf_counter() - t)

    arm_times = []
    if not args.no_armature and args.clip.lower().endswith(".bvh"):
        bpy.ops.import_anim.bvh(filepath=args.clip, update_scene_fps=True)
        arm = bpy.context.object
        for _ in range(max(1, args.reps // 2)):
            t = time.perf_counter()
            retarget_to_rig(rig, arm, fps=args.fps, foot_cleanup=args.foot_cleanup, action_name="bench_arm")
            arm_times.append(time.perf_counter() - t)
        scene.render.fps, scene.render.fps_base = int(args.fps), 1.0  # the BVH importer set 120

    if args.picture:
        # the file's bake again (the armature path replaced the rig's action)
        d, res, action = once()
        anim = read_motion(args.clip)
        picture(Path(args.picture), rig, scene, avatar, body, anim, res)

    n = res.num_frames
    keys = sum(len(fc.keyframe_points) for fc in __import__("idol_blender.anim.compat", fromlist=["x"]).action_fcurves(action, rig))
    load = os.getloadavg()
    print(f"clip {Path(args.clip).name}: -> {n} frames at {res.fps:g} fps, {len(res.bone_map.mapping)} joints mapped "
          f"({res.bone_map.preset}), rig from {avatar.num_gaussians} Gaussians (build {t_build:.1f} s, imports {t_import:.1f} s)")
    print(f"bake: {keys} keys in 223 F-curves; Blender {bpy.app.version_string}; load average {load[0]:.1f} / {load[1]:.1f}")
    print(f"cold (first run):   read {cold[0]:.3f}  retarget {cold[1]:.3f}  bake {cold[2]:.3f}  total {cold.sum():.3f} s")
    print(f"warm (median of {args.reps}): read {stages['read']:.3f}  retarget {stages['retarget']:.3f}  "
          f"bake {stages['bake']:.3f}  total {total:.3f} s   (target <= 5 s)")
    print(f"panel operator (file cached after the first): median {_median(op_times):.3f} s, first {op_times[0]:.3f} s")
    if arm_times:
        print(f"scene armature (Blender BVH import, not timed): sample + retarget + bake median {_median(arm_times):.3f} s")
    print(json.dumps({"frames": n, "fps": res.fps, "cold_s": round(float(cold.sum()), 3), "total_s": round(total, 3),
                      **{f"{k}_s": round(float(v), 3) for k, v in stages.items()},
                      "operator_s": round(_median(op_times), 3), "armature_s": round(_median(arm_times), 3) if arm_times else None,
                      "keys": keys, "blender": bpy.app.version_string, "load": round(load[0], 1)}))
    return 0


def picture(path: Path, rig, scene, avatar, body, anim, res, frames: int = 4, size=(360, 480)) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import torch

    from idol_core import conventions as C
    from idol_core.avatar.deform import AvatarDeformer
    from idol_core.avatar.preview import orbit_camera
    from idol_core.body import BodyModel, joints as J
    from idol_core.motion import resample, with_identity_rest
    from idol_core.render import render

    from idol_blender.scene import pose_bones_to_smplx

    src = resample(with_identity_rest(anim), res.fps)
    _, ps = src.fk()
    deformer = AvatarDeformer(avatar, BodyModel(body))
    picks = np.linspace(40, res.num_frames - 60, frames).astype(int)
    az = 35.0

    def project(cam, pts):
        w2c = cam.world_to_camera.numpy()
        pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
        uv = pc @ cam.K.numpy().T
        return uv[:, :2] / uv[:, 2:3]

    fig, axes = plt.subplots(1, 2 * frames, figsize=(2 * frames * size[0] / 100, size[1] / 100 + 0.5), dpi=100)
    for i, k in enumerate(picks):
        meta = json.loads(rig.animation_data.action["idol_retarget"])
        scene.frame_set(round(meta["frame_start"] + k * meta["frame_step"]))
        pose, transl = pose_bones_to_smplx(rig)  # what the baked Action plays at this frame
        heads = C.points_blender_to_smplx(np.array([rig.pose.bones[n].head for n in J.JOINT_NAMES]))
        with torch.no_grad():
            out = deformer(torch.as_tensor(pose, dtype=torch.float32)[None], torch.as_tensor(transl, dtype=torch.float32)[None])
        g = out.frame(0)
        centre = np.array([heads[0, 0], 0.9, heads[0, 2]])
        cam = orbit_camera(centre, 2.0, az, *size)
        r = render(g, cam)
        a = r.alpha.clamp(0, 1).numpy()[..., None]
        img = r.image.clamp(0, 1).numpy() * a + (1 - a)  # on white
        ax_s, ax_a = axes[2 * i], axes[2 * i + 1]
        # source skeleton, same camera, centred on its own pelvis (root motion is scaled by the leg ratio)
        src_centre = np.array([ps[k, 0, 0], 0.9, ps[k, 0, 2]])
        cam_s = orbit_camera(src_centre, 2.0, az, *size)
        uv = project(cam_s, ps[k])
        for j, p in enumerate(src.skeleton.parents):
            if p >= 0:
                ax_s.plot(*uv[[p, j]].T, color="0.35", lw=2.5, solid_capstyle="round")
        ax_s.scatter(*uv[~src.skeleton.is_end].T, s=10, color="0.1", zorder=3)
        ax_s.set_xlim(0, size[0])
        ax_s.set_ylim(size[1], 0)
        ax_s.set_title(f"source, frame {k} ({k / res.fps:.1f} s)", fontsize=10)
        ax_a.imshow(img)
        uv = project(cam, heads)
        for j, p in enumerate(J.PARENTS[:22]):
            if p >= 0:
                ax_a.plot(*uv[[p, j]].T, color="tab:blue", lw=1.2, alpha=0.8)
        ax_a.set_title("avatar, baked rig", fontsize=10)
        for ax in (ax_s, ax_a):
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(f"{Path(anim.meta.get('source', 'clip')).name} retargeted and baked onto {rig.name} "
                 f"({res.num_frames} frames at {res.fps:g} fps): source skeleton (grey) | avatar posed from the baked "
                 "Action, rig bones (blue)", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
