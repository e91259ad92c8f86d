"""Training subjects seen through their estimated photo fits (`data.fit = "estimated"`).

On a real photo the avatar lives on the photo fit, with its errors in shape, pose, lean and focal;
the dataset's known body never reaches the product. Training on the known body teaches the
network a registration it will never get (issue 21: its lead over the baseline vanishes with
estimated fits). Here each training subject is re-expressed in its own fit's world, exactly as
`eval --fit estimated` scores it:

  input view --fit_image (detection, focal search, clothing layer)--> EstimatedFit  (cached JSON)
  record' = the same views; betas / pose / transl / clothing layer from the fit;
            the input camera = the fit's own camera; every other view = the dataset's camera
            placed relative to it, the rig scaled along the input camera's rays to the
            fitted pelvis depth (cameras_in_fit_world)

so the colour prior, the Gaussians and the supervising renders all come from the fit, and the
loss against the real views carries what the fit gets wrong.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from ..body.model import BodyModelData
from ..body.params import BodyParams, body_vertices
from ..errors import IdolError
from ..io.atomic import write_text_atomic
from ..io.safe_files import load_json
from ..render import Camera
from .records import SubjectRecord, params_from_record

FIT_SOURCES = ("known", "estimated")
FIT_FORMAT = "idol-estimated-fit"
MAX_FIT_BYTES = 8 << 20  # one cached fit (the clothing layer is one float per body vertex)


@dataclasses.dataclass(frozen=True)
class EstimatedFit:
    """What a photo fit (fit.api.FitResult) leaves for training: the body and the camera
    (a body.params.BodyFit for cameras_in_fit_world and the colour prior)."""

    params: BodyParams  # full pose, betas, transl, expression, clothing layer (or None)
    intrinsics: np.ndarray  # [3, 3] photo pixels
    world_to_camera: np.ndarray  # [4, 4]

    @staticmethod
    def of(fit) -> "EstimatedFit":
        """From a FitResult (or anything with params / intrinsics / world_to_camera)."""
        return EstimatedFit(fit.params, np.asarray(fit.intrinsics, np.float64), np.asarray(fit.world_to_camera, np.float64))

    def to_json(self) -> dict:
        p = self.params
        return {"format": FIT_FORMAT, "version": 1, "full_pose": p.full_pose.tolist(), "betas": p.betas.tolist(),
                "transl": p.transl.tolist(), "expression": p.expression.tolist(),
                "clothing": None if p.clothing is None else np.round(p.clothing, 6).tolist(),
                "K": self.intrinsics.tolist(), "world_to_camera": self.world_to_camera.tolist()}

    @staticmethod
    def from_json(d: dict, body: BodyModelData, what: str) -> "EstimatedFit":
        try:
            if d.get("format") != FIT_FORMAT:
                raise ValueError(f"format is {d.get('format')!r}, not {FIT_FORMAT!r}")
            cl = d.get("clothing")
            params = BodyParams(full_pose=d["full_pose"], betas=d["betas"], transl=d["transl"],
                                expression=d["expression"], clothing=cl)
            if cl is not None and len(params.clothing) != body.num_vertices:
                raise ValueError(f"clothing has {len(params.clothing)} values for a {body.num_vertices}-vertex body")
            k, m = np.asarray(d["K"], np.float64), np.asarray(d["world_to_camera"], np.float64)
            if k.shape != (3, 3) or m.shape != (4, 4) or not (np.isfinite(k).all() and np.isfinite(m).all()):
                raise ValueError("K must be a finite 3x3 and world_to_camera a finite 4x4")
        except (AttributeError, KeyError, TypeError, ValueError) as e:
            raise IdolError(f"{what}: not a cached estimated fit ({e}); delete it to refit") from None
        return EstimatedFit(params, k, m)


def estimated_fit(photo: np.ndarray, body: BodyModelData, focal_px: float | None = None):
    """The photo fit (fit/api.fit_image: detection, focal search, clothing layer) of a subject's
    input view [H, W, 3], as on a real photo: the avatar then lives with the fit's errors.
    focal_px: the lens given (a photo with EXIF) instead of searched. -> FitResult."""
    from ..fit.api import FIT_THREADS, fit_image

    return fit_image(np.ascontiguousarray(photo, np.float32), body, focal_px=focal_px, threads=FIT_THREADS)


FIT_ALIGNS = ("rays", "depth")  # cameras_in_fit_world's placements
FIT_LENSES = ("estimated", "known")  # the estimated fit's focal: searched, or the input camera's given


def cameras_in_fit_world(rec: SubjectRecord, views: Sequence[int], fit, body: BodyModelData,
                         align: str = "rays") -> list[Camera]:
    """The subject's cameras `views` seen from an estimated fit's world: each view's pose relative
    to the input camera, put on the fit's own camera. One photo cannot tell a person's size from
    their depth (a body 10 % too big fits the photo 10 % farther), so one scale is aligned:
    - "rays" (the issue's protocol on real captures): the rig is scaled along the input camera's
      rays by s = the fitted pelvis depth over the true one. The input view stays exactly as
      fitted; a focal error (the fit's depth follows its focal) shows as a body of the wrong size
      in the other views.
    - "depth" (stops 23-26): the fitted body is moved along the input camera's ray through its
      pelvis to the true depth, unscaled. The other views see the fitted size at the true place,
      whatever the focal; the body no longer fits the input view when its size is off.
    The fit's errors in turn, lean, pose and proportions stay in the renders either way."""
    if align not in FIT_ALIGNS:
        raise ValueError(f"align must be one of {FIT_ALIGNS}, got {align!r}")
    front = rec.cameras[rec.front_view]
    wf = front.world_to_camera.double().numpy()
    we = np.asarray(fit.world_to_camera, np.float64)
    _, j_true = body_vertices(body, params_from_record(rec))
    _, j_fit = body_vertices(body, fit.params)
    pelvis = we[:3, :3] @ j_fit[0] + we[:3, 3]  # in the input camera
    true_depth = (wf[:3, :3] @ j_true[0] + wf[:3, 3])[2]
    if align == "rays":  # the rig scaled about the input camera
        scale, shift = pelvis[2] / true_depth, np.zeros(3)
    else:  # the body moved along the input camera's ray through its pelvis
        scale, shift = 1.0, (true_depth / pelvis[2] - 1.0) * pelvis
    out = []
    for v in views:
        cam = rec.cameras[v]
        wv = cam.world_to_camera.double().numpy()
        rel = wv[:3, :3] @ wf[:3, :3].T  # input camera -> view camera
        m = np.eye(4)
        m[:3, :3] = rel @ we[:3, :3]
        m[:3, 3] = rel @ (we[:3, 3] + shift) + scale * (wv[:3, 3] - rel @ wf[:3, 3])
        out.append(Camera(K=cam.K, world_to_camera=torch.as_tensor(m), width=cam.width, height=cam.height,
                          near=cam.near * scale, far=cam.far * scale))
    return out


def fit_camera(rec: SubjectRecord, fit) -> Camera:
    """The fit's own camera of the input view (the photo's pixels)."""
    front = rec.cameras[rec.front_view]
    return Camera(K=torch.as_tensor(np.asarray(fit.intrinsics, np.float64)),
                  world_to_camera=torch.as_tensor(np.asarray(fit.world_to_camera, np.float64)),
                  width=front.width, height=front.height, near=front.near, far=front.far)


def with_estimated_fit(rec: SubjectRecord, fit, body: BodyModelData) -> SubjectRecord:
    """`rec` re-expressed in its fit's world: the fit's body (and clothing layer), the input view
    seen by the fit's camera, the other views by cameras_in_fit_world. Same views, same name."""
    others = [v for v in range(rec.num_views) if v != rec.front_view]
    cams = dict(zip(others, cameras_in_fit_world(rec, others, fit, body)))
    cams[rec.front_view] = fit_camera(rec, fit)
    p = fit.params
    return dataclasses.replace(rec, cameras=[cams[v] for v in range(rec.num_views)],
                               betas=np.asarray(p.betas, np.float32), full_pose=np.asarray(p.full_pose, np.float32),
                               transl=np.asarray(p.transl, np.float32),
                               clothing=None if p.clothing is None else np.asarray(p.clothing, np.float32))


def estimate_fits(records: Sequence[SubjectRecord], body: BodyModelData, cache_dir: str | Path,
                  log: Callable[[str], None] = print) -> dict[str, Optional[EstimatedFit]]:
    """name -> the photo fit of each record's input view (None: the fit failed, e.g. no person
    found), read from cache_dir/NAME.json or computed (estimated_fit) and written there
    atomically, so that a killed run keeps what it had fitted."""
    from tqdm import tqdm

    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    out: dict[str, Optional[EstimatedFit]] = {}
    todo = []
    for rec in records:
        path = cache / f"{rec.name}.json"
        if not path.is_file():
            todo.append(rec)
            continue
        d = load_json(path, max_bytes=MAX_FIT_BYTES, what="cached estimated fit")
        out[rec.name] = None if isinstance(d, dict) and "error" in d else EstimatedFit.from_json(d, body, str(path))
    if todo:
        log(f"fitting {len(todo)} input views (cached in {cache})")
    for rec in tqdm(todo, desc="estimated fits", unit="subject", disable=not todo):
        try:
            fit = EstimatedFit.of(estimated_fit(rec.view(rec.front_view), body))
            text = json.dumps(fit.to_json())
        except IdolError as e:  # no person, several people...: the subject is left out, once
            fit, text = None, json.dumps({"error": str(e)})
            log(f"{rec.name}: no estimated fit ({e}); left out")
        write_text_atomic(cache / f"{rec.name}.json", text)
        out[rec.name] = fit
    return out


def estimated_records(records: Sequence[SubjectRecord], body: BodyModelData, cache_dir: str | Path,
                      log: Callable[[str], None] = print) -> list[SubjectRecord]:
    """The records that have an estimated fit, each re-expressed in its fit's world."""
    fits = estimate_fits(records, body, cache_dir, log)
    return [with_estimated_fit(r, fits[r.name], body) for r in records if fits[r.name] is not None]
