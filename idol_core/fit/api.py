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

import contextlib
import json
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from ..body import joints as J
from ..body.model import BodyModelData
from ..body.params import BodyParams, body_vertices, posed_body
from ..errors import FitFileError, ImageError
from ..io.atomic import write_text_atomic
from ..io.images import LoadedImage, as_rgb, read_image
from . import render
from .camera import choose_focal, mm_from_focal, vertical_fov_deg
from .clothing import ClothingConfig, clothed_vertices, fit_clothing
from .detect import Detection, detect_upright
from .gravity import body_up, gravity_rotation, rotate_world, tilt_angles_deg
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
    params: BodyParams  # full pose, betas, transl, expression [10], clothing layer (None: not fitted)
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
    focal_source: str = "estimated"  # camera.FocalChoice.source: given, user, exif:<tag> or estimated
    world: np.ndarray | None = None  # [33, 3] the detection's metric landmarks (fit/multi.py refits with them)
    focal_profile: dict | None = None  # the focal search (smplify.SmplifyOutput.focal_profile)

    @property
    def clothing(self) -> np.ndarray | None:
        """[V] clothing / hair offsets (m) along the posed body's vertex normals (params.clothing)."""
        return self.params.clothing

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
        return self.params.pose_tensor()


def model_keypoints(body: BodyModelData, verts: np.ndarray, joints: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """[33, 3] world positions of the mediapipe pose landmarks on a posed body (body.params.posed_body:
    vertices [V, 3], joints [J, 3], joint rotations [J, 3, 3]); joint targets with their offsets
    carried by their bones, as the fit sees them."""
    vl = vertex_landmarks(body)
    pts = []
    for n in MP_POSE_NAMES:
        t = POSE_TARGETS[n]
        if t.kind == "vertex":
            pts.append(verts[vl[t.name]])
        else:
            j = J.JOINT_INDEX[t.name]
            pts.append(joints[j] + rotations[j] @ np.asarray(t.offset))
    return np.array(pts)


def _to_image(image) -> tuple[np.ndarray, np.ndarray | None, str, dict[str, float]]:
    """(rgb, alpha, name, EXIF camera tags) of a path, LoadedImage or array."""
    if isinstance(image, (str, Path)):
        image = read_image(image)
    if isinstance(image, LoadedImage):
        exif = dict(image.meta.get("exif_camera", {}))
        if "PixelXDimension" not in exif and "stored_size" in image.meta:  # the focal-plane resolution refers
            exif["PixelXDimension"], exif["PixelYDimension"] = image.meta["stored_size"]  # to the file's pixels
        return image.rgb, image.alpha, Path(image.path).name or "image", exif
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 4:
        return as_rgb(a[..., :3]), as_rgb(a[..., 3:])[..., 0], "image", {}
    if a.ndim not in (2, 3):
        raise ImageError(f"expected an image path or an [H, W, 3] array, got shape {a.shape}")
    return as_rgb(a), None, "image", {}


# torch intra-op threads for the fit's optimisation steps (its tensors are tiny: more threads only
# add overhead, and on a busy CPU much contention: 2 threads took 4x the time of 1 at load 9 on 2
# cores). What the entry points (idol fit / reconstruct / demo, the add-on) pass as `threads`.
FIT_THREADS = 1


def entry_fit_threads(args) -> int | None:
    """What an entry point passes as fit_image's threads: FIT_THREADS, unless `--threads N`
    (args.threads) chose the whole process's."""
    return None if getattr(args, "threads", 0) else FIT_THREADS


@contextlib.contextmanager
def torch_threads(n: int | None):
    """torch's intra-op threads = n inside the block, restored after (n None: untouched). torch has
    no per-thread setting, so this is process-wide while it lasts: only on the caller's request."""
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def fit_image(image, body: BodyModelData, config: FitConfig | None = None, *, focal_px: float | None = None,
              detection: Detection | None = None, make_crop: bool = True, evaluate: bool = True,
              fit_body: FitBody | None = None, clothing: bool | ClothingConfig = True,
              gravity: bool = True, threads: int | None = None) -> FitResult:
    """Fit the body to one photo (path, LoadedImage or [H, W, 3] array in [0, 1]).
    focal_px fixes the focal length (pixels); otherwise config.focal_mm, then the photo's EXIF,
    else the fit estimates it (camera.choose_focal; FitResult.focal_source says which).
    detection skips the detector (e.g. synthetic inputs).
    clothing: also fit the clothing / hair layer (clothing.py) on the frozen body (False: skip).
    gravity: turn the world so that the body stands near upright and the camera takes the
    pitch / roll (gravity.py; the image is unchanged); False keeps the level fitting camera.
    threads: torch's threads for the optimisation steps (body and clothing layer), set for their
    duration and restored; process-wide while they run (e.g. FIT_THREADS). None (default): the
    fit never touches torch's thread settings."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    rgb, alpha, name, exif = _to_image(image)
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
    focal = choose_focal(w, h, exif, focal_px, cfg.focal_mm)
    with torch_threads(threads):
        out = fit_smplify(fb, obs, cfg, focal.focal_px)
    timings["fit"] = out.timings["total"]
    params = BodyParams(full_pose=out.full_pose, betas=out.betas, transl=out.trans, expression=np.zeros(NUM_EXPR))
    cam_r = CAM_R.copy()
    if gravity:
        _, joints = body_vertices(body, params)
        r_g = gravity_rotation(body_up(joints, det.upper_body_only), det.upper_body_only)
        params, cam_r = rotate_world(body, params, r_g), CAM_R @ r_g.T
    camera = {"R": cam_r, "t": np.zeros(3), "focal": np.array([out.focal, out.focal]),
              "princpt": np.array(out.princpt)}
    res = FitResult(params=params, camera=camera, body_model={"name": body.name, "num_betas": int(len(out.betas))},
                    image_size=(w, h), mask=det.mask, keypoints=det.keypoints, hands=det.hands, crop=None,
                    upper_body_only=det.upper_body_only, warnings=list(det.warnings), timings=timings,
                    focal_source=focal.source, world=det.world, focal_profile=out.focal_profile)
    if isinstance(image, LoadedImage) and image.meta.get("downscaled_from"):
        res.warnings.insert(0, "photo downscaled from {}x{} to {}x{} for the fit (image_size)".format(
            *image.meta["downscaled_from"], w, h))
    if clothing is not False:
        t = time.perf_counter()
        verts, _ = body_vertices(body, params)
        with torch_threads(threads):
            offsets, _ = fit_clothing(body, verts, res.intrinsics, res.camera["R"], res.camera["t"], det.mask,
                                      clothing if isinstance(clothing, ClothingConfig) else None)
        res.params = replace(params, clothing=offsets)
        timings["clothing"] = time.perf_counter() - t
    if make_crop:
        t = time.perf_counter()
        res.crop = frame_person(rgb, det.mask)
        timings["crop"] = time.perf_counter() - t
    if evaluate:
        t = time.perf_counter()
        res.metrics = evaluate_fit(res, body)
        timings["evaluate"] = time.perf_counter() - t
        add_plausibility_warning(res)
    timings["total"] = time.perf_counter() - t0
    return res


def add_plausibility_warning(res: FitResult) -> None:
    """The "implausible fit" warning (first) when the evaluated fit covers the mask poorly."""
    iou = res.metrics.get("mask_iou_clothed", res.metrics.get("mask_iou"))
    if iou is not None and not iou >= MIN_PLAUSIBLE_IOU:
        res.warnings.insert(0, f"implausible fit: the fitted body covers the person mask poorly (IoU {iou:.2f} < "
                               f"{MIN_PLAUSIBLE_IOU}); use a photo of one whole person, upright")


def evaluate_fit(res: FitResult, body: BodyModelData) -> dict[str, float]:
    """Keypoint reprojection error (px, confidence > 0.5, visible targets) and the IoU of the
    rendered fitted body against the mask (inside the photo); with a clothing layer also the IoU
    of body + clothing and the layer's mean / max offset (mm)."""
    verts, joints, rotations = posed_body(body, res.params)
    k = res.intrinsics
    w, h = res.image_size

    def silhouette(v):
        cam = v @ res.camera["R"].T + res.camera["t"]
        return render.rasterize_silhouette(render.project(cam, k), body.faces, w, h, cam[:, 2])

    sil = silhouette(verts)
    kp3 = model_keypoints(body, verts, joints, rotations) @ res.camera["R"].T + res.camera["t"]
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


def preview_image(res: FitResult, body: BodyModelData, photo: np.ndarray, max_side: int = 720,
                  side_view: bool = False) -> np.ndarray:
    """The fitted body shaded over the photo, detected (red) and fitted (green) keypoints, the
    mask (yellow) and, with a clothing layer, the clothed silhouette (cyan). side_view: also
    the body and the photo's camera seen from the side (side_view_image), to the right."""
    verts, joints, rotations = posed_body(body, res.params)
    cam = verts @ res.camera["R"].T + res.camera["t"]
    kp3 = model_keypoints(body, verts, joints, rotations) @ res.camera["R"].T + res.camera["t"]
    fitted = render.project(kp3, res.intrinsics)[res.keypoints[:, 2] > 0.5]
    outline = None
    if res.clothing is not None:
        outline = clothed_vertices(verts, body.faces, res.clothing) @ res.camera["R"].T + res.camera["t"]
    front = render.render_overlay(photo, cam, body.faces, res.intrinsics, res.keypoints, fitted, max_side=max_side,
                                  mask=res.mask, outline_cam=outline)
    if not side_view:
        return front
    return np.concatenate([front, side_view_image(res, body, front.shape[0])], axis=1)


def side_view_image(res: FitResult, body: BodyModelData, height: int) -> np.ndarray:
    """[height, ~0.8 height, 3]: the fitted body seen from its right (a camera on the world +x
    axis), with the photo's camera (white frustum at the origin) and the line of sight to the
    pelvis, labelled with the depth and the field of view: lean and depth at a glance."""
    import cv2

    verts, joints = body_vertices(body, res.params)
    to_cam = res.camera["R"].T @ -np.asarray(res.camera["t"])  # the photo camera's centre, world
    look = res.camera["R"].T @ np.array([0.0, 0.0, 1.0])  # its viewing direction, world
    pelvis = joints[0]
    lo = np.minimum(verts.min(0), to_cam)
    hi = np.maximum(verts.max(0), to_cam)
    centre = 0.5 * (lo + hi)
    span = float(max(hi[1] - lo[1], hi[2] - lo[2], 1.0)) * 1.15
    width = int(round(0.8 * height))
    r_side = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])  # looks along world -x
    dist = 20.0 * span  # far away: nearly orthographic
    c_side = centre + np.array([dist, 0.0, 0.0])
    f = min(width, height) * dist / span
    k = render.intrinsics(f, (width / 2.0, height / 2.0))
    to_side = lambda p: (np.asarray(p) - c_side) @ r_side.T  # noqa: E731
    canvas = np.full((height, width, 3), 0.18, np.float32)
    img = render.render_overlay(canvas, to_side(verts), body.faces, k, max_side=max(height, width), opacity=1.0)
    px = lambda p: tuple(int(round(v)) for v in render.project(to_side(np.asarray(p)[None]), k)[0])  # noqa: E731
    w_img, h_img = res.image_size
    half_v = 0.5 * h_img / res.intrinsics[1, 1]
    depth = float(np.dot(pelvis - to_cam, look))
    lw = max(1, height // 300)
    for sign in (-1.0, 1.0):  # the vertical field of view, out to the person's depth
        up = res.camera["R"].T @ np.array([0.0, sign * half_v, 1.0]) * depth
        cv2.line(img, px(to_cam), px(to_cam + up), (0.75, 0.75, 0.75), lw, cv2.LINE_AA)
    cv2.line(img, px(to_cam), px(pelvis), (1.0, 0.85, 0.1), lw, cv2.LINE_AA)
    cv2.circle(img, px(to_cam), 3 * lw + 2, (1.0, 1.0, 1.0), -1, cv2.LINE_AA)
    fov = vertical_fov_deg(res.intrinsics[1, 1], h_img)
    scale = height / 900.0
    for i, text in enumerate((f"side view: depth {depth:.2f} m", f"vertical FOV {fov:.0f} deg ({res.focal_source})")):
        cv2.putText(img, text, (int(8 * scale), int((28 + 30 * i) * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.7 * scale,
                    (1.0, 1.0, 1.0), max(1, lw), cv2.LINE_AA)
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def _camera_json(r: np.ndarray, t: np.ndarray, k: np.ndarray) -> dict:
    return {"R": np.asarray(r).tolist(), "t": np.asarray(t).tolist(), "focal": [float(k[0, 0]), float(k[1, 1])],
            "princpt": [float(k[0, 2]), float(k[1, 2])]}


def fit_to_json(res: FitResult) -> dict:
    d = {"format": FORMAT, "version": VERSION}
    d.update({k: np.asarray(v, np.float64).tolist() for k, v in res.params.to_idol_json().items()})
    d["camera"] = _camera_json(res.camera["R"], res.camera["t"], res.intrinsics)
    w, h = res.image_size
    pitch, roll = tilt_angles_deg(np.asarray(res.camera["R"]))
    d["camera_info"] = {"focal_source": res.focal_source,
                        "mm_35mm_equivalent": round(mm_from_focal(res.intrinsics[0, 0], w, h), 2),
                        "vertical_fov_deg": round(vertical_fov_deg(res.intrinsics[1, 1], h), 2),
                        "pitch_deg": round(pitch, 2), "roll_deg": round(roll, 2)}
    if res.focal_profile is not None:  # the focal search's final energy per candidate (smplify.py)
        d["camera_info"]["focal_search"] = {"mm": res.focal_profile["mm"],
                                            "energy": [round(e, 5) for e in res.focal_profile["energy"]]}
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
    """The validated JSON as a dict with numpy arrays for the parameters and the camera
    (BodyParams.from_idol_json(d): its body parameters)."""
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
