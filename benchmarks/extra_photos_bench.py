"""Front-only vs front + back avatars (issue 16) on synthetic held-out subjects, WITH ESTIMATED FITS.

    PYTHONPATH=. .venv/bin/python benchmarks/extra_photos_bench.py [--data DIR] [--subjects 6]
        [--seed 1616] [--num-gaussians 50000] [--model tiny] [--threads 1] [--json out.json]
        [--picture docs/images/extra_photos_synthetic.png] [--no-known]

Subjects: rendered by the project's own runner (`python -m idol_blender.runner dataset`, 24 ring
views, 320 x 448, Workbench) with a seed no training run used (1616); made into DATA when it has
none (about 20 s a subject). Inputs: view 0 (0 degrees, the front) and view 12 (180 degrees,
the back), as photos: read, detected and fitted like any photo (fit_image / fit/multi.fit_images;
the known parameters are NOT used for the avatars). Scored: the 22 other views, PSNR on white,
front half (azimuth < 90 or > 270) and back half (90 - 270, inclusive), per subject and mean.

The avatars are posed as in the front photo's fit and seen by the dataset's cameras after one
similarity transform (scale, rotation, translation; Umeyama on all vertices) taking the fitted
front body onto the true posed body: the same alignment for both avatars (it only undoes the
fit's depth / scale ambiguity; the colours are each avatar's own). Also timed: seconds of the
front-only reconstruction core (fit + avatar) and of front + back, on the same machine in the
same run; the difference is the cost of the extra photo (target <= 5 s; wall and CPU
seconds: the machine is shared).

Two more tables put the figure in context: the PSNR inside the silhouettes only (pixels that are
the person in both the truth and the render: how right the colours are, whatever the fit's
pose errors do to the outline), and the same avatars made with the dataset's KNOWN fits of the
two views (the colour rule alone, without fitting errors; `--no-known` skips them).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def ensure_dataset(data: Path, n: int, seed: int) -> None:
    if (data / "index.json").exists():
        idx = json.loads((data / "index.json").read_text())
        if idx.get("num_complete", 0) >= n:
            return
    cmd = [sys.executable, "-m", "idol_blender.runner", "dataset", "--out", str(data), "--num-subjects", str(n),
           "--seed", str(seed), "--resolution", "320x448"]
    print("rendering the subjects:", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)


def similarity(a, b):
    """(s, R, t) minimising |s R a + t - b| over points a, b [N, 3] (Umeyama)."""
    import numpy as np

    ma, mb = a.mean(0), b.mean(0)
    a0, b0 = a - ma, b - mb
    u, sv, vt = np.linalg.svd(b0.T @ a0)
    d = np.sign(np.linalg.det(u @ vt))
    e = np.diag([1.0, 1.0, d])
    r = u @ e @ vt
    s = float((sv * np.diag(e)).sum() / (a0 ** 2).sum())
    return s, r, mb - s * r @ ma


def aligned_cameras(rec, fit, body, views):
    """The dataset cameras of `views` expressed for the fitted front body (module doc)."""
    import numpy as np
    import torch

    from idol_core.body.params import body_vertices
    from idol_core.render import Camera
    from idol_core.train.records import params_from_record

    est, _ = body_vertices(body, fit.params)
    gt, _ = body_vertices(body, params_from_record(rec))
    s, r, t = similarity(est, gt)
    cams = []
    for v in views:
        c = rec.cameras[v]
        w2c = c.world_to_camera.double().numpy()
        m = np.eye(4)
        m[:3, :3] = w2c[:3, :3] @ r
        m[:3, 3] = (w2c[:3, :3] @ t + w2c[:3, 3]) / s
        cams.append(Camera(c.K, torch.as_tensor(m), c.width, c.height, c.near, c.far))
    return cams


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="/tmp/idol_extra_photos_bench")
    ap.add_argument("--subjects", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1616)
    ap.add_argument("--num-gaussians", type=int, default=50_000)
    ap.add_argument("--model", default="tiny", help="tiny | baseline | checkpoint")
    ap.add_argument("--back-view", type=int, default=12)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default="")
    ap.add_argument("--picture", default="", help="PNG: per subject the back view, front-only, front + back")
    ap.add_argument("--no-known", action="store_true", help="skip the known-fit reference rows")
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import numpy as np
    import torch

    torch.set_num_threads(a.threads)
    from idol_core.avatar.multiview import multi_baseline_avatar, multi_network_avatar
    from idol_core.avatar.photo import baseline_avatar, network_avatar
    from idol_core.body import load_body
    from idol_core.body.sampling import sample_surface_by_uv
    from idol_core.fit.api import fit_image
    from idol_core.fit.multi import fit_images
    from idol_core.io.images import read_image, write_image
    from idol_core.skinning import weight_volume_for
    from idol_core.train.data_adapter import open_folder
    from idol_core.train.evaluate import render_avatar
    from idol_core.train.losses import image_metrics
    from idol_core.train.records import known_fit, person_mask

    data = Path(a.data)
    ensure_dataset(data, a.subjects, a.seed)
    records = open_folder(data, "all")[: a.subjects]
    body = load_body("free")
    samples = sample_surface_by_uv(body, a.num_gaussians, 0)
    volume = weight_volume_for(body)
    if a.model != "baseline":
        from idol_core.model.inference import load_model

        net = load_model(a.model, "cpu")
    rows, tiles, secs, cpu = [], [], {"front_only": [], "front_back": []}, {"front_only": [], "front_back": []}
    for rec in records:
        front = data / rec.name / "views" / "000.png"
        back = data / rec.name / "views" / f"{a.back_view:03d}.png"
        t, c = time.perf_counter(), time.process_time()
        img = read_image(front)
        fit1 = fit_image(img, body)
        av1 = baseline_avatar(body, samples, fit1, img.rgb, volume) if a.model == "baseline" else \
            network_avatar(net, body, samples, fit1, img.rgb, volume)
        secs["front_only"].append(time.perf_counter() - t)
        cpu["front_only"].append(time.process_time() - c)
        t, c = time.perf_counter(), time.process_time()
        pf = fit_images(front, [back], body)
        photos = [im.rgb for im in pf.images]
        av2 = multi_baseline_avatar(body, samples, pf.fits, photos, volume) if a.model == "baseline" else \
            multi_network_avatar(net, body, samples, pf.fits, photos, volume)
        secs["front_back"].append(time.perf_counter() - t)
        cpu["front_back"].append(time.process_time() - c)
        avatars = [("front_only", av1, fit1), ("front_back", av2, pf.front)]
        if not a.no_known:
            k0, k1 = known_fit(rec), known_fit(replace(rec, front_view=a.back_view))
            kp = [k0.crop.image, k1.crop.image]
            ka1 = baseline_avatar(body, samples, k0, kp[0], volume) if a.model == "baseline" else \
                network_avatar(net, body, samples, k0, kp[0], volume)
            ka2 = multi_baseline_avatar(body, samples, [k0, k1], kp, volume) if a.model == "baseline" else \
                multi_network_avatar(net, body, samples, [k0, k1], kp, volume)
            avatars += [("known_front_only", ka1, k0), ("known_front_back", ka2, k0)]
        views = [v for v in range(rec.num_views) if v not in (rec.front_view, a.back_view)]
        az = np.array([360.0 * v / rec.num_views for v in views])
        gt = torch.as_tensor(np.stack([rec.view(v) for v in views]))
        row = {"subject": rec.name}
        gmask = np.stack([person_mask(g) for g in gt.numpy()]) > 0
        back_half = (az >= 90) & (az <= 270)
        for key, av, fit in avatars:
            cams = aligned_cameras(rec, fit, body, views + [a.back_view]) if not key.startswith("known") else \
                [rec.cameras[v] for v in views + [a.back_view]]
            pred = render_avatar(av, body, fit, cams)
            psnr = np.array(image_metrics(pred[:-1], gt)["psnr"])
            p = pred[:-1].numpy()
            both = gmask & (np.stack([person_mask(x) for x in p]) > 0)
            se = ((p - gt.numpy()) ** 2).mean(-1)
            inside = -10 * np.log10((se * both).sum((1, 2)) / np.maximum(both.sum((1, 2)), 1))
            row[key] = {"front_half": float(psnr[~back_half].mean()), "back_half": float(psnr[back_half].mean()),
                        "all": float(psnr.mean()), "inside_front_half": float(inside[~back_half].mean()),
                        "inside_back_half": float(inside[back_half].mean()), "inside_all": float(inside.mean())}
            row[key + "_back_render"] = pred[-1].numpy()
        row["stature_ratio"] = pf.metrics["stature_ratio"]
        rows.append(row)
        tiles.append([rec.view(a.back_view), row.pop("front_only_back_render"), row.pop("front_back_back_render")])
        for k in [k for k in row if k.endswith("_back_render")]:
            row.pop(k)
        print(f"{rec.name}: front-only front {row['front_only']['front_half']:.2f} back {row['front_only']['back_half']:.2f} | "
              f"front+back front {row['front_back']['front_half']:.2f} back {row['front_back']['back_half']:.2f} dB; "
              f"{secs['front_only'][-1]:.1f} s / {secs['front_back'][-1]:.1f} s", flush=True)
    mean = lambda k, h: float(np.mean([r[k][h] for r in rows]))  # noqa: E731

    def table(title, a_key, b_key, prefix=""):
        print(f"\n{title}")
        print("| avatar | front half (<90, >270 deg) | back half (90-270 deg) | all |")
        print("|---|---|---|---|")
        for k, name in ((a_key, "front only"), (b_key, "front + back")):
            print(f"| {name} | {mean(k, prefix + 'front_half'):.2f} | {mean(k, prefix + 'back_half'):.2f} | "
                  f"{mean(k, prefix + 'all'):.2f} |")
        d = [mean(b_key, prefix + h) - mean(a_key, prefix + h) for h in ("front_half", "back_half", "all")]
        print(f"| difference | {d[0]:+.2f} | {d[1]:+.2f} | {d[2]:+.2f} |")
        return d

    n_v = len(views)
    d_front, d_back, _ = table(f"PSNR (dB), {len(rows)} subjects, model {a.model}, ESTIMATED fits, {n_v} views scored",
                               "front_only", "front_back")
    table("the same, PSNR inside the silhouettes only (truth and render both the person)", "front_only", "front_back",
          "inside_")
    if not a.no_known:
        table("reference: KNOWN fits of both views (no fitting error), PSNR", "known_front_only", "known_front_back")
        table("reference: KNOWN fits, PSNR inside the silhouettes", "known_front_only", "known_front_back", "inside_")
    print(f"targets: back half >= +3 dB ({'met' if d_back >= 3 else 'MISSED'}), front half no worse "
          f"({'met' if d_front >= -0.05 else 'MISSED'})")
    for what, d in (("wall", secs), ("CPU", cpu)):
        s1, s2 = np.mean(d["front_only"]), np.mean(d["front_back"])
        print(f"{what} seconds (fit + avatar, mean of {len(rows)}): front only {s1:.2f}, front + back {s2:.2f}, "
              f"the extra photo {s2 - s1:.2f} s (ratio {s2 / s1:.2f}; target <= 5 s)")
    if a.picture:
        import cv2

        h = 224
        def fit_h(x):
            x = np.asarray(x, np.float32)
            return cv2.resize(x, (round(x.shape[1] * h / x.shape[0]), h), interpolation=cv2.INTER_AREA)
        grid = np.concatenate([np.concatenate([fit_h(x) for x in t], 1) for t in tiles[:4]], 0)
        write_image(a.picture, grid)
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "seconds": secs}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
