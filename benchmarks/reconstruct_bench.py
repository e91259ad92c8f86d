"""`idol reconstruct` on the bundled real photos with several models: seconds per stage (from
each run's report.json) and one picture per photo with every model's preview row.

    .venv/bin/python benchmarks/reconstruct_bench.py [--models baseline,tiny] [--photos DIR]
        [--out out/reconstruct_bench] [--images docs/images] [--threads 2] [--json out.json]

Each (photo, model) runs in-process after one warm-up reconstruct (torch / mediapipe start-up
excluded; printed separately). Pictures: IMAGES/reconstruct_<photo>.png, rows = models, each row
= the matted crop + front / left / back renders of the avatar posed as in the photo.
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
PHOTOS = ROOT.parent / "shared" / "assets" / "photos"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="baseline,tiny")
    ap.add_argument("--photos", default=str(PHOTOS))
    ap.add_argument("--out", default=str(ROOT / "out" / "reconstruct_bench"))
    ap.add_argument("--images", default="", help="folder for reconstruct_<photo>.png (default: --out)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import numpy as np
    import torch

    torch.set_num_threads(a.threads)
    from idol_core.io.images import read_image, write_image
    from idol_core.fit.api import FIT_THREADS
    from idol_core.pipeline.reconstruct import ReconstructOptions, reconstruct
    from idol_core.avatar.preview import fit_height

    models = [m for m in a.models.split(",") if m]
    photos = sorted(p for p in Path(a.photos).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    out, images = Path(a.out), Path(a.images or a.out)
    images.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    reconstruct(photos[0], out / "_warmup", ReconstructOptions(model=models[0], fit_threads=FIT_THREADS))
    print(f"warm-up (imports, mediapipe graphs, renderer kernel): {time.perf_counter() - t:.1f} s")
    results = {}
    for photo in photos:
        rows = []
        for m in models:
            d = out / f"{photo.stem}_{m}"
            t, c = time.perf_counter(), time.process_time()
            reconstruct(photo, d, ReconstructOptions(model=m, fit_threads=FIT_THREADS))
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            rep = json.loads((d / "report.json").read_text())
            results[f"{photo.stem}/{m}"] = {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "seconds": rep["seconds"],
                                            "model": rep["model"], "num_gaussians": rep["num_gaussians"]}
            stages = ", ".join(f"{k} {v:.2f}" for k, v in rep["seconds"].items())
            print(f"{photo.name} [{m}]: wall {wall:.1f} s, cpu {cpu:.1f} s | {stages}")
            rows.append(read_image(d / "preview.png").rgb)
        h = 320
        tiles = [fit_height(r, h) for r in rows]
        sheet = np.ones((len(tiles) * (h + 6), max(t.shape[1] for t in tiles), 3), np.float32)
        for i, tile in enumerate(tiles):
            sheet[i * (h + 6): i * (h + 6) + h, : tile.shape[1]] = tile
        write_image(images / f"reconstruct_{photo.stem}.png", sheet)
    keys = list(dict.fromkeys(k for r in results.values() for k in r["seconds"]))
    print("seconds per stage (report.json), then the whole call:")
    print("| photo / model | " + " | ".join(keys) + " | wall | cpu |")
    print("|---|" + "---|" * (len(keys) + 2))
    for name, r in results.items():
        print(f"| {name} | " + " | ".join(f"{r['seconds'].get(k, float('nan')):.2f}" for k in keys)
              + f" | {r['wall_s']:.2f} | {r['cpu_s']:.2f} |")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
