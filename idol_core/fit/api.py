"""`fit_image`: photo -> SMPL-X parameters + camera + IDOL's 640x896 reference crop, and the
IDOL per-image JSON (`save_fit_json` / `load_fit_json`, validated).

JSON (IDOL's keys plus ours): root_pose [3], body_pose [63], jaw_pose, leye_pose, reye_pose
[3], lhand_pose, rhand_pose [45] (absolute axis-angle: the hand mean is NOT added on top),
expr [10], trans [3], betas [S], camera {R [3x3], t [3], focal [fx, fy], princpt [cx, cy]}
(OpenCV, world-to-camera, SMPL-X world, photo pixels), crop_camera (the same camera for the
640x896 crop), body_model {name, num_betas}, image_size [W, H], upper_body_only, warnings,
metrics, and (optional, absent in older files) clothing {vertex_offsets [V] metres >= 0 along the
vertex normals, num_vertices, body_model, cap}: the clothing / hair layer (clothing.py).
"""
from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..body import joints as J
from ..body.model import BodyModel, BodyModelData, full_pose_from_groups
from ..errors import FitFileError, ImageError
from ..io.atomic import write_text_atomic
from ..io.images import LoadedImage, as_rgb, read_image
from . import render
from .clothing import ClothingConfig, clothed_vertices, fit_clothing
from .detect import Detection, detect_upright
from .framing import Framing, crop_intrinsics, frame_person
from .landmarks import MP_POSE_NAMES, POSE_TARGETS, vertex_landmarks
from .smplify import CAM_R, FitBody, FitConfig, Observation, fit_smplify

# A fit whose body (with its clothing layer) overlaps the person mask less than this (IoU) is
# reported as implausible (on stderr, in report.json and as a warning in Blender). Good fits of the
# bundled photos score 0.8-0.9; an upside-down or cut-off person 0.24-0.33 (issue 19).
MIN_PLAUSIBLE_IOU = 0.5
FORMAT = "idol-fit"
VERSION = 1
NUM_EXPR = 10
_POSE_SIZES = {k: J.POSE_GROUP[g].size for k, g in J.IDOL_JSON_POSE_KEYS.items()}


