"""`idol motion VIDEO -o motion.json [--fps 30] [--start S --end E] [--person N]`: one person's
motion in a video (static camera assumed) as IDOL per-frame JSON, read by `idol animate
--motion` and the add-on's Retarget panel."""
from __future__ import annotations

import argparse
import sys

from ..argtypes import float_range, int_range
from ..limits import MAX_FPS, MIN_FPS


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("motion", help="motion of a person in a video -> IDOL per-frame JSON (offline, CPU)",
                              description="Follow one person through a video (static camera), fit the body shape once "
                                          "and the pose of every frame, smooth it and write IDOL's per-frame motion JSON.")
    p.add_argument("video", help="video file (any container / codec FFmpeg reads: mp4, mov, mkv, webm, avi...)")
    p.add_argument("-o", "--output", required=True, help="output motion JSON")
    p.add_argument("--fps", type=float_range(MIN_FPS, MAX_FPS), help="output frame rate (default: the video's)")
    p.add_argument("--start", type=float_range(0.0, None), default=0.0, help="start time (s)")
    p.add_argument("--end", type=float_range(0.0, None, lo_open=True), help="end time (s, default: the end)")
    p.add_argument("--person", type=int_range(0, 9), default=0, help="who to follow: 0 = the largest person at the start")
    p.add_argument("--body", choices=("free", "smplx"), default="free", help="body model (default: the free body)")
    p.add_argument("--smplx-dir", help="folder with SMPLX_NEUTRAL.npz (for --body smplx)")
    p.add_argument("--focal-mm", type=float_range(8.0, 1200.0),
                   help="the camera's full-frame-equivalent focal length (default: estimated)")
    p.add_argument("--no-foot-cleanup", action="store_true", help="keep the feet as fitted (no contact pinning)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def run(args: argparse.Namespace) -> int:
    from ..body import load_body
    from ..errors import IdolError
    from ..fit.api import entry_fit_threads
    from ..io.atomic import check_output_file
    from ..progress import tqdm_progress
    from .decode import VideoError
    from .motion import VideoMotionOptions, extract_motion, save_motion_json

    if args.end is not None and args.end <= args.start:
        raise VideoError(f"--end {args.end:g} must be after --start {args.start:g}")
    check_output_file(args.output, "-o")
    try:
        body = load_body(args.body, args.smplx_dir)
    except IdolError:
        raise
    except (ValueError, OSError) as e:
        raise IdolError(str(e)) from None
    opt = VideoMotionOptions(fps=args.fps, start=args.start, end=args.end, person=args.person, focal_mm=args.focal_mm,
                             foot_cleanup=not args.no_foot_cleanup, threads=entry_fit_threads(args))
    with tqdm_progress("motion") as progress:
        m = extract_motion(args.video, body, opt, progress)
    save_motion_json(m, args.output)
    if not args.quiet:
        filled = m.status.count("filled")
        print(f"motion {m.source}: {m.num_frames} frames at {m.fps:g} fps, {filled} filled, focal "
              f"{m.camera['focal'][0]:.0f} px, {m.report['seconds_per_frame']:.2f} s/frame -> {args.output}")
    for w in m.report.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr)
    return 0
