"""`idol render AVATAR --camera CAM.json -o OUT.png [--pose smplx.json]`

CAM.json = {"width", "height", "K" (3x3), "world_to_camera" (4x4, OpenCV)} in the avatar's
world frame = the world of the fitted photo camera (smplx.json camera R, t). Default pose:
the pose fitted to the photo (smplx.json beside the avatar), else the canonical T-pose."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ..avatar.avatar import load_avatar
from ..avatar.deform import AvatarDeformer
from ..body import BodyModel, joints as J, load_body_named
from ..errors import IdolError
from ..argtypes import float_range
from ..io.atomic import check_output_file
from ..io.images import write_image
from ..io.safe_files import load_json
from ..limits import LimitError, check_image_size
from ..render import Camera, render


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".exr", ".tif", ".tiff", ".webp")


def load_camera_json(path: str | Path) -> Camera:
    p = Path(path)
    d = load_json(p, max_bytes=1 << 20, what="camera file")  # size, depth, finite numbers
    try:
        if not isinstance(d, dict):
            raise TypeError("expected a JSON object")
        w, h = d["width"], d["height"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (w, h)):
            raise TypeError("width and height must be numbers")
        w, h = check_image_size(w, h, "camera")  # the render caps, before anything is allocated
        cam = Camera(torch.as_tensor(np.asarray(d["K"], dtype=np.float64)),
                     torch.as_tensor(np.asarray(d["world_to_camera"], dtype=np.float64)), w, h)
        cam.check_finite()
    except LimitError as e:
        raise IdolError(f"{p.name}: {e}") from None
    except (ValueError, KeyError, TypeError, OverflowError) as e:
        raise IdolError(f"{p.name}: not a camera JSON with width, height, K (3x3), world_to_camera (4x4): {e}") from None
    return cam


def pose_from_fit_json(path: str | Path | None) -> tuple[torch.Tensor, torch.Tensor]:
    """[1, J, 3] full pose and [1, 3] translation from an IDOL per-image JSON (T-pose if None)."""
    if path is None:
        return torch.zeros(1, J.NUM_JOINTS, 3), torch.zeros(1, 3)
    from ..body.params import BodyParams
    from ..fit.api import load_fit_json

    p = BodyParams.from_idol_json(load_fit_json(path))
    return p.pose_tensor(), p.transl_tensor()


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("render", help="render an avatar with any camera (Gaussian splatting)")
    p.add_argument("avatar", help="avatar.npz")
    p.add_argument("--camera", required=True, help="camera JSON: width, height, K, world_to_camera (OpenCV)")
    p.add_argument("-o", "--output", required=True, help="output image (.png/.jpg/.exr)")
    p.add_argument("--pose", help="IDOL per-image JSON with the pose (default: smplx.json next to the avatar)")
    p.add_argument("--background", type=float_range(0.0, 1.0), nargs=3, default=(1.0, 1.0, 1.0), metavar=("R", "G", "B"),
                   help="background colour, each in [0, 1] (default white)")
    p.add_argument("--smplx-dir", help="SMPL-X folder (avatars made with --body smplx)")
    return p


def run(args: argparse.Namespace) -> int:
    check_output_file(args.output, "-o")  # before the work: a folder, a path under a file, read-only
    if Path(args.output).suffix.lower() not in IMAGE_SUFFIXES:
        raise IdolError(f"-o {args.output}: give an image file name ending in one of {', '.join(IMAGE_SUFFIXES)}")
    if args.pose is not None and not Path(args.pose).is_file():
        raise IdolError(f"--pose {args.pose}: {'is a folder, not a' if Path(args.pose).is_dir() else 'no such'} fit JSON file")
    avatar = load_avatar(args.avatar)
    cam = load_camera_json(args.camera)
    pose_file = args.pose or (Path(args.avatar).with_name("smplx.json") if Path(args.avatar).with_name("smplx.json").is_file() else None)
    pose, transl = pose_from_fit_json(pose_file)
    body = load_body_named(avatar.body_name, args.smplx_dir)
    with torch.no_grad():
        p = AvatarDeformer(avatar, BodyModel(body))(pose, transl=transl)
        out = render(p.frame(0), cam.to(dtype=torch.float32), background=tuple(args.background))
    write_image(args.output, out.image.clamp(0, 1).numpy(), alpha=out.alpha.numpy())
    print(f"{args.output}: {cam.width}x{cam.height}, pose from {pose_file or 'T-pose'}")
    return 0
