"""Benchmark for the fit in 3-D without a known camera (issue #20; not a test).

Synthetic renders of random bodies with a random vertical field of view (35-75 degrees), a
random turn (yaw +-180 degrees), a random torso lean (+-15 degrees) and a camera pitched by
+-25 degrees (looking down or up at the person), fitted without being told the camera (no
EXIF, no --focal-mm). Each case is fitted twice: with the gravity step (fit/gravity.py, the
default) and without (the level fitting camera). Prints per-case and summary figures, in the
gravity world of the truth:
  MPJPE (mm, pelvis-aligned, 22 body joints), root orientation error (degrees), camera pitch
  error (degrees), focal error (|f / f_true - 1|), person depth error (|z / z_true - 1| of the
  pelvis along the camera axis), seconds per fit.
Targets: MPJPE <= 40 mm, root orientation <= 5 deg, focal error <= 15 % (median), depth <= 10 %.

    python benchmarks/fit_camera_bench.py [--cases 12] [--seed 500] [--pitch 25]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idol_core.body import load_body  # noqa: E402
from idol_core.body.params import body_vertices  # noqa: E402
from idol_core.fit.api import FIT_THREADS, fit_image  # noqa: E402
from idol_core.fit.gravity import tilt_angles_deg  # noqa: E402
from idol_core.fit.smplify import FitBody, FitConfig, config_overrides  # noqa: E402
from idol_core.fit.synthetic import make_case, mpjpe_mm, root_angle_deg  # noqa: E402


def run(cases: int, seed: int, pitch: float, overrides: dict | None = None) -> list[dict]:
    body = load_body("free")
    cfg = FitConfig(**(overrides or {}))
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    rows = []
    for i in range(cases):
        case = make_case(body, seed=seed + i, vfov_deg=(35.0, 75.0), yaw_deg=180.0, lean_deg=15.0, pitch_deg=pitch)
        f_true = float(case.k[0, 0])
        row = {"case": seed + i, "vfov": float(np.degrees(2 * np.arctan(0.5 * case.image.shape[0] / f_true))),
               "pitch_true": tilt_angles_deg(case.camera_r)[0]}
        for gravity in (False, True):
            t = time.perf_counter()
            res = fit_image(case.image, body, cfg, detection=case.detection, make_crop=False, evaluate=False,
                            fit_body=fb, clothing=False, gravity=gravity, threads=FIT_THREADS)
            _, joints = body_vertices(body, res.params)
            key = "g_" if gravity else ""
            depth = np.dot(joints[0], res.camera["R"][2])  # along the camera axis (camera at the origin)
            depth_true = np.dot(case.joints[0], case.camera_r[2])
            row.update({key + "mpjpe": mpjpe_mm(body, res.params, case.joints),
                        key + "root": root_angle_deg(res.params, case.params),
                        key + "pitch": abs(tilt_angles_deg(res.camera["R"])[0] - row["pitch_true"]),
                        key + "focal": abs(res.camera["focal"][0] / f_true - 1.0),
                        key + "depth": abs(depth / depth_true - 1.0), key + "wall": time.perf_counter() - t})
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--seed", type=int, default=500)
    ap.add_argument("--pitch", type=float, default=25.0, help="camera pitch range (+- degrees)")
    ap.add_argument("--fit-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a FitConfig field for this run (repeatable; numbers only), e.g. w_gmm=0")
    args = ap.parse_args()
    try:
        overrides = config_overrides(args.fit_set)
    except ValueError as e:
        ap.error(f"--fit-set {e}")
    rows = run(args.cases, args.seed, args.pitch, overrides)
    print(f"{'case':>5s} {'vfov':>5s} {'pitch':>6s} | level camera: {'MPJPE':>6s} {'root':>5s} {'pitch':>5s} | "
          f"gravity step: {'MPJPE':>6s} {'root':>5s} {'pitch':>5s} {'focal%':>6s} {'depth%':>6s}")
    for r in rows:
        print(f"{r['case']:5d} {r['vfov']:5.1f} {r['pitch_true']:6.1f} |               {r['mpjpe']:6.1f} {r['root']:5.1f} "
              f"{r['pitch']:5.1f} |               {r['g_mpjpe']:6.1f} {r['g_root']:5.1f} {r['g_pitch']:5.1f} "
              f"{100 * r['g_focal']:6.1f} {100 * r['g_depth']:6.1f}")
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    print(f"\n{len(rows)} cases                               mean  median   worst   target")
    for key, name, scale, target in (("mpjpe", "MPJPE (mm, pelvis-aligned)", 1, "<= 40"),
                                     ("root", "root orientation (deg)", 1, "<= 5"),
                                     ("pitch", "camera pitch error (deg)", 1, ""),
                                     ("focal", "focal error (%)", 100, "<= 15 (median)"),
                                     ("depth", "person depth error (%)", 100, "<= 10"),
                                     ("wall", "seconds per fit", 1, "<= 3")):
        for prefix, label in (("", "level camera"), ("g_", "gravity step")):
            v = col(prefix + key) * scale
            print(f"{name:26s} {label:12s} {v.mean():6.1f}  {np.median(v):6.1f}  {v.max():6.1f}   {target}")


if __name__ == "__main__":
    main()
