"""Benchmark for `idol fit` (not a test). Prints a table:

(a) synthetic renders with known parameters (random A-pose-like poses and shapes, exact
    silhouette + projected landmarks with noise as the "detection"): MPJPE (mm, pelvis-aligned,
    22 body joints) and silhouette IoU. Targets: IoU >= 0.9, MPJPE <= 60 mm. Also the shape's
    fullness error (volume / height^3 vs the truth), on the exact mask and on a mask dilated
    by 2 % of the height (loose clothes: a clothing-robust fit stays near the true fullness).
    The clothing layer (fit/clothing.py): IoU of body + layer, mean |d| (tight bodies: ~0), and
    MPJPE / IoU without the layer (the body must not change).
(b) the real photos in examples/photos: keypoint reprojection error (px) and IoU of the
    rendered fitted body vs the mediapipe mask, and of body + clothing layer. Target IoU >= 0.8
    for full-body photos.
(c) seconds per photo (warm: mediapipe and torch already loaded), target <= 3 s; CPU seconds too.

    python benchmarks/fit_bench.py [--body free|smplx --smplx-dir DIR] [--cases 10] [--previews docs/images]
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
from idol_core.fit import render  # noqa: E402
from idol_core.body.params import body_vertices  # noqa: E402
from idol_core.fit.api import FIT_THREADS, fit_image, preview_image  # noqa: E402
from idol_core.fit.clothing import clothed_vertices  # noqa: E402
from idol_core.fit.smplify import FitBody, FitConfig  # noqa: E402
from idol_core.fit.synthetic import loose_clothes, make_case, mpjpe_mm, shape_fullness  # noqa: E402
from idol_core.io.images import read_image, write_image  # noqa: E402

PHOTOS = ROOT / "examples" / "photos"
PREVIEW_NAMES = {"pose2sim_cam01_frame000.jpg": "pose2sim", "opencv_messi5.jpg": "messi", "skimage_astronaut.png": "astronaut"}
FULL_BODY = {"pose2sim_cam01_frame000.jpg": True, "opencv_messi5.jpg": True, "skimage_astronaut.png": False}


def synthetic(body, cfg: FitConfig, n: int, with_hands: bool) -> list[dict]:
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    rows = []
    for seed in range(n):
        case = make_case(body, seed=100 + seed, with_hands=with_hands)
        t, c = time.perf_counter(), time.process_time()
        res = fit_image(case.image, body, cfg, detection=case.detection, make_crop=False, evaluate=False, fit_body=fb,
                        threads=FIT_THREADS)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        verts, _ = body_vertices(body, res.params)
        w, h = res.image_size

        def sil(v, r):
            cam = v @ r.camera["R"].T + r.camera["t"]
            return render.rasterize_silhouette(render.project(cam, r.intrinsics), body.faces, w, h, cam[:, 2])

        # the same person in loose clothes (mask dilated by 2 % of the height): the body must not fill them
        loose = loose_clothes(case)
        res_l = fit_image(loose.image, body, cfg, detection=loose.detection, make_crop=False, evaluate=False, fit_body=fb,
                          threads=FIT_THREADS)
        verts_l, _ = body_vertices(body, res_l.params)
        full = shape_fullness(body, case.params)
        # the body without the layer is the same body: no clothing stage
        res_n = fit_image(case.image, body, cfg, detection=case.detection, make_crop=False, evaluate=False, fit_body=fb,
                          threads=FIT_THREADS, clothing=False)
        rows.append({"mpjpe": mpjpe_mm(body, res.params, case.joints),
                     "pa_mpjpe": mpjpe_mm(body, res.params, case.joints, procrustes=True),
                     "iou": render.iou(sil(verts, res), case.mask),
                     "iou_clothed": render.iou(sil(clothed_vertices(verts, body.faces, res.clothing), res), case.mask),
                     "d_mean": 1000 * float(np.abs(res.clothing).mean()), "d_max": 1000 * float(np.abs(res.clothing).max()),
                     "same_body": float(max(np.abs(v - res_n.params.to_idol_json()[k]).max()
                                                for k, v in res.params.to_idol_json().items())),
                     "loose_iou": render.iou(sil(verts_l, res_l), loose.mask),
                     "loose_iou_clothed": render.iou(sil(clothed_vertices(verts_l, body.faces, res_l.clothing), res_l), loose.mask),
                     "loose_d_mean": 1000 * float(res_l.clothing.mean()), "clothing_s": res.timings.get("clothing", 0.0),
                     "focal_err": abs(res.camera["focal"][0] / case.k[0, 0] - 1.0), "wall": wall, "cpu": cpu,
                     "fullness": shape_fullness(body, res.params) / full - 1.0,
                     "loose_fullness": shape_fullness(body, res_l.params) / full - 1.0,
                     "loose_mpjpe": mpjpe_mm(body, res_l.params, case.joints)})
    return rows


def photos(body, cfg: FitConfig, previews: Path | None) -> list[dict]:
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    rows = []
    for p in sorted(PHOTOS.glob("*")):
        if p.suffix.lower() not in (".jpg", ".png"):
            continue
        im = read_image(p)
        fit_image(im, body, cfg, fit_body=fb, threads=FIT_THREADS, make_crop=False, evaluate=False)  # warm-up (first-call costs)
        t, c = time.perf_counter(), time.process_time()
        res = fit_image(im, body, cfg, fit_body=fb, threads=FIT_THREADS, make_crop=True, evaluate=False)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        from idol_core.fit.api import evaluate_fit

        m = evaluate_fit(res, body)
        rows.append({"photo": p.name, "full_body": FULL_BODY.get(p.name, True), "reproj": m["reproj_px"],
                     "reproj_rel": m["reproj_px"] / max(res.image_size), "iou": m["mask_iou"],
                     "iou_clothed": m.get("mask_iou_clothed", float("nan")), "d_mean": m.get("clothing_mean_mm", 0.0),
                     "wall": wall, "cpu": cpu, "detect": res.timings["detect"], "fit": res.timings["fit"],
                     "clothing": res.timings.get("clothing", 0.0), "warnings": res.warnings})
        if previews is not None:
            pic = preview_image(res, body, im.rgb, max_side=560, side_view=True)
            pic = np.round(pic * 31.0) / 31.0  # 5 bits per channel: docs PNGs stay small
            write_image(previews / f"fit_{PREVIEW_NAMES.get(p.name, p.stem)}.png", pic)
    return rows


def _print_synthetic(syn: list[dict]) -> None:
    col = lambda k: np.array([r[k] for r in syn])  # noqa: E731
    mp, pa, iou = col("mpjpe"), col("pa_mpjpe"), col("iou")
    print(f"\n(a) synthetic, {len(syn)} cases           mean  median   worst   target")
    print(f"    MPJPE (mm, pelvis-aligned)   {mp.mean():6.1f}  {np.median(mp):6.1f}  {mp.max():6.1f}   <= 60")
    print(f"    PA-MPJPE (mm, Procrustes)    {pa.mean():6.1f}  {np.median(pa):6.1f}  {pa.max():6.1f}")
    print(f"    silhouette IoU               {iou.mean():6.3f}  {np.median(iou):6.3f}  {iou.min():6.3f}   >= 0.9")
    ic = col("iou_clothed")
    print(f"      body + clothing layer      {ic.mean():6.3f}  {np.median(ic):6.3f}  {ic.min():6.3f}")
    dm = col("d_mean")
    print(f"    clothing layer mean |d| (mm) {dm.mean():6.1f}  {np.median(dm):6.1f}  {dm.max():6.1f}   (tight body: ~0)")
    print(f"      max |d| (mm)               {col('d_max').mean():6.1f}  {np.median(col('d_max')):6.1f}  {col('d_max').max():6.1f}")
    print(f"      body parameters with / without the layer: max difference {col('same_body').max():.1e}")
    print(f"    focal error (relative)       {col('focal_err').mean():6.3f}")
    fu, lf = 100 * col("fullness"), 100 * col("loose_fullness")
    print(f"    fullness error (%, vol/h^3)  {fu.mean():+6.1f}  {np.median(fu):+6.1f}  {fu[np.abs(fu).argmax()]:+6.1f}")
    print(f"    loose clothes (mask +2 % of height):")
    print(f"      fullness error (%)         {lf.mean():+6.1f}  {np.median(lf):+6.1f}  {lf[np.abs(lf).argmax()]:+6.1f}")
    lm = col("loose_mpjpe")
    print(f"      MPJPE (mm)                 {lm.mean():6.1f}  {np.median(lm):6.1f}  {lm.max():6.1f}")
    li, lc, ld = col("loose_iou"), col("loose_iou_clothed"), col("loose_d_mean")
    print(f"      IoU body                   {li.mean():6.3f}  {np.median(li):6.3f}  {li.min():6.3f}")
    print(f"      IoU body + clothing layer  {lc.mean():6.3f}  {np.median(lc):6.3f}  {lc.min():6.3f}")
    print(f"      clothing mean |d| (mm)     {ld.mean():6.1f}  {np.median(ld):6.1f}  {ld.max():6.1f}")
    print(f"    fit seconds (wall / CPU)     {col('wall').mean():6.2f} / {col('cpu').mean():.2f}  "
          f"(clothing layer {col('clothing_s').mean():.2f})")


def _print_photos(rows: list[dict]) -> None:
    print("\n(b, c) real photos               reproj px (% of long side)  mask IoU body / +clothing  mean d mm  target"
          "   wall s  CPU s  (detect + fit + clothing)")
    for r in rows:
        tgt = ">= 0.8" if r["full_body"] else "(upper)"
        print(f"    {r['photo']:30s} {r['reproj']:6.1f} ({100 * r['reproj_rel']:4.2f} %)        {r['iou']:.3f} / {r['iou_clothed']:.3f}"
              f"          {r['d_mean']:5.1f}  {tgt:7s} {r['wall']:6.2f} {r['cpu']:6.2f}  "
              f"({r['detect']:.2f} + {r['fit']:.2f} + {r['clothing']:.2f})")
        for w in r["warnings"]:
            print(f"        warning: {w}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", default="free", choices=("free", "smplx"))
    ap.add_argument("--smplx-dir")
    ap.add_argument("--cases", type=int, default=10)
    ap.add_argument("--hands", action="store_true", help="synthetic cases include hand keypoints")
    ap.add_argument("--previews", type=Path, help="write fit_<photo>.png previews here")
    ap.add_argument("--skip-photos", action="store_true")
    args = ap.parse_args(argv)
    body = load_body(args.body, args.smplx_dir)
    cfg = FitConfig()
    print(f"body: {body.name} ({body.num_vertices} vertices, {body.num_betas} shape components, {cfg.num_betas} fitted)")
    if args.cases > 0:
        _print_synthetic(synthetic(body, cfg, args.cases, args.hands))
    if not args.skip_photos:
        if args.previews:
            args.previews.mkdir(parents=True, exist_ok=True)
        _print_photos(photos(body, cfg, args.previews))
    return 0


if __name__ == "__main__":
    sys.exit(main())
