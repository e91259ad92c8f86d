"""Benchmark: the whole photo fit, detector included, on the runner's renders (issue #20; not a test).

fit_camera_bench.py feeds the fit keypoints projected from the truth (plus noise): it measures
the optimiser, never mediapipe. Here mediapipe sees rendered photos of known bodies and cameras
(a dataset made by `python -m idol_blender.runner dataset`), so its biases (where it puts hips,
knees and ankles, the depths of its metric landmarks) reach the numbers as they do on photos.
The fit runs as `idol fit` does: no known camera (focal search), gravity step, no clothing layer.
Compared in each input camera's frame:
  MPJPE (mm, pelvis-aligned, 22 body joints), root orientation error (deg), lean error (deg:
  the body's up direction about the camera's x axis, + = the top leans away from the camera),
  camera pitch error (deg), focal error (%), pelvis depth error (%), seconds per fit; and where
  the MPJPE comes from: the same with the fitted root turned as the truth's ("root made right":
  pose + size), PA-MPJPE (after the best similarity transform: pose alone), the heading error
  (deg, about the camera's vertical axis) and the body size error (%, the least-squares scale).

    python benchmarks/fit_render_bench.py --data DIR[,DIR2] [--split test] [--max 0] [--widen 1,2]
        [--views 0,3,6,9,12,15,18,21]

--widen LO,HI pads each render (white, centred) by a random factor in [LO, HI] (log-uniform,
seeded by the subject): the same person from the same place through a wider lens, so that the
focal search meets other focals than the runner's one (44 mm equivalent at factor 1; 22 mm at 2).

--views fits each subject from these ring views (default: its front view only): the same person
seen from other sides (the runner's 24 views are 15 degrees apart; 12 = from behind), for the
issue's "random yaw" target; the table then also gives the figures per view.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idol_core import quat as Q  # noqa: E402
from idol_core.body import load_body  # noqa: E402
from idol_core.body.params import body_vertices  # noqa: E402
from idol_core.fit.api import FIT_THREADS, fit_image  # noqa: E402
from idol_core.fit.camera import mm_from_focal  # noqa: E402
from idol_core.fit.gravity import body_up  # noqa: E402
from idol_core.fit.smplify import FitBody, FitConfig, config_overrides  # noqa: E402
from idol_core.fit.synthetic import pa_mpjpe_mm  # noqa: E402
from idol_core.train.datasets import open_dataset  # noqa: E402
from idol_core.train.records import params_from_record  # noqa: E402


def lean_deg(up_cam: np.ndarray) -> float:
    """The body's up direction (camera frame: y down, z away) about the camera's x axis."""
    return float(np.degrees(np.arctan2(up_cam[2], -up_cam[1])))


def widened(photo: np.ndarray, k: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The photo [H, W, 3] padded with white to factor x its size (centred), and its intrinsics."""
    h, w = photo.shape[:2]
    nh, nw = 2 * round(h * factor / 2), 2 * round(w * factor / 2)
    y0, x0 = (nh - h) // 2, (nw - w) // 2
    out = np.ones((nh, nw, 3), np.float32)
    out[y0:y0 + h, x0:x0 + w] = photo
    k = k.copy()
    k[0, 2] += x0
    k[1, 2] += y0
    return out, k


def pitch_deg(world_to_camera: np.ndarray) -> float:
    """How far the camera looks down (deg): its optical axis (the world -> camera rotation's
    last row) against the horizontal plane of a +y-up world, whatever its heading
    (gravity.tilt_angles_deg measures from the level camera diag(1, -1, -1): a camera turned
    to the side reads +-180 there)."""
    return float(np.degrees(np.arcsin(np.clip(-world_to_camera[2, 1], -1.0, 1.0))))


