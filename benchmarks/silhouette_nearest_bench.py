"""Benchmark (not a test): the silhouette term's nearest-sample lookup (fit/silhouette.py), k-d
trees against the brute-force [B, N] distance matrix it replaced, on the photo fit's shapes
(6 focal candidates x 2000 body samples, 400 mask boundary pixels), in one run. Prints ms per
call, the ratio, and that both give the same distances.

    python benchmarks/silhouette_nearest_bench.py [--calls 50]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idol_core.fit.api import FIT_THREADS  # noqa: E402
from idol_core.fit.silhouette import SilhouetteTarget  # noqa: E402


def brute_force(boundary: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """The reference: argmin over the [(K,) B, N] squared-distance matrix."""
    d2 = (uv * uv).sum(-1)[..., None, :] - 2.0 * boundary @ uv.transpose(-1, -2)
    return d2.argmin(-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(FIT_THREADS)
    h, w = 896, 640
    yy, xx = np.mgrid[:h, :w]
    mask = (((xx - w / 2) / 150.0) ** 2 + ((yy - h / 2) / 380.0) ** 2 < 1.0).astype(np.float32)  # a person-sized blob
    target = SilhouetteTarget(mask)
    rng = np.random.default_rng(0)
    uv = torch.tensor(rng.normal([w / 2, h / 2], [90.0, 230.0], size=(6, 2000, 2)), dtype=torch.float32)
    target.refresh = 1  # every call looks the samples up
    timings = {}
    for name, run in (("k-d trees (fit/silhouette.py)", lambda: target.distances(uv)[1]),
                      ("distance matrix (reference)", lambda: brute_force(target.boundary, uv))):
        run()
        t = time.perf_counter()
        for _ in range(args.calls):
            run()
        timings[name] = 1e3 * (time.perf_counter() - t) / args.calls
        print(f"{name:32s} {timings[name]:7.2f} ms per call")
    kd, ref = timings["k-d trees (fit/silhouette.py)"], timings["distance matrix (reference)"]
    cover = target.distances(uv)[1]  # [K, B] each boundary pixel's distance to its nearest sample
    nearest = brute_force(target.boundary, uv)
    cover_ref = (target.boundary - uv.gather(-2, nearest[..., None].expand(*nearest.shape, 2))).norm(dim=-1)
    print(f"ratio k-d / matrix {kd / ref:.2f} (the k-d timing includes the rest of the term); "
          f"max difference of the boundary distances {float((cover - cover_ref).abs().max()):.2e} px")


if __name__ == "__main__":
    main()
