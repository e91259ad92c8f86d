"""`idol motion` on synthetic clips with known motion (issue #18).

Clips: windows of the bundled CMU 01_01 walk (examples/motion/cmu_01_01.bvh), retargeted onto
the free body with a random shape, turned by a random yaw, in front of a static level camera
(35 mm equivalent, 5 m), rendered shaded on grey (fit/render.render_overlay), encoded to H.264
with PyAV, then read back by extract_motion (the `idol motion` pipeline) and scored against the
truth in the camera's world:

- MPJPE: the 22 body joints, pelvis-aligned (mm; target <= 60); also after one scale per clip
  (what is left once the person's stature, which one video does not tell, is given);
- root: mean pelvis position error after removing the mean offset, % of the distance the
  pelvis travelled (target <= 10 %);
- foot sliding: mean horizontal ankle speed of the estimate over the truth's contact frames
  (cm/s; target <= 2);
- jitter: mean joint acceleration of the estimate / the truth's (target <= 1.5x);
- seconds per frame of extract_motion (decode + detect + shape + fit + smoothing; target <= 0.5).

    OMP_NUM_THREADS=1 python benchmarks/video_motion_bench.py [--clips 2] [--seconds 5] [--size 320]
        [--seed 0 | --seeds 0,1,2,3]

--seeds runs --clips clips for each seed (the same clips as --seed S for each S) into one table:
`--seeds 0,1,2,3 --clips 3 --seconds 6` gives the 12 clips of docs/VIDEO.md (~15 min here).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FOCAL_MM = 35.0  # the synthetic camera (full-frame equivalent)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds", default="", help="comma-separated seeds, --clips clips each (default: --seed)")
    ap.add_argument("--estimate-focal", action="store_true",
                    help="let the fit estimate the focal (default: told the camera's, --focal-mm)")
    args = ap.parse_args()

    from idol_core.body import load_body
    from idol_core.fit.smplify import CAM_R
    from idol_core.motion import read_motion, retarget
    from idol_core.motion.footcontact import detect_contacts, sliding
    from idol_core.motion.smplx_rig import rest_joints_of
    from idol_core.video import VideoMotionOptions, extract_motion, joint_positions, write_video
    from idol_core.video.smooth import mean_acceleration
    from idol_core.video.synthetic import place_motion, render_clip

    body = load_body("free")
    anim = read_motion(ROOT / "examples/motion/cmu_01_01.bvh")
    fps = 30.0
    n = int(round(args.seconds * fps))
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="video_bench_"))
    seeds = [int(v) for v in args.seeds.split(",")] if args.seeds else [args.seed]
    clips = [(seed, c) for seed in seeds for c in range(args.clips)]
    rngs = {seed: np.random.default_rng(seed) for seed in seeds}
    for seed, c in clips:
        rng = rngs[seed]
        betas = rng.normal(0.0, 0.8, 10) * body.shape_std[:10]
        res = retarget(anim, body, fps=fps, betas=betas, foot_cleanup=True)
        start = int(rng.integers(0, res.num_frames - n))
        yaw = float(rng.uniform(45, 135) * rng.choice([-1, 1]))
        rest = rest_joints_of(body, betas)
        fp, tr = place_motion(res.full_pose()[start:start + n], res.params["transl"][start:start + n], rest, yaw, 5.0, 1.3)
        t = time.perf_counter()
        clip = render_clip(body, fp, tr, betas, fps, (args.size, args.size), FOCAL_MM)
        t_render = time.perf_counter() - t
        video = write_video(tmp / f"clip{seed}_{c}.mp4", clip.frames, fps)
        t, cpu = time.perf_counter(), time.process_time()
        m = extract_motion(video, body, VideoMotionOptions(focal_mm=None if args.estimate_focal else FOCAL_MM))
        spf = (time.perf_counter() - t) / m.num_frames
        cpu_spf = (time.process_time() - cpu) / m.num_frames
        est = joint_positions(m, body) @ m.camera["R"].T @ CAM_R  # the estimate seen from the truth's level camera
        gt = clip.joints
        ea, ga = est[:, :22] - est[:, :1], gt[:, :22] - gt[:, :1]  # pelvis-aligned body joints
        mpjpe = 1000 * np.linalg.norm(ea - ga, axis=-1).mean()
        size = float((ea * ga).sum() / (ea * ea).sum())  # one scale for the clip: the person's stature
        mpjpe_scaled = 1000 * np.linalg.norm(size * ea - ga, axis=-1).mean()
        pe, pg = est[:, 0] - est[:, 0].mean(0), gt[:, 0] - gt[:, 0].mean(0)
        travelled = float(np.linalg.norm(np.diff(gt[:, 0], axis=0), axis=1).sum())
        root = 100 * float(np.linalg.norm(pe - pg, axis=1).mean()) / max(travelled, 1e-6)
        slide = []
        for a in (7, 8):  # the ankles
            contact = detect_contacts(gt[:, a], fps)
            slide.append(100 * sliding(est[:, a], contact, fps))
        jit = mean_acceleration(est[:, :22], fps) / max(mean_acceleration(gt[:, :22], fps), 1e-9)
        rows.append((f"{seed}/{c}" if args.seeds else c, start, yaw, m.num_frames, mpjpe, root, travelled, float(np.mean(slide)), jit, spf, t_render / n,
                     m.status.count("filled"), cpu_spf, mpjpe_scaled, size))
        print(f"clip {rows[-1][0]}: frames {start}..{start + n} of CMU 01_01, yaw {yaw:+.0f} deg, timings {m.report['timings']}",
              flush=True)
    print(f"\n{len(rows)} clips x {n} frames ({args.seconds:g} s at {fps:g} fps), {args.size}x{args.size} px, free body")
    print("| clip | frames | MPJPE mm (<=60) | root % of travel (<=10) | travel m | foot slide cm/s (<=2) | jitter x truth (<=1.5) "
          "| s/frame (<=0.5) | CPU s/frame | filled |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[3]} | {r[4]:.1f} | {r[5]:.1f} | {r[6]:.2f} | {r[7]:.2f} | {r[8]:.2f} | {r[9]:.3f} | {r[12]:.3f} | {r[11]} |")
    a = np.array([r[4:11] + (r[12],) for r in rows], float)
    print(f"| mean | | {a[:, 0].mean():.1f} | {a[:, 1].mean():.1f} | {a[:, 2].mean():.2f} | {a[:, 3].mean():.2f} | "
          f"{a[:, 4].mean():.2f} | {a[:, 5].mean():.3f} | {a[:, 7].mean():.3f} | |")
    print("MPJPE after one scale per clip (one video does not tell the person's stature): "
          + ", ".join(f"clip {r[0]} {r[13]:.1f} mm (scale {r[14]:.3f})" for r in rows)
          + f"; mean {np.mean([r[13] for r in rows]):.1f} mm")
    print(f"ratios to the targets (<= 1 meets it): MPJPE {a[:, 0].mean() / 60:.2f}, root {a[:, 1].mean() / 10:.2f}, "
          f"sliding {a[:, 3].mean() / 2:.2f}, jitter {a[:, 4].mean() / 1.5:.2f}, speed {a[:, 5].mean() / 0.5:.2f}; "
          f"rendering the clips took {a[:, 6].mean():.2f} s/frame (not counted)")


if __name__ == "__main__":
    main()
