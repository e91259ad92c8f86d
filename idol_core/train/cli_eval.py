"""`idol eval --data DIR --model baseline --model untrained --model tiny -o DIR [--refine-steps N]`:
the paper's protocol (front view in, the other views scored) on the test split; writes
metrics.json and grid.png, prints a table."""
from __future__ import annotations

import argparse

from ..argtypes import SEED, dataset_source, int_range, torch_device, view_list
from ..errors import IdolError
from ..limits import MAX_GAUSSIANS, MAX_REFINE_STEPS


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("eval", help="score models on a dataset's test split (MSE, PSNR, SSIM, LPIPS)")
    p.add_argument("--data", required=True, type=dataset_source, help="dataset folder or synthetic:N[:WxH]")
    p.add_argument("--model", action="append", default=None,
                   help="baseline | untrained | tiny | paper | checkpoint path; repeat (default: baseline untrained tiny)")
    p.add_argument("-o", "--output", required=True, help="output folder (metrics.json, grid.png)")
    p.add_argument("--split", default="test", choices=["train", "val", "test", "all"])
    p.add_argument("--views", default=None, type=view_list, help="'all' (all but the front) or comma-separated view numbers")
    p.add_argument("--refine-steps", type=int_range(0, MAX_REFINE_STEPS), default=0, help="also score <model>+refine (test-time optimisation)")
    p.add_argument("--refine-models", help="comma-separated models to refine (default: the trained networks)")
    p.add_argument("--num-gaussians", type=int_range(16, MAX_GAUSSIANS), default=50_000)
    p.add_argument("--max-subjects", type=int_range(0, None), default=0, help="0: all")
    p.add_argument("--no-lpips", action="store_true", help="skip LPIPS (no converted weights needed)")
    p.add_argument("--grid-subjects", type=int_range(0, 64), default=3)
    p.add_argument("--body", default="free", choices=["free", "smplx"])
    p.add_argument("--smplx-dir")
    p.add_argument("--device", type=torch_device, default="cpu")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--fit", default="known", choices=["known", "estimated"],
                   help="the dataset's body and cameras, or the photo fit of the input view (as on a real photo)")
    p.add_argument("--align", default="rays", choices=["rays", "depth"],
                   help="with --fit estimated: one scale along the input camera's rays (default), or the "
                        "fitted body moved to the true pelvis depth unscaled (stops 23-26)")
    p.add_argument("--lens", default="estimated", choices=["estimated", "known"],
                   help="with --fit estimated: the fit searches the focal (default), or is given the input "
                        "camera's (as a photo's EXIF gives it)")
    return p


def run(args: argparse.Namespace) -> int:
    from ..body import load_body
    from .datasets import open_dataset
    from .evaluate import evaluate, summary_table

    from ..argtypes import check_device

    check_device(args.device)
    views = args.views   # None: all but the front
    body = load_body(args.body, args.smplx_dir)
    records = open_dataset(args.data, args.split, args.max_subjects, args.body, cache_views=False)
    if not records:
        raise IdolError(f"no subjects in the {args.split} split of {args.data}")
    models = args.model or ["baseline", "untrained", "tiny"]
    refine = args.refine_models.split(",") if args.refine_models else None
    metrics = evaluate(records, models, args.output, body, views=views, refine_steps=args.refine_steps,
                       refine_models=refine, num_gaussians=args.num_gaussians, seed=args.seed,
                       with_lpips=not args.no_lpips, grid_subjects=args.grid_subjects, device=args.device,
                       fit_source=args.fit, fit_align=args.align, fit_lens=args.lens)
    print(summary_table(metrics))
    print(f"wrote {args.output}/metrics.json and grid.png")
    return 0
