"""`fit_images`: one person in several photos (front + back, or any few views) -> one body
(issue 16; docs/FIT.md "Extra photos").

Each photo is fitted on its own first (fit_image, without the clothing layer); the people of the
photos are compared (`check_same_person`: height and limb proportions of the fitted shapes);
then all fits are refined together (smplify.fit_smplify_joint): ONE shape (betas), a pose,
translation and camera per photo, with the relative orientation free (each photo's global
orientation starts at its own fit's). Then ONE clothing layer is fitted to all the photos'
masks (clothing.fit_clothing_views). The front photo stays the reference: the avatar's pose and
camera come from its fit. Each extra fit is in its own world frame (its own camera).

Errors are one line (IdolError): an unreadable photo (ImageError), nobody in a photo
(DetectionError), people that do not match (PhotoMismatchError), each naming the photo.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..body import joints as J
from ..body.model import BodyModelData
from ..body.params import BodyParams, body_vertices
from ..errors import IdolError
from ..io.images import LoadedImage, read_image
from ..limits import MAX_EXTRA_PHOTOS, LimitError
from .api import FitResult, add_plausibility_warning, evaluate_fit, fit_image, torch_threads
from .clothing import ClothingConfig, fit_clothing_views
from .gravity import rotate_world
from .smplify import CAM_R, FitBody, FitConfig, Observation, fit_smplify_joint

# The people of two photos are "not the same" when their fitted (single-photo) shapes differ by
# more than this: the stature ratio, or any limb's length as a fraction of the stature. Measured on
# 6 synthetic subjects (benchmarks/extra_photos_bench.py data, true statures 1.50-1.86 m): the front
# and back fits of one person differ by stature ratios 1.001-1.018 and proportion ratios up to
# 1.094; fits of DIFFERENT people by stature ratios up to only 1.028 (one photo cannot tell height:
# the fitted statures are all 1.75-1.79 m) and proportions up to 1.153 (median 1.078). So the check
# catches gross mismatches (a child and an adult, a failed fit), not two adults of similar build.
MAX_STATURE_RATIO = 1.15
MAX_PROPORTION_RATIO = 1.2
JOINT_ITERS = 40  # Adam steps of the joint refinement
_LIMBS = {"upper arm": ("left_shoulder", "left_elbow"), "forearm": ("left_elbow", "left_wrist"),
          "thigh": ("left_hip", "left_knee"), "shin": ("left_knee", "left_ankle"),
          "shoulder width": ("left_shoulder", "right_shoulder"), "torso": ("pelvis", "neck")}


class PhotoMismatchError(IdolError):
    """The photos do not show the same person (the fitted shapes disagree)."""


@dataclass
class PhotoFits:
    """The joint fit of a front photo and its extra photos."""

    front: FitResult  # the reference: the avatar's pose, camera and crop
    extras: list[FitResult]  # one per extra photo, in its own camera's world; betas and clothing = front's
    images: list[LoadedImage]  # front first, then the extras (what the fits saw: turned photos turned)
    names: list[str]  # file names, front first
    timings: list[dict[str, float]] = field(default_factory=list)  # per photo, front first: seconds per stage
    metrics: dict = field(default_factory=dict)  # the same-person check's ratios

    @property
    def fits(self) -> list[FitResult]:
        return [self.front, *self.extras]


def body_measures(body: BodyModelData, betas: np.ndarray) -> dict[str, float]:
    """Stature (m, top of the head to the soles, rest pose) and limb lengths (m) of a shape."""
    s = min(len(betas), body.shapedirs.shape[-1])
    v = np.asarray(body.v_template, np.float64) + np.asarray(body.shapedirs[..., :s], np.float64) @ np.asarray(betas)[:s]
    j = np.asarray(body.j_regressor, np.float64) @ v
    out = {"stature": float(np.ptp(v[:, 1]))}
    for name, (a, b) in _LIMBS.items():
        out[name] = float(np.linalg.norm(j[J.JOINT_INDEX[a]] - j[J.JOINT_INDEX[b]]))
    return out


def check_same_person(body: BodyModelData, betas: Sequence[np.ndarray], names: Sequence[str]) -> dict[str, float]:
    """Compare each photo's fitted shape with the first's: raises PhotoMismatchError (one line,
    naming the photo and the measure) beyond MAX_STATURE_RATIO / MAX_PROPORTION_RATIO. Returns
    the largest ratios seen (>= 1)."""
    ref = body_measures(body, betas[0])
    worst = {"stature_ratio": 1.0, "proportion_ratio": 1.0}
    for b, name in zip(betas[1:], names[1:]):
        m = body_measures(body, b)
        r = max(m["stature"], ref["stature"]) / max(min(m["stature"], ref["stature"]), 1e-9)
        worst["stature_ratio"] = max(worst["stature_ratio"], r)
        if r > MAX_STATURE_RATIO:
            raise PhotoMismatchError(
                f"{name} does not show the same person as {names[0]}: fitted heights {m['stature']:.2f} m and "
                f"{ref['stature']:.2f} m (ratio {r:.2f} > {MAX_STATURE_RATIO}); use photos of one person")
        for limb in _LIMBS:
            p, q = m[limb] / m["stature"], ref[limb] / ref["stature"]
            rp = max(p, q) / max(min(p, q), 1e-9)
            worst["proportion_ratio"] = max(worst["proportion_ratio"], rp)
            if rp > MAX_PROPORTION_RATIO:
                raise PhotoMismatchError(
                    f"{name} does not show the same person as {names[0]}: {limb} length ratio {rp:.2f} > "
                    f"{MAX_PROPORTION_RATIO} (as a fraction of the height); use photos of one person")
    return worst


def observation(res: FitResult) -> Observation:
    """What the body fit of `res` was fitted to."""
    return Observation(keypoints=res.keypoints, mask=res.mask, image_size=res.image_size, hands=res.hands,
                       world=res.world, upper_body_only=res.upper_body_only)


def _gravity(res: FitResult) -> np.ndarray:
    """[3, 3] r_g of fit_image's gravity step (camera R = CAM_R @ r_g.T)."""
    return np.asarray(res.camera["R"]).T @ CAM_R


