"""`idol render AVATAR --camera CAM.json -o OUT.png [--pose smplx.json]`

CAM.json = {"width", "height", "K" (3x3), "world_to_camera" (4x4, OpenCV)} in the avatar's
world frame = the world of the fitted photo camera (smplx.json camera R, t). Default pose:
the pose fitted to the photo (smplx.json beside the avatar), else the canonical T-pose."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from ..avatar.avatar import load_avatar
from ..avatar.deform import AvatarDeformer
from ..body import BodyModel, joints as J, load_body_named
from ..errors import IdolError
from ..io.images import write_image
from ..render import Camera, GaussianSet, render


def load_camera_json(path: str | Path) -> Camera:
    p = Path(path)
    try:
        d = json.loads(p.read_text())
        cam = Camera(torch.as_tensor(np.asarray(d["K"], dtype=np.float64)),
                     torch.as_tensor(np.asarray(d["world_to_camera"], dtype=np.float64)), int(d["width"]), int(d["height"]))
        cam.check_finite()
    except FileNotFoundError:
        raise IdolError(f"camera file not found: {p}") from None
    except (ValueError, KeyError, TypeError) as e:
        raise IdolError(f"{p.name}: not a camera JSON with width, height, K (3x3), world_to_camera (4x4): {e}") from None
    if cam.width * cam.height > 64_000_000:
        raise IdolError(f"{p.name}: {cam.width}x{cam.height} is too large to render")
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
    p.add_argument("--background", type=float, nargs=3, default=(1.0, 1.0, 1.0))
    p.add_argument("--smplx-dir", help="SMPL-X folder (avatars made with --body smplx)")
    return p


def run(args: argparse.Namespace) -> int:
    avatar = load_avatar(args.avatar)
    cam = load_camera_json(args.camera)
    pose_file = args.pose or (Path(args.avatar).with_name("smplx.json") if Path(args.avatar).with_name("smplx.json").is_file() else None)
    pose, transl = pose_from_fit_json(pose_file)
    body = load_body_named(avatar.body_name, args.smplx_dir)
    with torch.no_grad():
        p = AvatarDeformer(avatar, BodyModel(body))(pose, transl=transl)
        g = GaussianSet(means=p.means[0], quats=p.quats[0], scales=p.scales, opacities=p.opacities, colors=p.colors)
        out = render(g, cam.to(dtype=torch.float32), background=tuple(args.background))
    write_image(args.output, out.image.clamp(0, 1).numpy(), alpha=out.alpha.numpy())
    print(f"{args.output}: {cam.width}x{cam.height}, pose from {pose_file or 'T-pose'}")
    return 0
