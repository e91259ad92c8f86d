"""What the durable writes (idol_core/io/atomic.py: fsync of every file and folder around the
rename / the folder swap) cost on `idol reconstruct`: the time inside os.fsync, against the
whole reconstruct and its "writing files" stage, in the same run.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/fsync_bench.py [--photo P] [--out DIR] [--runs 2]

os.fsync is wrapped (counted and timed, then called): the figure is exactly what the fsyncs
took. The first run also writes over nothing, the next ones over the previous result (the
folder swap).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PHOTO = ROOT / "examples" / "photos" / "skimage_astronaut.png"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photo", default=str(PHOTO))
    ap.add_argument("--out", default="", help="output folder (default: a temporary one)")
    ap.add_argument("--runs", type=int, default=2)
    a = ap.parse_args(argv)
    from idol_core.pipeline.reconstruct import ReconstructOptions, reconstruct

    calls: list[float] = []
    real_fsync = os.fsync

    def timed_fsync(fd):
        t = time.perf_counter()
        real_fsync(fd)
        calls.append(time.perf_counter() - t)

    os.fsync = timed_fsync
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(a.out or Path(tmp) / "avatar")
        for run in range(a.runs):
            calls.clear()
            stages: dict[str, float] = {}
            last = ["", time.perf_counter()]

            def progress(stage: str, frac: float) -> None:
                now = time.perf_counter()
                if last[0]:
                    stages[last[0]] = now - last[1]
                last[:] = [stage, now]

            t = time.perf_counter()
            reconstruct(a.photo, out, ReconstructOptions(), progress=progress)
            wall = time.perf_counter() - t
            writing = stages.get("writing files", float("nan"))
            f = sum(calls)
            print(f"run {run + 1} ({'over the previous result' if run else 'new folder'}): reconstruct {wall:.2f} s, "
                  f"writing files {writing * 1e3:.0f} ms, fsync {len(calls)} calls {f * 1e3:.1f} ms "
                  f"= {100 * f / wall:.2f} % of reconstruct, {100 * f / writing:.1f} % of writing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
