"""Benchmark for the person detector (not a test): the torch port of mediapipe's pose and hand
models (idol_core.detect) against mediapipe 0.10.21's legacy solutions, on the parity cases of
tests/test_detect.py (the bundled photos as they are, mirrored, rotated by 90 degrees).

Prints per case: keypoint error (median / max px, all 33 landmarks), mask IoU, hands found by
each and their median error, and seconds per detect_person (warm) for both backends and
their ratio. Needs mediapipe 0.10.21 (Python <= 3.12, the pinned .venv); without it, only the
port's seconds and the comparison with the stored reference are printed.

    python benchmarks/detect_bench.py [--threads N]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import mediapipe_legacy as legacy  # noqa: E402
from idol_core.fit.detect import detect_person  # noqa: E402


def _timed(rgb, name, repeats=3):
    detect_person(rgb, name=name)  # warm
    t = time.perf_counter()
    for _ in range(repeats):
        det = detect_person(rgb, name=name)
    return det, (time.perf_counter() - t) / repeats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    live = legacy.available()
    stored = np.load(legacy.REFERENCE, allow_pickle=False)
    print(f"legacy side: {'mediapipe 0.10.21 live' if live else 'stored reference (no mediapipe here)'}; "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'case':34s} {'kp median':>9s} {'kp max':>7s} {'mask IoU':>8s}  {'hands legacy/port (median px)':32s} "
          f"{'port s':>6s} {'legacy s':>8s} {'ratio':>5s}")
    medians = []
    for name, rgb in legacy.cases():
        det, t_port = _timed(rgb, name)
        got = legacy.summary(det)
        if live:
            with legacy.legacy_backend():
                ref_det, t_legacy = _timed(rgb, name)
            ref = legacy.summary(ref_det)
        else:
            ref, t_legacy = {k: stored[f"{name}/{k}"] for k in got}, float("nan")
        err = np.hypot(*(got["keypoints"][:, :2] - ref["keypoints"][:, :2]).T)
        medians.append(np.median(err))
        n = rgb.shape[0] * rgb.shape[1]
        a = np.unpackbits(ref["mask_bits"])[:n].astype(bool)
        b = np.unpackbits(got["mask_bits"])[:n].astype(bool)
        hands = []
        for side in ("left", "right"):
            r, g = ref[f"hand_{side}"], got[f"hand_{side}"]
            fr, fg = not np.isnan(r).all(), not np.isnan(g).all()
            cell = f"{side[0]}:{'y' if fr else 'n'}/{'y' if fg else 'n'}"
            if fr and fg:
                cell += f" ({np.median(np.hypot(*(r[:, :2] - g[:, :2]).T)):.2f})"
            hands.append(cell)
        print(f"{name:34s} {np.median(err):9.2f} {err.max():7.2f} {(a & b).sum() / (a | b).sum():8.4f}  "
              f"{'  '.join(hands):32s} {t_port:6.2f} {t_legacy:8.2f} {t_port / t_legacy:5.2f}")
    print(f"keypoint median over cases: {np.median(medians):.2f} px (target <= 1 px per photo)")


if __name__ == "__main__":
    main()
