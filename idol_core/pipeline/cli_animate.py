"""`idol animate AVATAR --motion FILE|turntable -o DIR [--fps F] [--camera orbit|front] [--ply]`"""
from __future__ import annotations

import argparse

from ..argtypes import float_range, int_range
from ..limits import MAX_FPS, MAX_FRAMES, MAX_RENDER_SIDE, MIN_FPS
from ..progress import tqdm_progress

from .animate import animate


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("animate", help="render an avatar moving (motion file or the built-in turntable)")
    p.add_argument("avatar", help="avatar.npz from `idol reconstruct`")
    p.add_argument("--motion", default="turntable", help="BVH / AMASS .npz / Motion-X .npy|.json / IDOL .json, or 'turntable'")
    p.add_argument("-o", "--output", required=True, help="output folder (frames, animation.mp4)")
    p.add_argument("--fps", type=float_range(MIN_FPS, MAX_FPS),
                   help=f"output frame rate, {MIN_FPS:g}..{MAX_FPS:g} (default: the motion's, resampled)")
    p.add_argument("--camera", default="front", choices=["orbit", "front"])
    p.add_argument("--ply", action="store_true", help="also write one posed .ply per frame")
    p.add_argument("--max-frames", type=int_range(1, MAX_FRAMES), help=f"stop after this many frames (1..{MAX_FRAMES})")
    p.add_argument("--size", type=int_range(16, MAX_RENDER_SIDE), nargs=2, default=(320, 448), metavar=("W", "H"),
                   help=f"frame size, 16..{MAX_RENDER_SIDE} pixels per side (and at most 64 MP)")
    p.add_argument("--smplx-dir", help="folder with the SMPL-X files (avatars made with --body smplx)")
    return p


def run(args: argparse.Namespace) -> int:
    with tqdm_progress("animate") as progress:
        info = animate(args.avatar, args.output, args.motion, args.fps, args.camera, args.ply, tuple(args.size),
                       args.max_frames, progress, args.smplx_dir)
    print(f"{info['frames']} frames at {info['fps']:g} fps -> {args.output}" + (f" ({info['mp4']})" if info["mp4"] else ""))
    return 0