def score(body, rec, res, k: np.ndarray, view: int) -> dict:
    cam = rec.cameras[view]
    wt = cam.world_to_camera.double().numpy()
    we = res.world_to_camera
    truth = params_from_record(rec)
    _, jt = body_vertices(body, truth)
    _, je = body_vertices(body, res.params)
    ct, ce = jt[:22] @ wt[:3, :3].T + wt[:3, 3], je[:22] @ we[:3, :3].T + we[:3, 3]
    rt = wt[:3, :3] @ Q.to_matrix(Q.from_axis_angle(truth.full_pose[0]))
    re = we[:3, :3] @ Q.to_matrix(Q.from_axis_angle(res.params.full_pose[0]))
    cos = np.clip((np.trace(rt.T @ re) - 1.0) / 2.0, -1.0, 1.0)
    pt, pe = ct - ct[:1], ce - ce[:1]
    turned = pe @ (rt @ re.T).T  # the fitted body with its root turned as the truth's
    scale = float((turned * pt).sum() / (turned * turned).sum())
    heading = lambda r: np.arctan2(r[0, 2], r[2, 2])  # noqa: E731  the body's +z about the camera's y axis
    return {"mpjpe": float(1000 * np.linalg.norm(pe - pt, axis=1).mean()),
            "root": float(np.degrees(np.arccos(cos))),
            "heading": float(np.degrees(np.angle(np.exp(1j * (heading(re) - heading(rt)))))),
            "root_free": float(1000 * np.linalg.norm(turned - pt, axis=1).mean()),
            "pa": pa_mpjpe_mm(ce, ct),
            "size": 100 * (1.0 / scale - 1.0),
            "lean": lean_deg(we[:3, :3] @ body_up(je)) - lean_deg(wt[:3, :3] @ body_up(jt)),
            "pitch": pitch_deg(we[:3, :3]) - pitch_deg(wt[:3, :3]),
            "focal": 100 * abs(res.intrinsics[0, 0] / k[0, 0] - 1.0),
            "depth": 100 * abs(ce[0, 2] / ct[0, 2] - 1.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="runner dataset folder(s), comma-separated")
    ap.add_argument("--split", default="all", help="train | test | all (default)")
    ap.add_argument("--max", type=int, default=0, help="at most this many subjects per folder (0: all)")
    ap.add_argument("--json", default="", help="also write the rows here")
    ap.add_argument("--widen", default="1,1", help="LO,HI: pad each render by a random factor (a wider lens)")
    ap.add_argument("--views", default="", help="ring views to fit each subject from (default: its front view)")
    ap.add_argument("--fit-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a FitConfig field for this run (repeatable; numbers only), e.g. w_gmm=0.05")
    args = ap.parse_args()
    body = load_body("free")
    try:
        cfg = FitConfig(**config_overrides(args.fit_set))
    except ValueError as e:
        ap.error(f"--fit-set {e}")
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    lo, hi = (float(v) for v in args.widen.split(","))
    rows = []
    print(f"{'subject':12s} {'v':>2s} {'mm':>4s} {'MPJPE':>6s} {'root':>5s} {'lean':>6s} {'pitch':>6s} {'focal%':>6s} {'depth%':>6s} {'s':>5s}")
    for root in args.data.split(","):
        for rec in open_dataset(root, args.split, args.max, "free", cache_views=False):
            factor = float(np.exp(np.random.default_rng(zlib.crc32(rec.name.encode())).uniform(np.log(lo), np.log(hi))))
            for view in ([int(v) for v in args.views.split(",")] if args.views else [rec.front_view]):
                photo, k = widened(np.ascontiguousarray(rec.view(view), np.float32),
                                   rec.cameras[view].K.double().numpy(), factor)
                t = time.perf_counter()
                res = fit_image(photo, body, cfg, make_crop=False, evaluate=False, fit_body=fb, clothing=False,
                                threads=FIT_THREADS)
                row = {"subject": rec.name, "view": view, "focal_mm": mm_from_focal(k[0, 0], photo.shape[1], photo.shape[0]),
                       **score(body, rec, res, k, view), "seconds": time.perf_counter() - t,
                       "focal_profile": res.focal_profile}
                rows.append(row)
                print(f"{row['subject']:12s} {view:2d} {row['focal_mm']:4.0f} {row['mpjpe']:6.1f} {row['root']:5.1f} {row['lean']:+6.1f} "
                      f"{row['pitch']:+6.1f} {row['focal']:6.1f} {row['depth']:6.1f} {row['seconds']:5.2f}", flush=True)
    a = {key: np.array([r[key] for r in rows]) for key in rows[0] if key not in ("subject", "focal_profile")}
    views = sorted({r["view"] for r in rows})
    if len(views) > 1:
        print("\nper view (mean; root: also the share of fits more than 90 degrees off, turned round)")
        print("view  MPJPE  root-right  PA   root  >90deg  |heading|  focal%  depth%")
        for v in views:
            m = a["view"] == v
            print(f"{v:4d} {a['mpjpe'][m].mean():6.1f} {a['root_free'][m].mean():8.1f} {a['pa'][m].mean():6.1f} "
                  f"{a['root'][m].mean():6.1f} {(a['root'][m] > 90).mean():6.2f} {np.abs(a['heading'][m]).mean():8.1f} "
                  f"{a['focal'][m].mean():8.1f} {a['depth'][m].mean():7.1f}")
    print(f"\n{len(rows)} fits             mean   median")
    for key, name in (("mpjpe", "MPJPE (mm)"), ("root_free", "  root made right (mm)"), ("pa", "  PA-MPJPE (mm)"),
                      ("root", "root orientation (deg)"), ("focal", "focal error (%)"),
                      ("depth", "depth error (%)"), ("seconds", "seconds per fit")):
        print(f"{name:24s} {a[key].mean():6.1f} {np.median(a[key]):6.1f}")
    for key, name in (("lean", "lean error (deg)"), ("heading", "heading error (deg)"), ("pitch", "pitch error (deg)"),
                      ("size", "body size error (%)")):
        print(f"{name:24s} {a[key].mean():+6.1f} (mean abs {np.abs(a[key]).mean():.1f})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