@dataclass
class FitResult:
    params: dict[str, np.ndarray]  # IDOL keys: root_pose [3], body_pose [63], ..., expr [10], trans [3], betas [S]
    camera: dict[str, np.ndarray]  # R [3, 3], t [3], focal [2], princpt [2] (photo pixels)
    body_model: dict  # {"name", "num_betas"}
    image_size: tuple[int, int]  # (W, H)
    mask: np.ndarray  # [H, W] person mask in [0, 1]
    keypoints: np.ndarray  # [33, 3] detected pose keypoints (x, y, conf), photo pixels
    hands: dict[str, np.ndarray | None]  # detected hand keypoints [21, 3] per side
    crop: Framing | None  # IDOL's 640x896 reference image + photo->crop affine
    upper_body_only: bool = False
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)  # reprojection px, mask IoU (body, body + clothing)
    clothing: np.ndarray | None = None  # [V] clothing / hair offsets (m) along the posed body's vertex normals

    @property
    def intrinsics(self) -> np.ndarray:
        """[3, 3] K for the photo."""
        return render.intrinsics(tuple(self.camera["focal"]), tuple(self.camera["princpt"]))

    @property
    def world_to_camera(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.camera["R"], self.camera["t"]
        return m

    def full_pose(self) -> torch.Tensor:
        """[1, J, 3] axis-angle full pose for BodyModel (add_hands_mean=False)."""
        return full_pose_from_params(self.params)


def full_pose_from_params(params: dict) -> torch.Tensor:
    groups = {g: torch.as_tensor(np.asarray(params[k], np.float32)) for k, g in J.IDOL_JSON_POSE_KEYS.items() if k in params}
    return full_pose_from_groups(1, torch.float32, **groups)


def body_vertices(body: BodyModelData | BodyModel, params: dict) -> tuple[np.ndarray, np.ndarray]:
    """Posed vertices [V, 3] and joints [J, 3] (world) for fit parameters."""
    model = body if isinstance(body, BodyModel) else BodyModel(body)
    with torch.no_grad():
        out = model(betas=torch.as_tensor(np.asarray(params["betas"], np.float32))[None],
                    full_pose=full_pose_from_params(params),
                    transl=torch.as_tensor(np.asarray(params["trans"], np.float32))[None])
    return out.vertices[0].numpy().astype(np.float64), out.joints[0].numpy().astype(np.float64)


def model_keypoints(body: BodyModelData, verts: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """[33, 3] world positions of the mediapipe pose landmarks on the posed body."""
    vl = vertex_landmarks(body)
    out = []
    for n in MP_POSE_NAMES:
        t = POSE_TARGETS[n]
        out.append(verts[vl[t.name]] if t.kind == "vertex" else joints[J.JOINT_INDEX[t.name]])
    return np.array(out)


def _to_image(image) -> tuple[np.ndarray, np.ndarray | None, str]:
    if isinstance(image, LoadedImage):
        return image.rgb, image.alpha, Path(image.path).name or "image"
    if isinstance(image, (str, Path)):
        im = read_image(image)
        return im.rgb, im.alpha, Path(image).name
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 4:
        return as_rgb(a[..., :3]), as_rgb(a[..., 3:])[..., 0], "image"
    if a.ndim not in (2, 3):
        raise ImageError(f"expected an image path or an [H, W, 3] array, got shape {a.shape}")
    return as_rgb(a), None, "image"


def fit_image(image, body: BodyModelData, config: FitConfig | None = None, *, focal_px: float | None = None,
              detection: Detection | None = None, make_crop: bool = True, evaluate: bool = True,
              fit_body: FitBody | None = None, clothing: bool | ClothingConfig = True) -> FitResult:
    """Fit the body to one photo (path, LoadedImage or [H, W, 3] array in [0, 1]).
    focal_px fixes the focal length (pixels); detection skips mediapipe (e.g. synthetic inputs).
    clothing: also fit the clothing / hair layer (clothing.py) on the frozen body (False: skip)."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    rgb, alpha, name = _to_image(image)
    h, w = rgb.shape[:2]
    timings["read"] = time.perf_counter() - t0
    t = time.perf_counter()
    if detection is None:  # an upside-down / sideways photo is turned (detect_upright); the caller's
        det, turns = detect_upright(rgb, alpha, name=name)  # LoadedImage is turned too, to match the fit
        if turns:
            rgb = np.ascontiguousarray(np.rot90(rgb, turns))
            alpha = None if alpha is None else np.ascontiguousarray(np.rot90(alpha, turns))
            h, w = rgb.shape[:2]
            if isinstance(image, LoadedImage):
                image.rgb, image.alpha = rgb, alpha
    else:
        det = detection
    timings["detect"] = time.perf_counter() - t
    cfg = config or FitConfig()
    obs = Observation(keypoints=det.keypoints, mask=det.mask, image_size=(w, h), hands=det.hands,
                      world=det.world, upper_body_only=det.upper_body_only)
    fb = fit_body if fit_body is not None and fit_body.data is body else FitBody(body, cfg.num_betas, cfg.sil_points, cfg.seed)
    out = fit_smplify(fb, obs, cfg, focal_px)
    timings["fit"] = out.timings["total"]
    pose = out.full_pose
    params: dict[str, np.ndarray] = {}
    for key, group in J.IDOL_JSON_POSE_KEYS.items():
        g = J.POSE_GROUP[group]
        params[key] = pose[list(g.joints)].reshape(-1).copy()
    params["expr"] = np.zeros(NUM_EXPR)
    params["trans"] = out.trans
    params["betas"] = out.betas
    camera = {"R": CAM_R.copy(), "t": np.zeros(3), "focal": np.array([out.focal, out.focal]),
              "princpt": np.array(out.princpt)}
    res = FitResult(params=params, camera=camera, body_model={"name": body.name, "num_betas": int(len(out.betas))},
                    image_size=(w, h), mask=det.mask, keypoints=det.keypoints, hands=det.hands, crop=None,
                    upper_body_only=det.upper_body_only, warnings=list(det.warnings), timings=timings)
    if isinstance(image, LoadedImage) and image.meta.get("downscaled_from"):
        res.warnings.insert(0, "photo downscaled from {}x{} to {}x{} for the fit (image_size)".format(
            *image.meta["downscaled_from"], w, h))
    if clothing is not False:
        t = time.perf_counter()
        verts, _ = body_vertices(body, params)
        res.clothing, _ = fit_clothing(body, verts, res.intrinsics, res.camera["R"], res.camera["t"], det.mask,
                                       clothing if isinstance(clothing, ClothingConfig) else None)
        timings["clothing"] = time.perf_counter() - t
    if make_crop:
        t = time.perf_counter()
        res.crop = frame_person(rgb, det.mask)
        timings["crop"] = time.perf_counter() - t
    if evaluate:
        t = time.perf_counter()
        res.metrics = evaluate_fit(res, body)
        timings["evaluate"] = time.perf_counter() - t
        iou = res.metrics.get("mask_iou_clothed", res.metrics.get("mask_iou"))
        if iou is not None and not iou >= MIN_PLAUSIBLE_IOU:
            res.warnings.insert(0, f"implausible fit: the fitted body covers the person mask poorly (IoU {iou:.2f} < "
                                   f"{MIN_PLAUSIBLE_IOU}); use a photo of one whole person, upright")
    timings["total"] = time.perf_counter() - t0
    return res


def evaluate_fit(res: FitResult, body: BodyModelData) -> dict[str, float]:
    """Keypoint reprojection error (px, confidence > 0.5, visible targets) and the IoU of the
    rendered fitted body against the mask (inside the photo); with a clothing layer also the IoU
    of body + clothing and the layer's mean / max offset (mm)."""
    verts, joints = body_vertices(body, res.params)
    k = res.intrinsics
    w, h = res.image_size

    def silhouette(v):
        cam = v @ res.camera["R"].T + res.camera["t"]
        return render.rasterize_silhouette(render.project(cam, k), body.faces, w, h, cam[:, 2])

    sil = silhouette(verts)
    kp3 = model_keypoints(body, verts, joints) @ res.camera["R"].T + res.camera["t"]
    uv = render.project(kp3, k)
    ok = res.keypoints[:, 2] > 0.5
    err = np.linalg.norm(uv - res.keypoints[:, :2], axis=1)
    return {"reproj_px": float(err[ok].mean()) if ok.any() else float("nan"),
            "reproj_px_median": float(np.median(err[ok])) if ok.any() else float("nan"),
            "mask_iou": render.iou(sil, res.mask > 0.5), **clothing_metrics(res, body, verts, silhouette)}


def clothing_metrics(res: FitResult, body: BodyModelData, verts: np.ndarray, silhouette) -> dict[str, float]:
    if res.clothing is None:
        return {}
    d = np.asarray(res.clothing)
    return {"mask_iou_clothed": render.iou(silhouette(clothed_vertices(verts, body.faces, d)), res.mask > 0.5),
            "clothing_mean_mm": float(1000 * d.mean()), "clothing_max_mm": float(1000 * d.max())}


def preview_image(res: FitResult, body: BodyModelData, photo: np.ndarray, max_side: int = 720) -> np.ndarray:
    """The fitted body shaded over the photo, detected (red) and fitted (green) keypoints, the
    mask (yellow) and, with a clothing layer, the clothed silhouette (cyan)."""
    verts, joints = body_vertices(body, res.params)
    cam = verts @ res.camera["R"].T + res.camera["t"]
    kp3 = model_keypoints(body, verts, joints) @ res.camera["R"].T + res.camera["t"]
    fitted = render.project(kp3, res.intrinsics)[res.keypoints[:, 2] > 0.5]
    outline = None
    if res.clothing is not None:
        outline = clothed_vertices(verts, body.faces, res.clothing) @ res.camera["R"].T + res.camera["t"]
    return render.render_overlay(photo, cam, body.faces, res.intrinsics, res.keypoints, fitted, max_side=max_side,
                                 mask=res.mask, outline_cam=outline)


def _camera_json(r: np.ndarray, t: np.ndarray, k: np.ndarray) -> dict:
    return {"R": np.asarray(r).tolist(), "t": np.asarray(t).tolist(), "focal": [float(k[0, 0]), float(k[1, 1])],
            "princpt": [float(k[0, 2]), float(k[1, 2])]}


def fit_to_json(res: FitResult) -> dict:
    d = {"format": FORMAT, "version": VERSION}
    d.update({k: np.asarray(v, np.float64).tolist() for k, v in res.params.items()})
    d["camera"] = _camera_json(res.camera["R"], res.camera["t"], res.intrinsics)
    if res.crop is not None:
        d["crop_camera"] = _camera_json(res.camera["R"], res.camera["t"], crop_intrinsics(res.intrinsics, res.crop.affine))
        d["crop"] = {"size": [640, 896], "affine": np.asarray(res.crop.affine).tolist()}
    if res.body_model.get("name", "").startswith("smplx"):
        d["betas_save"] = d["betas"]  # the key IDOL's demo JSONs use for SMPL-X betas
    d["body_model"] = dict(res.body_model)
    d["image_size"] = list(res.image_size)
    d["upper_body_only"] = bool(res.upper_body_only)
    d["warnings"] = list(res.warnings)
    d["metrics"] = {k: float(v) for k, v in res.metrics.items()}
    if res.clothing is not None:
        off = np.round(np.asarray(res.clothing, np.float64), 4)
        d["clothing"] = {"vertex_offsets": [float(x) for x in off], "num_vertices": int(off.size),
                         "body_model": res.body_model.get("name"), "cap": ClothingConfig.cap,
                         "direction": "outward along the vertex normals of the shaped body (fit: posed as in the photo)"}
    return d


def _dumps(d: dict) -> str:
    """Indented JSON with every list of numbers on one line."""
    text = json.dumps(d, indent=1)
    return re.sub(r"\[\s*([-+0-9.eE,\s]+?)\s*\]", lambda m: "[" + ", ".join(m.group(1).split()).replace(",,", ",") + "]", text)


def save_fit_json(res: FitResult | dict, path: str | Path) -> Path:
    d = fit_to_json(res) if isinstance(res, FitResult) else res
    validate_fit_json(d)
    write_text_atomic(path, _dumps(d) + "\n")
    return Path(path)


def validate_fit_json(d: dict, name: str = "fit") -> dict:
    """Check keys, sizes and the camera; raises FitFileError (one line)."""
    if not isinstance(d, dict):
        raise FitFileError(f"{name}: expected a JSON object")

    def vec(key, n=None, src=d):
        if key not in src:
            raise FitFileError(f"{name}: missing '{key}'")
        try:
            a = np.asarray(src[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise FitFileError(f"{name}: '{key}' is not numeric") from None
        if not np.isfinite(a).all():
            raise FitFileError(f"{name}: '{key}' has non-finite values")
        if n is not None and a.size != n:
            raise FitFileError(f"{name}: '{key}' has {a.size} values, expected {n}")
        return a

    for key, n in _POSE_SIZES.items():
        vec(key, n)
    vec("trans", 3)
    betas = vec("betas")
    vec("expr")
    cam = d.get("camera")
    if not isinstance(cam, dict):
        raise FitFileError(f"{name}: missing 'camera'")
    r = vec("R", 9, cam).reshape(3, 3)
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
        raise FitFileError(f"{name}: camera R is not a rotation")
    vec("t", 3, cam)
    f = vec("focal", None, cam)
    if f.size not in (1, 2) or (f <= 0).any():
        raise FitFileError(f"{name}: camera focal must be 1 or 2 positive numbers")
    vec("princpt", 2, cam)
    bm = d.get("body_model")
    if bm is not None and (not isinstance(bm, dict) or "name" not in bm):
        raise FitFileError(f"{name}: body_model must be an object with a name")
    if bm is not None and int(bm.get("num_betas", betas.size)) != betas.size:
        raise FitFileError(f"{name}: body_model.num_betas does not match betas")
    cl = d.get("clothing")
    if cl is not None:
        if not isinstance(cl, dict):
            raise FitFileError(f"{name}: clothing must be an object")
        off = vec("vertex_offsets", None, cl)
        if off.ndim != 1 or (off < 0).any() or (off > 1.0).any():
            raise FitFileError(f"{name}: clothing.vertex_offsets must be a list of offsets in [0, 1] m")
        if "num_vertices" in cl and int(cl["num_vertices"]) != off.size:
            raise FitFileError(f"{name}: clothing.num_vertices does not match vertex_offsets")
    return d


def load_fit_json(path: str | Path) -> dict:
    """The validated JSON as a dict with numpy arrays for the parameters and the camera."""
    from ..io.safe_files import SafeFileError, load_json

    p = Path(path)
    try:
        d = load_json(p, max_bytes=64 << 20, what="fit file")  # size, nesting depth, finite numbers
    except SafeFileError as e:
        raise FitFileError(str(e)) from None
    try:
        validate_fit_json(d, p.name)
    except (TypeError, ValueError, OverflowError) as e:
        if isinstance(e, FitFileError):
            raise
        raise FitFileError(f"{p.name}: malformed fit file ({e})") from None
    out = dict(d)
    for k in (*_POSE_SIZES, "trans", "betas", "expr"):
        out[k] = np.asarray(d[k], np.float64).reshape(-1)
    for ck in ("camera", "crop_camera"):
        if ck in d:
            c = d[ck]
            f = np.asarray(c["focal"], np.float64).reshape(-1)
            out[ck] = {"R": np.asarray(c["R"], np.float64).reshape(3, 3), "t": np.asarray(c["t"], np.float64),
                       "focal": np.repeat(f, 2) if f.size == 1 else f, "princpt": np.asarray(c["princpt"], np.float64)}
    if "clothing" in d:
        out["clothing"] = {**d["clothing"], "vertex_offsets": np.asarray(d["clothing"]["vertex_offsets"], np.float64)}
    return out


def attention_warnings(res: FitResult) -> list[str]:
    """The fit's warnings a user should see (implausible result, turned or downscaled photo)."""
    return [w for w in res.warnings if w.startswith(("implausible", "the photo was turned", "photo downscaled"))]
