"""Back and side renders of the bundled photos: `--model baseline` (the mirrored fill), tiny as
the network predicts it (`--no-completion`, the default before issue 21) and tiny with the
part-aware completion of the unseen side (avatar/complete.py, the default now).

    PYTHONPATH=. .venv/bin/python benchmarks/backs_bench.py [--photos examples/photos]
        [--images docs/images] [--num-gaussians 50000] [--threads 2] [--json out.json]

One fit per photo; the three avatars share it, the samples and the network forward. Picture per
photo: IMAGES/backs_<photo>.png, rows baseline / tiny before / tiny + completion, columns the
matted crop, then front, left, back, right renders of the avatar posed as in the photo. Prints
the seconds of the default network path (prior + network + completion) and of the completion
alone (avatar.meta) per photo.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def label(img, text):
    import cv2

    img = (img * 255).astype("uint8").copy()
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img.astype("float32") / 255


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photos", default=str(ROOT / "examples" / "photos"))
    ap.add_argument("--images", default=str(ROOT / "out" / "backs_bench"))
    ap.add_argument("--num-gaussians", type=int, default=50_000)
    ap.add_argument("--tile", type=int, default=224, help="tile height (px) of the picture")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import numpy as np
    import torch

    torch.set_num_threads(a.threads)
    from idol_core.avatar.deform import AvatarDeformer
    from idol_core.avatar.photo import baseline_avatar, network_avatar, posed_to_photo
    from idol_core.avatar.preview import fit_height, render_views
    from idol_core.body import BodyModel, load_body
    from idol_core.body.sampling import sample_surface_by_uv
    from idol_core.fit.api import FIT_THREADS, fit_image
    from idol_core.io.images import read_image, write_image
    from idol_core.render import GaussianSet
    from idol_core.skinning import weight_volume_for

    body = load_body("free")
    samples = sample_surface_by_uv(body, a.num_gaussians, 0)
    volume = weight_volume_for(body)
    images = Path(a.images)
    images.mkdir(parents=True, exist_ok=True)
    photos = sorted(p for p in Path(a.photos).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    results = {}
    for photo in photos:
        img = read_image(photo)
        fit = fit_image(img, body, threads=FIT_THREADS)
        base = baseline_avatar(body, samples, fit, img.rgb, volume)
        raw = network_avatar("tiny", body, samples, fit, img.rgb, volume, complete=False)
        t = time.perf_counter()
        done = network_avatar("tiny", body, samples, fit, img.rgb, volume)  # the default path
        secs = time.perf_counter() - t
        info = done.meta["completion"]
        results[photo.stem] = {"network_path_s": round(secs, 3), **info}
        print(f"{photo.name}: network path {secs:.2f} s, completion {info}")
        rows = []
        for name, av in (("baseline", base), ("tiny before", raw), ("tiny + completion", done)):
            p = posed_to_photo(av, AvatarDeformer(av, BodyModel(body)), fit)
            g = GaussianSet.from_arrays(p)
            views = render_views(g, ("front", "left", "back", "right"), size=(160, 224))
            tiles = [fit_height(v, a.tile) for v in [fit.crop.image, *views]]
            tiles[0] = label(tiles[0], name)
            gap = np.ones((a.tile, 4, 3), np.float32)
            rows.append(np.concatenate([x for t_ in tiles for x in (t_, gap)][:-1], 1))
        w = max(r.shape[1] for r in rows)
        sheet = np.ones((len(rows) * (a.tile + 4) - 4, w, 3), np.float32)
        for i, r in enumerate(rows):
            sheet[i * (a.tile + 4): i * (a.tile + 4) + a.tile, : r.shape[1]] = r
        write_image(images / f"backs_{photo.stem}.png", sheet)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