def fit_images(front, extras: Sequence, body: BodyModelData, config: FitConfig | None = None, *,
               clothing: bool | ClothingConfig = True, joint_iters: int = JOINT_ITERS,
               progress: Callable[[str, float], None] | None = None, threads: int | None = None) -> PhotoFits:
    """The joint fit (module doc) of a front photo and extra photos (paths or LoadedImages).
    threads: torch's threads for the whole joint fit, as fit_image's (None: left alone)."""
    with torch_threads(threads):
        return _fit_images(front, extras, body, config, clothing=clothing, joint_iters=joint_iters, progress=progress)


def _fit_images(front, extras: Sequence, body: BodyModelData, config: FitConfig | None, *,
                clothing: bool | ClothingConfig, joint_iters: int,
                progress: Callable[[str, float], None] | None) -> PhotoFits:
    from ..io.images import WORK_MEGAPIXELS

    say = progress or (lambda stage, frac: None)
    if len(extras) > MAX_EXTRA_PHOTOS:
        raise LimitError(f"at most {MAX_EXTRA_PHOTOS} extra photos (MAX_EXTRA_PHOTOS), got {len(extras)}")
    cfg = config or FitConfig()
    fb = FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    images, names, fits, timings = [], [], [], []
    n = 1 + len(extras)
    for i, src in enumerate([front, *extras]):
        role = "front photo" if i == 0 else f"extra photo {i}"
        t = time.perf_counter()
        if isinstance(src, LoadedImage):
            img = src
        else:
            try:
                img = read_image(src, work_mp=WORK_MEGAPIXELS)
            except IdolError as e:
                raise type(e)(f"{role} ({Path(src).name}): {e}") from None
        name = Path(img.path).name or f"photo{i}"
        say(f"fitting the body to {name} ({i + 1}/{n})", i / (n + 1))
        read_s = time.perf_counter() - t
        try:
            res = fit_image(img, body, cfg, make_crop=i == 0, evaluate=False, fit_body=fb, clothing=False)
        except IdolError as e:
            raise type(e)(f"{role} ({name}): {e}") from None
        timings.append({"read": round(read_s, 3), "detect": round(res.timings["detect"], 3),
                        "fit": round(res.timings["fit"], 3)})
        images.append(img)
        names.append(name)
        fits.append(res)
    metrics = check_same_person(body, [f.params.betas for f in fits], names)
    say("fitting all photos together", n / (n + 1))
    t = time.perf_counter()
    if joint_iters > 0:
        r_gs = [_gravity(f) for f in fits]
        level = [rotate_world(body, f.params, r.T) for f, r in zip(fits, r_gs)]
        outs = fit_smplify_joint(fb, [observation(f) for f in fits],
                                 [(p.full_pose, p.betas, p.transl) for p in level],
                                 [float(f.camera["focal"][0]) for f in fits], cfg, joint_iters)
        for f, r, o in zip(fits, r_gs, outs):
            p = BodyParams(full_pose=o.full_pose, betas=o.betas, transl=o.trans, expression=f.params.expression)
            f.params = rotate_world(body, p, r)
        metrics["joint_losses"] = outs[0].losses
    joint_s = (time.perf_counter() - t) / n
    for tm in timings:
        tm["joint_fit"] = round(joint_s, 3)  # one optimisation for all: its share per photo
    if clothing is not False:
        t = time.perf_counter()
        views = []
        for f in fits:
            verts, _ = body_vertices(body, f.params)
            views.append((verts, f.intrinsics, f.camera["R"], f.camera["t"], f.mask))
        offsets, _ = fit_clothing_views(body, views, clothing if isinstance(clothing, ClothingConfig) else None)
        for f in fits:
            f.params = replace(f.params, clothing=offsets)
        for tm in timings:
            tm["clothing"] = round((time.perf_counter() - t) / n, 3)
    for f, tm in zip(fits, timings):
        t = time.perf_counter()
        f.metrics = evaluate_fit(f, body)
        add_plausibility_warning(f)
        tm["evaluate"] = round(time.perf_counter() - t, 3)
    return PhotoFits(front=fits[0], extras=fits[1:], images=images, names=names, timings=timings, metrics=metrics)
