"""`idol fit IMAGE -o OUT.json [--body free|smplx --smplx-dir DIR] [--preview PNG] [--crop PNG]`.

The lead's idol_core/cli.py wires `add_parser` / `run`; `python -m idol_core.fit.cli_fit`
runs the same command standalone.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..argtypes import OneLineParser, add_threads_argument, apply_threads, float_range
from ..errors import IdolError, debug_enabled, one_line_warnings, report_exception


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("fit", help="estimate SMPL-X shape, pose and camera from one photo (offline, CPU)",
                              description="Estimate body shape, pose and camera from one photo; writes IDOL's "
                                          "per-image JSON and, on request, a preview and the 640x896 reference crop.")
    _arguments(p)
    p.set_defaults(func=run)
    return p


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("image", help="photo (any format OpenImageIO reads: jpg, png, exr, tif, webp...)")
    p.add_argument("-o", "--output", required=True, help="output JSON (IDOL per-image parameters + camera)")
    p.add_argument("--body", choices=("free", "smplx"), default="free", help="body model (default: the free body)")
    p.add_argument("--smplx-dir", help="folder with SMPLX_NEUTRAL.npz (for --body smplx)")
    p.add_argument("--gender", default="neutral", choices=("neutral", "male", "female"), help="SMPL-X file to use")
    p.add_argument("--preview", help="PNG: the fitted body over the photo")
    p.add_argument("--crop", help="PNG: IDOL's matted 640x896 reference image for the network")
    p.add_argument("--no-clothing", action="store_true",
                   help="skip the clothing / hair layer (per-vertex offsets fitted to the mask after the body)")
    p.add_argument("--focal-mm", type=float_range(8.0, 1200.0),
                   help="fix the full-frame-equivalent focal length (8..1200 mm); default: the photo's EXIF, else estimated")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _load_body(args):
    from ..body import load_body

    try:
        return load_body(args.body, args.smplx_dir, args.gender)
    except IdolError:
        raise
    except (ValueError, FileNotFoundError, OSError) as e:
        raise IdolError(str(e)) from None


def run(args: argparse.Namespace) -> int:
    """Run `idol fit`; returns the exit status (2 with `error: <msg>` on a user-facing problem,
    1 with one line for any other error)."""
    try:
        return _run(args)
    except IdolError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.exit_code
    except Exception as e:  # noqa: BLE001 - one line (the traceback with IDOL_DEBUG=1)
        return report_exception(e, debug_enabled(getattr(args, "debug", False)))


def _run(args: argparse.Namespace) -> int:
    from ..io.images import WORK_MEGAPIXELS, read_image, write_image
    from .api import entry_fit_threads, fit_image, preview_image, save_fit_json
    from .smplify import FitConfig

    from ..io.atomic import check_output_file

    for opt in ("output", "preview", "crop"):  # before the fit: a folder, a path under a file, read-only
        val = getattr(args, opt)
        if val:
            check_output_file(val, f"--{opt}" if opt != "output" else "-o")
    image = read_image(args.image, work_mp=WORK_MEGAPIXELS)
    body = _load_body(args)
    cfg = FitConfig(focal_mm=args.focal_mm)
    res = fit_image(image, body, cfg, make_crop=True, evaluate=True, clothing=not args.no_clothing,
                    threads=entry_fit_threads(args))
    save_fit_json(res, args.output)
    if args.crop:
        write_image(args.crop, res.crop.image)
    if args.preview:
        write_image(args.preview, preview_image(res, body, image.rgb, side_view=True))
    if not args.quiet:
        m = res.metrics
        print(f"fit {Path(args.image).name}: {body.name} body, focal {res.camera['focal'][0]:.0f} px ({res.focal_source}), "
              f"reprojection {m.get('reproj_px', float('nan')):.1f} px, mask IoU {m.get('mask_iou', float('nan')):.2f}"
              + (f" (with clothing {m['mask_iou_clothed']:.2f})" if "mask_iou_clothed" in m else "") + ", "
              f"{res.timings.get('total', 0.0):.1f} s -> {args.output}")
    from .api import attention_warnings

    for w in (res.warnings if not args.quiet else attention_warnings(res)):
        print(f"warning: {w}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="idol fit", description=__doc__.splitlines()[0])
    _arguments(parser)
    parser.add_argument("--debug", action="store_true", help="on an error, print the traceback too (or IDOL_DEBUG=1)")
    add_threads_argument(parser)
    args = parser.parse_args(argv)
    apply_threads(args.threads)
    with one_line_warnings():
        try:
            return run(args)
        except KeyboardInterrupt as e:
            return report_exception(e)


if __name__ == "__main__":
    sys.exit(main())
