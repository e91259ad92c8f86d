"""`animate`: an avatar + a motion (or the built-in turntable) -> rendered frames (PNG, and
an mp4 when PyAV is available) and optionally one posed .ply per frame."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
import numpy as np
import torch

from ..avatar.avatar import Avatar, load_avatar
from ..avatar.deform import AvatarDeformer
from ..avatar.preview import framing, orbit_camera
from ..body import BodyModel, joints as J, load_body_named
from ..errors import IdolError
from ..io.atomic import atomic_dir, check_output_dir
from ..io.images import write_image
from ..io.ply import write_ply
from ..progress import Progress
from ..limits import MAX_FRAMES, check_fps, check_frames, check_image_size
from ..render import render

# What an output folder may hold to be replaced by a new result (this command's files).
_OUTPUT_NAME = re.compile(r"frame_\d+\.(png|ply)|animation\.mp4")


def output_name(name: str) -> bool:
    return _OUTPUT_NAME.fullmatch(name) is not None


@dataclass
class MotionClip:
    """SMPL-X-style motion: full_pose [T, J, 3] axis-angle, transl [T, 3], fps."""

    full_pose: torch.Tensor
    transl: torch.Tensor
    fps: float
    name: str = "motion"


def a_pose(batch: int = 1) -> torch.Tensor:
    """[B, J, 3]: arms ~45 degrees down from the T-pose."""
    pose = torch.zeros(batch, J.NUM_JOINTS, 3)
    pose[:, J.JOINT_INDEX["left_shoulder"], 2] = -0.75
    pose[:, J.JOINT_INDEX["right_shoulder"], 2] = 0.75
    return pose


def turntable(frames: int = 48, fps: float = 24.0) -> MotionClip:
    """The avatar in an A-pose turning once around the vertical axis."""
    pose = a_pose(frames)
    angle = torch.arange(frames) / frames * 2 * math.pi
    pose[:, 0, 1] = angle  # global orient about +y
    return MotionClip(full_pose=pose, transl=torch.zeros(frames, 3), fps=fps, name="turntable")


def load_motion_clip(path: str | Path, fps: float | None, body, betas: np.ndarray | None = None) -> MotionClip:
    """Any supported motion file, retargeted onto the avatar's SMPL-X armature (its own shape)."""
    from ..motion import read_motion, retarget

    result = retarget(read_motion(path), body, fps=fps, betas=betas)
    return MotionClip(full_pose=torch.as_tensor(result.full_pose(), dtype=torch.float32),
                      transl=torch.as_tensor(result.params["transl"], dtype=torch.float32), fps=result.fps,
                      name=Path(path).stem)


def _encode_mp4(frames_dir: Path, out: Path, fps: float) -> bool:
    try:
        import av
    except ImportError:
        return False
    from ..io.images import read_image

    files = sorted(frames_dir.glob("frame_*.png"))
    first = read_image(files[0]).rgb
    h, w = first.shape[:2]
    with av.open(str(out), "w") as container:
        stream = container.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=max(1, round(fps)))
        stream.width, stream.height, stream.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
        for f in files:
            img = (read_image(f).rgb[: h - h % 2, : w - w % 2] * 255 + 0.5).astype(np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return True


def animate(avatar_path: str | Path, out_dir: str | Path, motion: str | None = None, fps: float | None = None,
            camera: str = "orbit", write_plys: bool = False, size: tuple[int, int] = (320, 448),
            max_frames: int | None = None, progress: Progress | None = None, smplx_dir: str | None = None) -> dict:
    say = progress or (lambda s, f: None)
    size = check_image_size(*size, what="--size")  # caps checked before anything is allocated
    if min(size) < 16:
        raise IdolError(f"--size must be at least 16x16 pixels, got {size[0]}x{size[1]}")
    if fps is not None:
        fps = check_fps(fps, "--fps")
    if max_frames is not None:
        max_frames = check_frames(max_frames, "--max-frames", cap=MAX_FRAMES)
    if camera not in ("orbit", "front"):
        raise IdolError(f"--camera must be orbit or front, got {camera!r}")
    check_output_dir(out_dir, output_name)
    avatar: Avatar = load_avatar(avatar_path)
    body = load_body_named(avatar.body_name, smplx_dir)
    clip = turntable(fps=fps or 24.0) if motion in (None, "turntable") else load_motion_clip(motion, fps, body, avatar.betas)
    if max_frames:
        clip = MotionClip(clip.full_pose[:max_frames], clip.transl[:max_frames], clip.fps, clip.name)
    check_frames(clip.full_pose.shape[0], clip.name)
    # disk: a PNG is at most ~3 bytes per pixel, a posed .ply ~60 bytes per Gaussian
    check_output_dir(out_dir, output_name, need_bytes=clip.full_pose.shape[0] * (
        size[0] * size[1] * 3 + (60 * avatar.num_gaussians if write_plys else 0)))
    deformer = AvatarDeformer(avatar, BodyModel(body))
    n = clip.full_pose.shape[0]
    # Frame the whole clip: the bounding box of the posed joints over all frames.
    with torch.no_grad():
        joints = torch.cat([deformer(clip.full_pose[i:i + 64], clip.transl[i:i + 64]).joints for i in range(0, n, 64)])
    center, height = framing(joints.numpy())
    out_dir = Path(out_dir)
    with atomic_dir(out_dir, output_name) as tmp:  # the old result or the new one, never a mix
        for i in range(n):
            say(f"frame {i + 1}/{n}", i / n)
            with torch.no_grad():
                p = deformer(clip.full_pose[i:i + 1], clip.transl[i:i + 1])
                az = 360.0 * i / n if (camera == "orbit" and clip.name != "turntable") else 0.0
                cam = orbit_camera(center, height, az, *size)
                write_image(tmp / f"frame_{i:05d}.png", render(p.frame(0), cam).image.clamp(0, 1).numpy())
            if write_plys:
                write_ply(tmp / f"frame_{i:05d}.ply", p.arrays(0, appearance=avatar))
        video = _encode_mp4(tmp, tmp / "animation.mp4", clip.fps)
    say("done", 1.0)
    return {"frames": n, "fps": clip.fps, "motion": clip.name, "mp4": str(out_dir / "animation.mp4") if video else None}
