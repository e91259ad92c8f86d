"""Benchmark: the whole photo fit, detector included, on the runner's renders (issue #20; not a test).

fit_camera_bench.py feeds the fit keypoints projected from the truth (plus noise): it measures
the optimiser, never mediapipe. Here mediapipe sees rendered photos of known bodies and cameras
(a dataset made by `python -m idol_blender.runner dataset`), so its biases (where it puts hips,
knees and ankles, the depths of its metric landmarks) reach the numbers as they do on photos.
The fit runs as `idol fit` does: no known camera (focal search), gravity step, no clothing layer.
Compared in each input camera's frame:
  MPJPE (mm, pelvis-aligned, 22 body joints), root orientation error (deg), lean error (deg:
  the body's up direction about the camera's x axis, + = the top leans away from the camera),
  camera pitch error (deg), focal error (%), pelvis depth error (%), seconds per fit.

    python benchmarks/fit_render_bench.py --data DIR[,DIR2] [--split test] [--max 0]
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

from idol_core import quat as Q  # noqa: E402
from idol_core.body import load_body  # noqa: E402
from idol_core.body.params import body_vertices  # noqa: E402
from idol_core.fit.api import FIT_THREADS, fit_image  # noqa: E402
from idol_core.fit.gravity import body_up, tilt_angles_deg  # noqa: E402
from idol_core.fit.smplify import FitBody, FitConfig  # noqa: E402
from idol_core.train.datasets import open_dataset  # noqa: E402
from idol_core.train.records import params_from_record  # noqa: E402


def lean_deg(up_cam: np.ndarray) -> float:
    """The body's up direction (camera frame: y down, z away) about the camera's x axis."""
    return float(np.degrees(np.arctan2(up_cam[2], -up_cam[1])))


def score(body, rec, res) -> dict:
    cam = rec.cameras[rec.front_view]
    wt, k = cam.world_to_camera.double().numpy(), cam.K.double().numpy()
    we = res.world_to_camera
    truth = params_from_record(rec)
    _, jt = body_vertices(body, truth)
    _, je = body_vertices(body, res.params)
    ct, ce = jt[:22] @ wt[:3, :3].T + wt[:3, 3], je[:22] @ we[:3, :3].T + we[:3, 3]
    rt = wt[:3, :3] @ Q.to_matrix(Q.from_axis_angle(truth.full_pose[0]))
    re = we[:3, :3] @ Q.to_matrix(Q.from_axis_angle(res.params.full_pose[0]))
    cos = np.clip((np.trace(rt.T @ re) - 1.0) / 2.0, -1.0, 1.0)
    return {"mpjpe": float(1000 * np.linalg.norm((ce - ce[:1]) - (ct - ct[:1]), axis=1).mean()),
            "root": float(np.degrees(np.arccos(cos))),
            "lean": lean_deg(we[:3, :3] @ body_up(je)) - lean_deg(wt[:3, :3] @ body_up(jt)),
            "pitch": tilt_angles_deg(we[:3, :3])[0] - tilt_angles_deg(wt[:3, :3])[0],
            "focal": 100 * abs(res.intrinsics[0, 0] / k[0, 0] - 1.0),
            "depth": 100 * abs(ce[0, 2] / ct[0, 2] - 1.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="runner dataset folder(s), comma-separated")
    ap.add_argument("--split", default="all", help="train | test | all (default)")
    ap.add_argument("--max", type=int, default=0, help="at most this many subjects per folder (0: all)")
    ap.add_argument("--json", default="", help="also write the rows here")
    args = ap.parse_args()
    body = load_body("free")
    cfg = FitConfig()
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    rows = []
    print(f"{'subject':12s} {'MPJPE':>6s} {'root':>5s} {'lean':>6s} {'pitch':>6s} {'focal%':>6s} {'depth%':>6s} {'s':>5s}")
    for root in args.data.split(","):
        for rec in open_dataset(root, args.split, args.max, "free", cache_views=False):
            photo = np.ascontiguousarray(rec.view(rec.front_view), np.float32)
            t = time.perf_counter()
            res = fit_image(photo, body, cfg, make_crop=False, evaluate=False, fit_body=fb, clothing=False,
                            threads=FIT_THREADS)
            row = {"subject": rec.name, **score(body, rec, res), "seconds": time.perf_counter() - t}
            rows.append(row)
            print(f"{row['subject']:12s} {row['mpjpe']:6.1f} {row['root']:5.1f} {row['lean']:+6.1f} {row['pitch']:+6.1f} "
                  f"{row['focal']:6.1f} {row['depth']:6.1f} {row['seconds']:5.2f}", flush=True)
    a = {k: np.array([r[k] for r in rows]) for k in rows[0] if k != "subject"}
    print(f"\n{len(rows)} subjects        mean   median")
    for key, name in (("mpjpe", "MPJPE (mm)"), ("root", "root orientation (deg)"), ("focal", "focal error (%)"),
                      ("depth", "depth error (%)"), ("seconds", "seconds per fit")):
        print(f"{name:24s} {a[key].mean():6.1f} {np.median(a[key]):6.1f}")
    for key, name in (("lean", "lean error (deg)"), ("pitch", "pitch error (deg)")):
        print(f"{name:24s} {a[key].mean():+6.1f} (mean abs {np.abs(a[key]).mean():.1f})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
