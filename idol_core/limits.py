"""Caps on what an input or an argument may ask for, checked before anything is allocated.
Each error names the cap, so a user sees what to change (docs/LIMITS.md lists them all)."""
from __future__ import annotations

import math

from .errors import IdolError

# Rendering (idol render, animate, previews): both sides and the pixel count of one image.
MAX_RENDER_SIDE = 16384
MAX_RENDER_PIXELS = 64_000_000
# Gaussians of one avatar (reconstruct's --num-gaussians and any avatar file read).
MAX_GAUSSIANS = 2_000_000
# Extra photos of one person (reconstruct --extra, fit/multi.py): each costs ~3-5 s of fitting.
MAX_EXTRA_PHOTOS = 8
# Motion: frame rates (of files and of --fps), frames read from a file (5 min at 120 fps, 20 min
# at 30; retargeting costs ~12 kB a frame: 36000 frames ~ 0.75 GB peak), joints x frames of a
# skeleton file, frames produced (retargeted / rendered / baked) after resampling.
MAX_FPS = 1000.0
MIN_FPS = 0.1
MAX_SOURCE_FRAMES = 36_000
MAX_JOINT_FRAMES = 2_400_000
MAX_FRAMES = 20_000
# Skeleton files (BVH): joints and hierarchy depth.
MAX_JOINTS = 1000
MAX_JOINT_DEPTH = 128
# JSON files: nesting depth (a real camera / fit / motion file nests 4 or 5 deep).
MAX_JSON_DEPTH = 64
# Training / evaluation (idol train, finetune, eval and their config files): optimiser steps,
# the batch per process, torch threads, the learning rate, a synthetic data set's subjects and
# image side, test-time refinement steps.
MAX_TRAIN_STEPS = 10_000_000
MAX_BATCH_SIZE = 256
MAX_THREADS = 1024
MAX_LR = 1.0
MAX_SYNTHETIC_SUBJECTS = 100_000
MIN_DATA_SIDE, MAX_DATA_SIDE = 16, 4096
MAX_REFINE_STEPS = 100_000
# Compressed archives (.npz): inflated bytes may be at most this plus ZIP_MAX_RATIO x the
# file's own size (real avatars and motions inflate 1-3x; a zip bomb 1000x).
ZIP_BASE_BYTES = 64 << 20
ZIP_MAX_RATIO = 32
ZIP_MAX_MEMBERS = 256


class LimitError(IdolError, ValueError):
    """An input or argument over one of the caps above."""


def check_image_size(width, height, what: str = "image") -> tuple[int, int]:
    """(W, H) as ints within MAX_RENDER_SIDE / MAX_RENDER_PIXELS; LimitError otherwise."""
    try:
        w, h = int(width), int(height)
    except (TypeError, ValueError, OverflowError):
        raise LimitError(f"{what}: the size must be two whole numbers, got {width!r} x {height!r}") from None
    if w != width or h != height:
        raise LimitError(f"{what}: the size must be whole pixels, got {width!r} x {height!r}")
    if w < 1 or h < 1:
        raise LimitError(f"{what}: the size must be at least 1x1 pixels, got {w}x{h}")
    if w > MAX_RENDER_SIDE or h > MAX_RENDER_SIDE:
        raise LimitError(f"{what}: {w}x{h} is over the cap of {MAX_RENDER_SIDE} pixels per side")
    if w * h > MAX_RENDER_PIXELS:
        raise LimitError(f"{what}: {w}x{h} = {w * h / 1e6:.0f} MP is over the cap of {MAX_RENDER_PIXELS / 1e6:.0f} MP")
    return w, h


def check_fps(fps, what: str = "frame rate") -> float:
    f = float(fps)
    if not math.isfinite(f) or f < MIN_FPS or f > MAX_FPS:
        raise LimitError(f"{what} must be in [{MIN_FPS:g}, {MAX_FPS:g}] fps, got {fps!r}")
    return f


def check_frames(n, what: str = "frames", cap: int = MAX_FRAMES) -> int:
    """A frame count in [1, cap]."""
    if isinstance(n, float) and not math.isfinite(n):
        raise LimitError(f"{what}: frame count must be finite, got {n!r}")
    if n < 1:
        raise LimitError(f"{what}: no frames (count {n:g})")
    if n > cap:
        raise LimitError(f"{what}: {n:,.0f} frames is over the cap of {cap:,}")
    return int(n)

