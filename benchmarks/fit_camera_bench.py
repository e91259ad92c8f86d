"""Benchmark for the fit in 3-D without a known camera (issue #20; not a test).

Synthetic renders of random bodies with a random vertical field of view (35-75 degrees), a
random turn (yaw +-180 degrees) and a random lean (+-15 degrees), fitted without being told
the camera (no EXIF, no --focal-mm). Prints per-case and summary figures:
  MPJPE (mm, pelvis-aligned, 22 body joints), root orientation error (degrees), focal error
  (|f / f_true - 1|), person depth error (|z / z_true - 1| of the pelvis), seconds per fit.
Targets: MPJPE <= 40 mm, root orientation <= 5 deg, focal error <= 15 % (median), depth <= 10 %.

    python benchmarks/fit_camera_bench.py [--cases 12] [--seed 500]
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
from idol_core.fit.api import fit_image  # noqa: E402
from idol_core.fit.smplify import FitBody, FitConfig  # noqa: E402
from idol_core.fit.synthetic import make_case, mpjpe_mm, pelvis_depth, root_angle_deg  # noqa: E402


def run(cases: int, seed: int) -> list[dict]:
    body = load_body("free")
    cfg = FitConfig()
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    rows = []
    for i in range(cases):
        case = make_case(body, seed=seed + i, vfov_deg=(35.0, 75.0), yaw_deg=180.0, lean_deg=15.0)
        t = time.perf_counter()
        res = fit_image(case.image, body, cfg, detection=case.detection, make_crop=False, evaluate=False, fit_body=fb,
                        clothing=False)
        wall = time.perf_counter() - t
        _, joints = body_vertices(body, res.params)
        f_true = float(case.k[0, 0])
        rows.append({"case": seed + i, "vfov": float(np.degrees(2 * np.arctan(0.5 * case.image.shape[0] / f_true))),
                     "yaw": float(np.degrees(case.params.full_pose[0][1])),
                     "mpjpe": mpjpe_mm(body, res.params, case.joints),
                     "root": root_angle_deg(res.params, case.params),
                     "focal": abs(res.camera["focal"][0] / f_true - 1.0),
                     "depth": abs(pelvis_depth(joints) / pelvis_depth(case.joints) - 1.0), "wall": wall})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--seed", type=int, default=500)
    args = ap.parse_args()
    rows = run(args.cases, args.seed)
    print(f"{'case':>5s} {'vfov':>5s} {'MPJPE mm':>8s} {'root deg':>8s} {'focal %':>7s} {'depth %':>7s} {'s':>5s}")
    for r in rows:
        print(f"{r['case']:5d} {r['vfov']:5.1f} {r['mpjpe']:8.1f} {r['root']:8.1f} {100 * r['focal']:7.1f} "
              f"{100 * r['depth']:7.1f} {r['wall']:5.2f}")
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    print(f"\n{len(rows)} cases                 mean  median   worst   target")
    for key, name, scale, target in (("mpjpe", "MPJPE (mm, pelvis-aligned)", 1, "<= 40"),
                                     ("root", "root orientation (deg)", 1, "<= 5"),
                                     ("focal", "focal error (%)", 100, "<= 15 (median)"),
                                     ("depth", "person depth error (%)", 100, "<= 10"),
                                     ("wall", "seconds per fit", 1, "<= 3")):
        v = col(key) * scale
        print(f"{name:26s} {v.mean():6.1f}  {np.median(v):6.1f}  {v.max():6.1f}   {target}")


if __name__ == "__main__":
    main()
