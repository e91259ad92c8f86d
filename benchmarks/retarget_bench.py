"""Retargeting benchmark (not a test): read + retarget CMU 01_01 (2752 frames at 120 fps,
resampled to 30 fps = 688 frames) onto the SMPL-X rig, core only (no Blender bake yet:
the issue's <= 5 s target includes the bake, so the core aims at < 1 s).

    .venv/bin/python benchmarks/retarget_bench.py [--clip FILE] [--fps 30] [--reps 5]
        [--body free|template] [--plot docs/images/retarget_cmu_01_01.png]

Timing: median wall seconds of --reps warm runs (modules imported, one warm-up) for
read, retarget, retarget + foot clean-up; the first (cold) run is printed too. Then the
per-joint bone direction error (degrees, mean / max over frames), the bone map, the root
scale and foot sliding before / after. Last line: JSON summary.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idol_core.motion import direction_errors, read_motion, retarget  # noqa: E402
from idol_core.motion.smplx_rig import TEMPLATE_JOINTS, rest_joints_of  # noqa: E402

DEFAULT_CLIP = ROOT / "examples" / "motion" / "cmu_01_01.bvh"


def _target(kind: str):
    if kind == "free":
        try:
            from idol_core.body import load_body

            return load_body("free"), "free body"
        except Exception as e:  # asset not built yet
            print(f"(free body unavailable: {e}; using the approximate SMPL-X template)")
    return TEMPLATE_JOINTS, "approximate SMPL-X template"


def _time(fn, reps: int) -> tuple[float, float, object]:
    t0 = time.perf_counter()
    out = fn()
    cold = time.perf_counter() - t0
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return cold, statistics.median(times), out


def plot(anim, res, path: Path, frames: int = 4) -> None:
    """A few frames: source skeleton (left, grey) beside the retargeted SMPL-X joints (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from idol_core.body import joints as J
    from idol_core.motion import resample

    src = resample(anim, res.fps)
    _, ps = src.fk()
    pt = res.joint_positions()
    picks = np.linspace(0, res.num_frames - 1, frames).astype(int)
    fig, axes = plt.subplots(1, frames, figsize=(3.2 * frames, 4.2))
    for ax, f in zip(np.atleast_1d(axes), picks):
        c = ps[f, 0] * np.array([1, 0, 1])
        for j, p in enumerate(src.skeleton.parents):
            if p >= 0:
                ax.plot(*(ps[f, [p, j]] - c)[:, :2].T, color="0.5", lw=2)
        c2 = pt[f, 0] * np.array([1, 0, 1]) - np.array([0.9, 0, 0])
        for j, p in enumerate(J.PARENTS[:22]):
            if p >= 0:
                ax.plot(*(pt[f, [p, j]] - c2)[:, :2].T, color="tab:blue", lw=2)
        ax.set_aspect("equal")
        ax.set_xlim(-0.8, 1.7)
        ax.set_ylim(-0.05, 2.0)
        ax.set_title(f"frame {f} ({f / res.fps:.1f} s)")
        ax.set_xticks([])
    fig.suptitle(f"{anim.meta.get('source')}: source (grey) | SMPL-X rig (blue), front view (x-y)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clip", type=Path, default=DEFAULT_CLIP)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--body", choices=("free", "template"), default="free")
    ap.add_argument("--plot", type=Path, default=None)
    args = ap.parse_args()

    target, target_name = _target(args.body)
    rest = rest_joints_of(target)
    cold_read, read_s, anim = _time(lambda: read_motion(args.clip), args.reps)
    cold_rt, rt_s, res = _time(lambda: retarget(anim, rest, fps=args.fps), args.reps)
    cold_feet, feet_s, res_feet = _time(lambda: retarget(anim, rest, fps=args.fps, foot_cleanup=True), args.reps)
    print(f"clip {args.clip.name}: {anim.num_frames} frames at {anim.fps:g} fps -> {res.num_frames} at {res.fps:g} fps; "
          f"target {target_name}; bone map preset {res.bone_map.preset}; root scale {res.root_scale:.3f}")
    print(f"{'step':28s} {'cold s':>8s} {'warm s':>8s}")
    print(f"{'read':28s} {cold_read:8.3f} {read_s:8.3f}")
    print(f"{'retarget (resample 30 fps)':28s} {cold_rt:8.3f} {rt_s:8.3f}")
    print(f"{'retarget + foot clean-up':28s} {cold_feet:8.3f} {feet_s:8.3f}")
    print(f"{'read + retarget':28s} {cold_read + cold_rt:8.3f} {read_s + rt_s:8.3f}   (Blender bake not included)")
    errs = direction_errors(anim, res)
    print("bone direction error vs source, degrees (pelvis / spine3: left-right axis of hips / shoulders):")
    for j, (m, x) in errs.items():
        print(f"  {j:16s} {res.bone_map.mapping[j]:14s} mean {m:7.3f}  max {x:7.3f}")
    feet = res_feet.report["feet"]
    for side, v in feet.items():
        print(f"foot sliding {side:5s}: {v['sliding_before_m_s'] * 100:6.2f} -> {v['sliding_after_m_s'] * 100:6.3f} cm/s "
              f"over {v['contact_frames']} contact frames")
    if args.plot:
        plot(anim, res, args.plot)
    summary = {"clip": args.clip.name, "frames_in": anim.num_frames, "frames_out": res.num_frames, "target": target_name,
               "read_s": round(read_s, 4), "retarget_s": round(rt_s, 4), "retarget_feet_s": round(feet_s, 4),
               "core_total_s": round(read_s + rt_s, 4), "max_dir_error_deg": round(max(x for _, x in errs.values()), 4)}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
