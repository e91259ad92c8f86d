"""Real evidence for extra photos (issue 16): one person photographed from the front and from
behind at the same moment (Pose2Sim's Demo_SinglePerson, cameras 01 and 03, frame 0: the two
bundled photos), reconstructed front-only and front + back, both avatars seen from the back
camera.

    PYTHONPATH=. .venv/bin/python benchmarks/extra_photos_real.py [--front examples/photos/pose2sim_cam01_frame000.jpg]
        [--back examples/photos/pose2sim_cam03_frame000.jpg] [--model tiny] [--num-gaussians 50000]
        [--picture docs/images/extra_photos_pose2sim.png] [--turn docs/images/extra_photos_pose2sim_turn.png]

"Seen from the back camera": each avatar posed as in the BACK photo's fit (its pose and
translation; each avatar keeps its own shape) and rendered with that fit's camera, on white, so it
lies over the back photo. Scored: PSNR and mean absolute colour error inside the back photo's
person mask where the avatar covers it (the colours; both avatars share the back fit's
geometry). Picture: the back photo | front-only | front + back, cropped to the person. --turn:
the front + back avatar posed as in the front photo, seen from the front, left, back and right.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PHOTOS = ROOT / "examples" / "photos"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--front", default=str(PHOTOS / "pose2sim_cam01_frame000.jpg"))
    ap.add_argument("--back", default=str(PHOTOS / "pose2sim_cam03_frame000.jpg"))
    ap.add_argument("--model", default="tiny")
    ap.add_argument("--num-gaussians", type=int, default=50_000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--picture", default="")
    ap.add_argument("--height", type=int, default=300, help="picture tile height (px)")
    ap.add_argument("--turn", default="", help="PNG: the front + back avatar from 4 sides")
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import cv2
    import numpy as np
    import torch

    torch.set_num_threads(a.threads)
    from idol_core.avatar.deform import AvatarDeformer
    from idol_core.avatar.multiview import multi_baseline_avatar, multi_network_avatar
    from idol_core.avatar.photo import baseline_avatar, network_avatar, posed_to_photo
    from idol_core.avatar.preview import render_views
    from idol_core.render import GaussianSet
    from idol_core.body import BodyModel, load_body
    from idol_core.body.sampling import sample_surface_by_uv
    from idol_core.fit.api import fit_image
    from idol_core.fit.multi import fit_images
    from idol_core.io.images import WORK_MEGAPIXELS, read_image, write_image
    from idol_core.render import Camera, render
    from idol_core.skinning import weight_volume_for

    body = load_body("free")
    samples = sample_surface_by_uv(body, a.num_gaussians, 0)
    volume = weight_volume_for(body)
    t = time.perf_counter()
    img = read_image(a.front, work_mp=WORK_MEGAPIXELS)
    fit1 = fit_image(img, body)
    av1 = baseline_avatar(body, samples, fit1, img.rgb, volume) if a.model == "baseline" else \
        network_avatar(a.model, body, samples, fit1, img.rgb, volume)
    s1 = time.perf_counter() - t
    t = time.perf_counter()
    pf = fit_images(a.front, [a.back], body)
    photos = [im.rgb for im in pf.images]
    av2 = multi_baseline_avatar(body, samples, pf.fits, photos, volume) if a.model == "baseline" else \
        multi_network_avatar(a.model, body, samples, pf.fits, photos, volume)
    s2 = time.perf_counter() - t
    back_fit, back_rgb = pf.extras[0], photos[1]
    w, h = back_fit.image_size
    cam = Camera(torch.as_tensor(back_fit.intrinsics), torch.as_tensor(back_fit.world_to_camera), w, h)

    def seen_from_back(av):
        p = posed_to_photo(av, AvatarDeformer(av, BodyModel(body)), back_fit)
        g = GaussianSet.from_arrays(p)
        with torch.no_grad():
            out = render(g, [cam], antialias=True)
        return out.image[0].clamp(0, 1).numpy(), out.alpha[0].numpy() if getattr(out, "alpha", None) is not None else None

    mask = back_fit.mask > 0.5
    interior = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    renders = []
    print(f"photos: front {Path(a.front).name}, back {Path(a.back).name}; model {a.model}; "
          f"seconds fit + avatar: front only {s1:.1f}, front + back {s2:.1f}")
    for name, av in (("front only", av1), ("front + back", av2)):
        rgb, alpha = seen_from_back(av)
        cover = interior & ((alpha[..., 0] if alpha is not None and alpha.ndim == 3 else alpha) > 0.5
                            if alpha is not None else rgb.min(-1) < 0.97)
        err = rgb[cover] - back_rgb[cover]
        mse = float((err ** 2).mean())
        print(f"{name:>13}: back camera, inside the back photo's person mask ({cover.sum()} px): "
              f"PSNR {-10 * np.log10(mse):.2f} dB, mean |error| {np.abs(err).mean():.3f}")
        renders.append(rgb)
    if a.picture:
        ys, xs = np.nonzero(mask)
        pad = int(0.05 * (ys.max() - ys.min()))
        y0, y1 = max(0, ys.min() - pad), min(h, ys.max() + pad)
        x0, x1 = max(0, xs.min() - pad), min(w, xs.max() + pad)
        tiles = []
        for im in (back_rgb, *renders):
            c = im[y0:y1, x0:x1]
            tiles.append(cv2.resize(c, (round(c.shape[1] * a.height / c.shape[0]), a.height), interpolation=cv2.INTER_AREA))
        gap = np.ones((a.height, 6, 3), np.float32)
        row = np.concatenate([tiles[0], gap, tiles[1], gap, tiles[2]], 1)
        for i, text in enumerate(("back photo", "front only", "front + back")):
            x = sum(t.shape[1] + 6 for t in tiles[:i]) + 4
            cv2.putText(row, text, (x, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        write_image(a.picture, row)
        print(f"picture: {a.picture}")
    if a.turn:
        p = posed_to_photo(av2, AvatarDeformer(av2, BodyModel(body)), pf.front)
        g = GaussianSet.from_arrays(p)
        write_image(a.turn, np.concatenate(render_views(g, ("front", "left", "back", "right"), size=(240, 336)), 1))
        print(f"picture: {a.turn}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
