"""Dataset rendering benchmark (not a test): seconds per view for the Workbench and Cycles
renderers of `runner dataset`, on synthetic subjects, in this process (the bpy module).

    .venv/bin/python benchmarks/dataset_bench.py [--renderers workbench,cycles] [--subjects 2]
        [--views 24] [--resolution 320x448] [--samples 8] [--supersample 0]

Per renderer: one warm-up subject (shader compilation, BVH, texture caches), then --subjects
timed subjects; "render" is the animation render of all ring views (Blender writing the RGBA
PNGs), "view" adds reading them back and compositing on white (what the runner spends per
view); subject build (recipe, LBS, UV painting) is reported separately. The load average is
printed: the machine is shared, so compare numbers taken together. Last line: JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def bench(renderer: str, subjects: int, views: int, res: tuple[int, int], samples: int, ss: int) -> dict:
    import torch

    from idol_blender.dataset.generate import _read_rgba
    from idol_blender.dataset.scene import RenderScene
    from idol_core.body import BodyModel, load_body
    from idol_core.data import huge100k as H
    from idol_core.data import synthetic as S
    from idol_core.data.cameras import huge100k_ring

    ss = ss or (2 if renderer == "workbench" else 1)
    body = load_body("free")
    model = BodyModel(body, dtype=torch.float64)
    scene = RenderScene(huge100k_ring(res[0] * ss, res[1] * ss, views), renderer, samples=samples,
                        workbench_aa="OFF" if ss > 1 else "FXAA")
    tmp = Path(tempfile.mkdtemp(prefix="idol-dataset-bench-"))
    build, render, view = [], [], []
    try:
        for k in range(subjects + 1):
            t0 = time.perf_counter()
            rec = S.sample_recipe(0, k, body, S.RecipeConfig(apose_fraction=1.0))
            mesh = S.build_subject(rec, body, model)
            scene.set_mesh(mesh.vertices, mesh.faces, mesh.uv, mesh.faces_uv)
            scene.set_texture(mesh.texture)
            scene.set_lighting(rec.lighting)
            t1 = time.perf_counter()
            paths = scene.render_all(tmp / f"s{k}")
            t2 = time.perf_counter()
            for p in paths:
                H.composite_on_white(_read_rgba(p), ss)
            t3 = time.perf_counter()
            if k == 0:
                print(f"{renderer}: warm-up subject {t3 - t0:.1f} s", flush=True)
                continue
            build.append(t1 - t0)
            render.append((t2 - t1) / views)
            view.append((t3 - t1) / views)
            print(f"{renderer}: subject {k}: build {t1 - t0:.2f} s, render {render[-1]:.3f} s/view, "
                  f"with read + composite {view[-1]:.3f} s/view, load {os.getloadavg()[0]:.1f}", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"renderer": renderer, "resolution": list(res), "supersample": ss, "samples": samples if renderer == "cycles" else None,
            "views": views, "subjects": subjects, "render_s_per_view": statistics.median(render),
            "view_s_per_view": statistics.median(view), "build_s_per_subject": statistics.median(build)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--renderers", default="workbench,cycles")
    ap.add_argument("--subjects", type=int, default=2)
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--resolution", default="320x448")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--supersample", type=int, default=0)
    args = ap.parse_args()
    from idol_core.data.cameras import parse_resolution

    res = parse_resolution(args.resolution)
    print(f"cpu cores {os.cpu_count()}, load average {os.getloadavg()}", flush=True)
    out = [bench(r, args.subjects, args.views, res, args.samples, args.supersample) for r in args.renderers.split(",")]
    for o in out:
        print(f"{o['renderer']:>9}: {o['view_s_per_view']:.3f} s/view ({o['render_s_per_view']:.3f} render) at "
              f"{res[0]}x{res[1]}, supersample {o['supersample']}, build {o['build_s_per_subject']:.2f} s/subject")
    print(f"load average after: {os.getloadavg()}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
