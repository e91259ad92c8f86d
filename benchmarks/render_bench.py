"""Renderer benchmark (not a test): fast CPU path vs the plain pair-list baseline.

    .venv/bin/python benchmarks/render_bench.py [--threads 2] [--reps 3] [--quick]

Scene: N Gaussians on a human-sized surface (union of ellipsoids: torso, head, arms, legs;
1.75 m tall), scales ~1 cm (0.4-1.2 cm, flattened along a random axis), opacity 0.5-1,
random colours; OpenCV camera 2.65 m in front, focal chosen so the body fills the frame.
Each (backend, N, size) runs in a fresh subprocess (no allocator state carried over).

Timing: median (and min) wall time of --reps runs after one warm-up; the ratio and the
JSON use medians. "fwd" = render() under
torch.no_grad(); "fwd+bwd" = render() with grad + backward from fixed random upstream
gradients of image, alpha and depth (= a weighted-sum loss without the loss's own torch
ops; gradients reach means, quats, scales, opacities, colors).
Peak memory: the subprocess resets its peak-RSS counter (writes 5 to /proc/self/clear_refs)
after building the scene, then reports VmHWM - VmRSS(before): the extra resident memory of
rendering (Linux). Elsewhere: ru_maxrss minus the RSS before (an upper bound).
Last output line: JSON for 50K Gaussians at 512^2, fwd+bwd.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PARTS = [  # (centre, semi-axes) in metres, SMPL-X frame (+y up), feet at y = -0.9
    ((0.0, 0.25, 0.0), (0.17, 0.30, 0.11)),  # torso
    ((0.0, 0.72, 0.0), (0.09, 0.12, 0.10)),  # head
    ((-0.30, 0.25, 0.0), (0.05, 0.28, 0.05)), ((0.30, 0.25, 0.0), (0.05, 0.28, 0.05)),  # arms
    ((-0.09, -0.45, 0.0), (0.07, 0.45, 0.07)), ((0.09, -0.45, 0.0), (0.07, 0.45, 0.07)),  # legs
]


def make_scene(n: int, size: int, seed: int = 0):
    import torch
    from idol_core.render import Camera, GaussianSet

    gen = torch.Generator().manual_seed(seed)
    axes = torch.tensor([p[1] for p in PARTS], dtype=torch.float64)
    centres = torch.tensor([p[0] for p in PARTS], dtype=torch.float64)
    a, b, c = axes.unbind(-1)  # Knud Thomsen's ellipsoid area approximation
    area = 4 * math.pi * (((a * b) ** 1.6 + (a * c) ** 1.6 + (b * c) ** 1.6) / 3) ** (1 / 1.6)
    part = torch.multinomial(area / area.sum(), n, replacement=True, generator=gen)
    d = torch.randn(n, 3, generator=gen, dtype=torch.float64)
    means = centres[part] + axes[part] * d / d.norm(dim=-1, keepdim=True)
    s = 0.004 + 0.008 * torch.rand(n, 1, generator=gen, dtype=torch.float64)
    scales = s * torch.tensor([1.0, 1.0, 0.3], dtype=torch.float64)
    g = GaussianSet(means.float(), torch.randn(n, 4, generator=gen), scales.float(),
                    (0.5 + 0.5 * torch.rand(n, generator=gen)), torch.rand(n, 3, generator=gen))
    f = size * 2.65 / 1.95  # 1.75 m body + margin fills the frame height
    cam = Camera.look_at((0.0, -0.05, 2.65), (0.0, -0.05, 0.0), size, size, fx=f)
    return g, cam


def _rss_kb(field: str) -> int:
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1])
    raise KeyError(field)


def run_one(backend: str, n: int, size: int, reps: int, threads: int) -> dict:
    """Measure one configuration in this process; returns a dict of results."""
    import resource

    import torch
    from idol_core.render import render

    torch.set_num_threads(threads)
    g, cam = make_scene(n, size)
    if backend == "fast":
        from idol_core.render import fast_kernel_available
        assert fast_kernel_available(), "C++ kernel unavailable: the fast path would fall back"
    params = [g.means, g.quats, g.scales, g.opacities, g.colors]
    w = torch.rand(size, size, 5, generator=torch.Generator().manual_seed(1))

    def fwd():
        with torch.no_grad():
            return render(g, cam, backend=backend)

    grads = (w[..., :3].contiguous(), w[..., 3].contiguous(), w[..., 4].contiguous())

    def fwd_bwd():
        for p in params:
            p.requires_grad_(True)
            p.grad = None
        o = render(g, cam, backend=backend)
        torch.autograd.backward([o.image, o.alpha, o.depth], list(grads))
        return o

    linux = os.path.exists("/proc/self/clear_refs")
    rss0 = _rss_kb("VmRSS") if linux else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if linux:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    res = {"backend": backend, "n": n, "size": size}
    for name, fn in (("fwd", fwd), ("fwd_bwd", fwd_bwd)):
        fn()  # warm-up (and kernel build on first use)
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        res[name] = statistics.median(times)
        res[name + "_min"] = min(times)
    peak = _rss_kb("VmHWM") if linux else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res["peak_mb"] = (peak - rss0) / 1024.0
    o = fwd()
    res["coverage"] = float((o.alpha > 0.5).float().mean())
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="only 50K at 512^2")
    ap.add_argument("--one", nargs=3, metavar=("BACKEND", "N", "SIZE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        be, n, size = args.one
        print(json.dumps(run_one(be, int(n), int(size), args.reps, args.threads)))
        return

    configs = [(10_000, 256), (10_000, 512), (50_000, 256), (50_000, 512)]
    if args.quick:
        configs = configs[-1:]
    print(f"render benchmark: {args.threads} threads, median of {args.reps} after 1 warm-up; "
          f"load average before: {os.getloadavg()[0]:.1f}; "
          "peak = extra RSS while rendering (VmHWM - VmRSS before, fresh process per row)")
    print(f"{'N':>6} {'size':>5} {'backend':>9} {'fwd s':>8} {'fwd+bwd s':>10} {'(min)':>8} "
          f"{'peak MB':>8} {'cover':>6} {'ratio fb':>9}")
    results = {}
    for n, size in configs:
        for be in ("fast", "baseline"):
            out = subprocess.run([sys.executable, __file__, "--one", be, str(n), str(size),
                                  "--reps", str(args.reps), "--threads", str(args.threads)],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                raise SystemExit(f"{be} {n} {size} failed:\n{out.stderr[-3000:]}")
            r = json.loads(out.stdout.strip().splitlines()[-1])
            results[(be, n, size)] = r
            ratio = ""
            if be == "baseline":
                ratio = f"{r['fwd_bwd'] / results[('fast', n, size)]['fwd_bwd']:.1f}x"
            print(f"{n:>6} {size:>5} {be:>9} {r['fwd']:>8.3f} {r['fwd_bwd']:>10.3f} "
                  f"{r['fwd_bwd_min']:>8.3f} {r['peak_mb']:>8.0f} {r['coverage']:>6.2f} "
                  f"{ratio:>9}", flush=True)
    for n, size in configs:
        f, b = results[("fast", n, size)], results[("baseline", n, size)]
        print(f"ratio baseline/fast at {n}@{size}^2: fwd {b['fwd'] / f['fwd']:.1f}x, "
              f"fwd+bwd {b['fwd_bwd'] / f['fwd_bwd']:.1f}x")
    f, b = results[("fast", 50_000, 512)], results[("baseline", 50_000, 512)]
    print(json.dumps({"fast_s": round(f["fwd_bwd"], 4), "baseline_s": round(b["fwd_bwd"], 4),
                      "ratio": round(b["fwd_bwd"] / f["fwd_bwd"], 2),
                      "peak_mb": round(f["peak_mb"], 1)}))


if __name__ == "__main__":
    main()
