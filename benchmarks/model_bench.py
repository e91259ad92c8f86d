"""IDOL network benchmark: parameter counts of both presets, an abstract (meta-device) shape
check of `paper`, and for `tiny` on this CPU: forward seconds, forward+backward seconds, peak
RSS (measured in a fresh child process so other work does not count), and knn_scale on 200K points.

    .venv/bin/python benchmarks/model_bench.py [--threads 2] [--runs 10] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time


def _meta_report() -> dict:
    import torch
    from idol_core.model import IdolNet, get_preset, parameter_report
    out = {}
    for name in ("paper", "tiny"):
        cfg = get_preset(name)
        rep = parameter_report(cfg)
        with torch.device("meta"):
            net = IdolNet(cfg)
            h, w = cfg.encoder.image_size
            res = net(torch.empty(1, 3, h, w), torch.empty(200_800, 2))
        rep["code_shape"] = list(res.code.shape)
        rep["attributes_shape"] = list(res.attributes.offsets.shape)
        rep["image_tokens"] = cfg.encoder.grid[0] * cfg.encoder.grid[1]
        rep["uv_tokens"] = cfg.transformer.num_tokens
        out[name] = rep
    return out


def _tiny_child(threads: int, runs: int) -> dict:
    import torch
    from idol_core.model import IdolNet, tiny_config
    from idol_core.model.postprocess import knn_scale
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = tiny_config()
    net = IdolNet(cfg).eval()
    x = torch.rand(1, 3, *cfg.encoder.image_size)
    uv = torch.rand(200_800, 2)
    times, times_uv = [], []
    with torch.no_grad():
        net(x)  # warm-up
        for _ in range(runs):
            t = time.perf_counter(); net(x); times.append(time.perf_counter() - t)
            t = time.perf_counter(); net(x, uv); times_uv.append(time.perf_counter() - t)
    net.train()
    fb = []
    for _ in range(max(2, runs // 3)):
        t = time.perf_counter()
        out = net(x, uv)
        (out.attributes.colors.mean() + out.attributes.offsets.square().mean()).backward()
        fb.append(time.perf_counter() - t)
    pts = torch.rand(1, 200_800, 3)
    t = time.perf_counter(); knn_scale(pts, torch.zeros_like(pts)); knn_s = time.perf_counter() - t
    return {
        "threads": threads, "runs": runs,
        "forward_s_min": min(times), "forward_s_median": statistics.median(times),
        "forward_with_200k_uv_s_median": statistics.median(times_uv),
        "forward_backward_s_median": statistics.median(fb),
        "knn_scale_200k_cpu_s": knn_s,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,  # KiB on Linux
        "loadavg_1min": os.getloadavg()[0], "cpus": os.cpu_count(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--json", type=str, default=None)
    ap.add_argument("--tiny-child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.tiny_child:
        print(json.dumps(_tiny_child(a.threads, a.runs)))
        return 0
    report = {"presets": _meta_report()}
    child = subprocess.run([sys.executable, __file__, "--tiny-child", "--threads", str(a.threads), "--runs", str(a.runs)],
                           capture_output=True, text=True, check=True)
    report["tiny_cpu"] = json.loads(child.stdout.strip().splitlines()[-1])
    for name, rep in report["presets"].items():
        print(f"{name:6s} params total {rep['total']:>13,}  trainable {rep['trainable']:>13,}  "
              f"(encoder {rep['encoder']:,}, transformer {rep['transformer']:,}, decoder {rep['decoder']:,}, "
              f"heads {rep['heads']:,})  tokens {rep['image_tokens']}+{rep['uv_tokens']}  code {rep['code_shape']}")
    t = report["tiny_cpu"]
    print(f"tiny on CPU ({t['threads']} threads, load {t['loadavg_1min']:.1f} on {t['cpus']} cpus): forward "
          f"min {t['forward_s_min']:.3f} s / median {t['forward_s_median']:.3f} s; with 200,800 UV samples "
          f"{t['forward_with_200k_uv_s_median']:.3f} s; forward+backward {t['forward_backward_s_median']:.3f} s; "
          f"peak RSS {t['peak_rss_gb']:.2f} GB; knn_scale(200,800 pts) {t['knn_scale_200k_cpu_s']:.2f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
