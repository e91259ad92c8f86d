"""Training samples: one subject's 24 ring views + cameras + SMPL-X parameters
(`SubjectRecord`), the published view selection and the batch assembly.

Views per sample, as published (IDOL-FACTS "Training"): 5 = [front, front, one random view from
each of the three 8-view bins of the 24]; the first is the network input, the other four
supervise. Augmentation (stated): none by default; `color_jitter` j > 0 applies one random
per-channel gain g in [1 - j, 1 + j] as x' = 1 - (1 - x) g to the input AND its targets (the
white background stays white, the subject's colours change consistently).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch

from ..body.params import BodyParams
from ..render import Camera
from .forward import SubjectBatch

FRONT = 0


@dataclass
class SubjectRecord:
    name: str
    views: Union[np.ndarray, Callable[[int], np.ndarray]]  # [V, H, W, 3] uint8/float, or view index -> [H, W, 3]
    cameras: list[Camera]  # V cameras at the views' resolution
    betas: np.ndarray  # [S]
    full_pose: np.ndarray  # [J, 3] axis-angle (hand mean included)
    transl: np.ndarray  # [3]
    front_view: int = FRONT
    clothing: Optional[np.ndarray] = None  # [V] clothing-layer offsets along the vertex normals (estimated fits)

    @property
    def num_views(self) -> int:
        return len(self.cameras)

    def view(self, i: int) -> np.ndarray:
        """[H, W, 3] float32 in [0, 1]."""
        v = self.views(i) if callable(self.views) else self.views[i]
        v = np.asarray(v)
        return v.astype(np.float32) / 255.0 if v.dtype == np.uint8 else v.astype(np.float32)


def published_views(rng: np.random.Generator, num_views: int = 24, front: int = FRONT, bins: int = 3) -> list[int]:
    """[front, front, b0, b1, b2]: one random view from each of `bins` equal bins of the ring,
    the bins counted from the front view."""
    size = num_views // bins
    return [front, front] + [(front + k * size + int(rng.integers(size))) % num_views for k in range(bins)]


def downsample(img: np.ndarray, factor: int) -> np.ndarray:
    """Box filter [H, W, C] by an integer factor (H, W cropped to multiples)."""
    if factor == 1:
        return img
    h, w = img.shape[0] // factor * factor, img.shape[1] // factor * factor
    return img[:h, :w].reshape(h // factor, factor, w // factor, factor, -1).mean((1, 3))


def scale_camera(cam: Camera, factor: int) -> Camera:
    """The camera of an image box-downsampled by `factor` (pixel (0,0) covers [0,1]^2)."""
    if factor == 1:
        return cam
    k = cam.K.clone()
    k[:2] /= factor
    return Camera(k, cam.world_to_camera, cam.width // factor, cam.height // factor, cam.near, cam.far)


def jitter(imgs: np.ndarray, gain: np.ndarray) -> np.ndarray:
    return np.clip(1 - (1 - imgs) * gain, 0, 1)


def make_batch(records: Sequence[SubjectRecord], views: Sequence[Sequence[int]], render_factor: int = 1,
               input_factor: int = 1, color_jitter: float = 0.0, rng: Optional[np.random.Generator] = None) -> SubjectBatch:
    """records[b] with views[b] = [input, supervising...] -> SubjectBatch (targets / cameras at
    1 / render_factor of the stored resolution, the input at 1 / input_factor)."""
    imgs, tgts, cams = [], [], []
    for rec, vs in zip(records, views):
        gain = 1.0
        if color_jitter > 0:
            gain = (rng or np.random.default_rng()).uniform(1 - color_jitter, 1 + color_jitter, 3)
        imgs.append(jitter(downsample(rec.view(vs[0]), input_factor), gain))
        tgts.append(np.stack([jitter(downsample(rec.view(v), render_factor), gain) for v in vs[1:]]))
        cams.append([scale_camera(rec.cameras[v], render_factor) for v in vs[1:]])
    f32 = lambda a: torch.as_tensor(np.stack(a), dtype=torch.float32)  # noqa: E731
    return SubjectBatch(
        image=f32(imgs).permute(0, 3, 1, 2).contiguous(),
        betas=f32([r.betas for r in records]), full_pose=f32([r.full_pose for r in records]),
        transl=f32([r.transl for r in records]), targets=f32(tgts), cameras=cams,
        names=[r.name for r in records])


# ------------------------------------------------- a record as the pipeline's FitResult
@dataclass
class _Crop:
    image: np.ndarray  # [H, W, 3]
    alpha: np.ndarray  # [H, W]
    affine: np.ndarray  # [2, 3] identity: the dataset view is the crop


@dataclass
class KnownFit:
    """A body.params.BodyFit from a dataset's known values (what the photo fit's FitResult gives
    the avatar rules, avatar/photo.py and avatar/refine.py)."""

    params: BodyParams  # absolute hand poses, no clothing layer
    mask: np.ndarray  # [H, W] person mask of the input view
    K: np.ndarray  # [3, 3]
    w2c: np.ndarray  # [4, 4]
    crop: _Crop

    @property
    def intrinsics(self) -> np.ndarray:
        return self.K

    @property
    def world_to_camera(self) -> np.ndarray:
        return self.w2c


def params_from_record(rec: SubjectRecord) -> BodyParams:
    """full pose [J, 3] + betas + transl (+ clothing layer) -> BodyParams (expression zero)."""
    return BodyParams(full_pose=rec.full_pose, betas=rec.betas, transl=rec.transl, expression=np.zeros(10),
                      clothing=rec.clothing)


def person_mask(img: np.ndarray, tol: float = 0.03) -> np.ndarray:
    """[H, W] 0/1: pixels that are not the white background."""
    return (np.asarray(img).min(-1) < 1 - tol).astype(np.float32)


def known_fit(rec: SubjectRecord) -> KnownFit:
    front = rec.view(rec.front_view)
    cam = rec.cameras[rec.front_view]
    mask = person_mask(front)
    return KnownFit(params=params_from_record(rec), mask=mask, K=cam.K.double().numpy(),
                    w2c=cam.world_to_camera.double().numpy(),
                    crop=_Crop(front, mask, np.array([[1.0, 0, 0], [0, 1.0, 0]])))
