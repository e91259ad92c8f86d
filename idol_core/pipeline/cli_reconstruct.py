"""`idol reconstruct IMAGE [--extra PHOTO ...] -o DIR [--model ...] [--body free|smplx --smplx-dir DIR] ...`"""
from __future__ import annotations

import argparse
import sys

from ..argtypes import SEED, int_range
from ..limits import MAX_EXTRA_PHOTOS, MAX_GAUSSIANS
from ..progress import tqdm_progress

from .reconstruct import ReconstructOptions, reconstruct


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("reconstruct", help="photo -> animatable Gaussian avatar (avatar.npz, .ply, preview)")
    p.add_argument("image", help="photo of one person (any format OpenImageIO reads)")
    p.add_argument("--extra", action="append", default=[], metavar="PHOTO",
                   help="another photo of the same person (the back, a side; repeatable, at most "
                        f"{MAX_EXTRA_PHOTOS}): fitted together with IMAGE, its colours where it sees the person "
                        "best; IMAGE stays the reference (pose and camera)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--model", default="tiny",
                   help="tiny (default: the shipped network) | baseline | paper | path to a checkpoint (.safetensors)")
    p.add_argument("--body", default="free", choices=["free", "smplx"], help="body model (default: the embedded free body)")
    p.add_argument("--smplx-dir", help="folder with SMPLX_NEUTRAL.npz (for --body smplx)")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--num-gaussians", type=int_range(1000, MAX_GAUSSIANS), default=ReconstructOptions.num_gaussians,
                   help=f"1000..{MAX_GAUSSIANS}")
    p.add_argument("--refine-steps", type=int_range(0, 100_000), default=0,
                   help="test-time optimisation steps against the photo (0..100000)")
    p.add_argument("--seed", type=SEED, default=0, help="0..2^32-1")
    p.add_argument("--no-clothing", action="store_true",
                   help="Gaussians on the fitted body only, without the fit's clothing / hair layer (docs/FIT.md)")
    p.add_argument("--no-completion", action="store_true",
                   help="keep the network's own colours where the photo does not see the person (no part-aware "
                        "completion of the unseen side, docs/MODEL.md); --model baseline never has it")
    return p


def run(args: argparse.Namespace) -> int:
    from ..fit.api import entry_fit_threads

    opts = ReconstructOptions(model=args.model, body=args.body, smplx_dir=args.smplx_dir, device=args.device,
                              num_gaussians=args.num_gaussians, refine_steps=args.refine_steps, seed=args.seed,
                              clothing=not args.no_clothing, completion=not args.no_completion,
                              fit_threads=entry_fit_threads(args))
    with tqdm_progress("reconstruct") as progress:
        result = reconstruct(args.image, args.output, opts, progress, extras=args.extra)
    for name, path in result.files.items():
        print(f"{name:>8}: {path}")
    print(f"{result.avatar.num_gaussians} Gaussians, {result.timings['total']:.1f} s")
    from ..fit.api import attention_warnings

    for w in attention_warnings(result.fit):  # an implausible result is not a silent success
        print(f"warning: {w}", file=sys.stderr)
    for name, f in zip(result.extra_names, result.extra_fits):
        for w in attention_warnings(f):
            print(f"warning: extra photo {name}: {w}", file=sys.stderr)
    return 0
