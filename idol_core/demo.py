"""`idol demo` (`make demo`): the main job on the embedded defaults.

bundled photo -> `reconstruct` (free body, default model) -> avatar files in OUT/ ->
`animate` with the bundled CMU clip -> OUT/animation/ (splat-rendered frames + mp4).
OUT/scene.blend (rig + splats, the clip baked as an Action) is the add-on's job: `make demo`
runs the headless runner after this (`python -m idol_blender.runner build-scene`; the core
never calls the add-on)."""
from __future__ import annotations

import argparse
from pathlib import Path

from .pipeline.animate import animate
from .progress import tqdm_progress
from .pipeline.reconstruct import ReconstructOptions, reconstruct

ROOT = Path(__file__).resolve().parents[1]
DEMO_PHOTO = ROOT / "examples" / "photos" / "pose2sim_cam01_frame000.jpg"
DEMO_MOTION = ROOT / "examples" / "motion" / "cmu_01_01.bvh"


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="reconstruct the bundled photo and animate it (the main job)")
    p.add_argument("-o", "--output", default="out/demo")
    p.add_argument("--photo", default=str(DEMO_PHOTO))
    p.add_argument("--model", default="tiny", help="tiny (the shipped network) | baseline | paper | checkpoint")
    p.add_argument("--frames", type=int, default=48, help="animation frames to render")
    return p


def run(args: argparse.Namespace) -> int:
    from .fit.api import entry_fit_threads

    out = Path(args.output)
    with tqdm_progress("reconstruct") as progress:
        opts = ReconstructOptions(model=args.model, fit_threads=entry_fit_threads(args))
        result = reconstruct(args.photo, out, opts, progress)
    have_motion = DEMO_MOTION.is_file()
    motion = str(DEMO_MOTION) if have_motion else "turntable"
    with tqdm_progress("animate") as progress:
        info = animate(out / "avatar.npz", out / "animation", motion=motion, fps=12.0 if have_motion else None,
                       camera="front", max_frames=args.frames, progress=progress)
    print(f"avatar:    {result.files['avatar.npz']} ({result.avatar.num_gaussians} Gaussians, {result.timings['total']:.1f} s)")
    print(f"preview:   {result.files['preview.png']}")
    print(f"animation: {out / 'animation'} ({info['frames']} frames, motion: {info['motion']})")
    return 0
