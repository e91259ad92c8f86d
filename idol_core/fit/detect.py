"""Person mask and 2-D keypoints: mediapipe's pose (model_complexity=1, with segmentation) and
hand models, run in torch by idol_core.detect (the same bundled .tflite files and the same
results as mediapipe 0.10.21's legacy solutions; no mediapipe needed).

Several people: mediapipe pose returns one person per call, so we detect, blank that
person out and detect again (up to `max_people`), then keep the largest / most central one
and say so in `warnings`. Any image size: mediapipe sees a resized copy, everything is
mapped back to photo pixels. Keypoints outside the frame get confidence 0; without
visible knees/ankles the detection is flagged `upper_body_only`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..detect.hands import detect_hand
from ..detect.pose import detect_pose
from ..errors import DetectionError
from .landmarks import MP_HAND_NAMES, MP_POSE_INDEX

WORK_MAX_SIDE = 1024  # mediapipe sees at most this long side
WORK_MIN_SIDE = 384  # ... and at least this one (tiny images are upscaled)
MIN_OTHER_AREA = 0.15  # another person counts when their mask is >= this fraction of the largest
MAX_TILES = 16  # the small-people search looks at most this many tiles (an 8000x1 image asked for 1365)
MIN_SIDE = 16  # an image thinner than this (pixels) cannot show a person
UPRIGHT_MAX_DEG = 60.0  # a torso (hips -> shoulders) further than this from image-up is not upright


@dataclass
class Detection:
    keypoints: np.ndarray  # [33, 3] mediapipe pose landmarks: x, y (photo pixels), confidence
    world: np.ndarray  # [33, 3] mediapipe metric landmarks (m, camera-aligned: x right, y down, hip-centred)
    hands: dict[str, np.ndarray | None]  # "left"/"right" (the person's): [21, 3] x, y, conf, or None
    mask: np.ndarray  # [H, W] float32 soft person mask in [0, 1]
    image_size: tuple[int, int]  # (W, H)
    bbox: tuple[float, float, float, float]  # mask box (x0, y0, x1, y1) in pixels
    upper_body_only: bool = False
    truncated: bool = False  # the person touches the image border
    num_people: int = 1
    warnings: list[str] = field(default_factory=list)


def _resize(img: np.ndarray, scale: float) -> np.ndarray:
    import cv2

    if abs(scale - 1.0) < 1e-6:
        return img
    h, w = img.shape[:2]
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=interp)


def _run_pose(work_u8: np.ndarray):
    found = detect_pose(work_u8, min_detection=0.5)
    if found is None:
        return None
    h, w = work_u8.shape[:2]
    lm = np.stack([found.landmarks[:, 0] * w, found.landmarks[:, 1] * h, found.landmarks[:, 3]], 1)
    return lm, found.world, found.mask


def _clean_mask(mask: np.ndarray, kp: np.ndarray) -> tuple[np.ndarray, float]:
    """Keep the connected parts of mask > 0.5 that hold confident keypoints (or the largest part).
    Returns (cleaned soft mask, area of the largest dropped part / kept area)."""
    import cv2

    hard = (mask > 0.5).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(hard, connectivity=8)
    if n <= 2:
        return mask, 0.0
    h, w = mask.shape
    keep = set()
    for x, y, c in kp:
        xi, yi = int(x), int(y)
        if c > 0.5 and 0 <= xi < w and 0 <= yi < h and lab[yi, xi] > 0:
            keep.add(int(lab[yi, xi]))
    areas = stats[:, cv2.CC_STAT_AREA].astype(float)
    if not keep:
        keep = {int(np.argmax(areas[1:]) + 1)}
    kept_area = sum(areas[i] for i in keep)
    dropped = [areas[i] for i in range(1, n) if i not in keep]
    # Small bits next to the person (a hand, a foot split off by thin parts) are kept.
    near = cv2.dilate(np.isin(lab, list(keep)).astype(np.uint8), np.ones((15, 15), np.uint8))
    for i in range(1, n):
        if i not in keep and areas[i] < 0.05 * kept_area and near[lab == i].any():
            keep.add(i)
    soft = mask * cv2.dilate(np.isin(lab, list(keep)).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
    return soft, (max(dropped) / kept_area if dropped else 0.0)


def _hand_crop_box(kp: np.ndarray, side: str) -> tuple[np.ndarray, float] | None:
    """Centre and side of a square around one hand, from the pose's wrist/elbow/hand points."""
    i = {n: MP_POSE_INDEX[f"{side}_{n}"] for n in ("wrist", "elbow", "index", "pinky", "thumb", "shoulder")}
    wrist, elbow = kp[i["wrist"], :2], kp[i["elbow"], :2]
    if kp[i["wrist"], 2] < 0.4:
        return None
    hand_pts = kp[[i["index"], i["pinky"], i["thumb"]], :2]
    centre = 0.5 * wrist + 0.5 * hand_pts.mean(0)
    shoulders = kp[[MP_POSE_INDEX["left_shoulder"], MP_POSE_INDEX["right_shoulder"]], :2]
    size = max(1.3 * np.linalg.norm(wrist - elbow), 0.9 * np.linalg.norm(shoulders[0] - shoulders[1]),
               3.0 * np.abs(hand_pts - wrist).max(), 24.0)
    return centre, float(size)


def _detect_hand(photo_u8: np.ndarray, kp: np.ndarray, side: str) -> np.ndarray | None:
    """[21, 3] (x, y, conf) in photo pixels for the person's `side` hand, or None."""
    import cv2

    box = _hand_crop_box(kp, side)
    if box is None:
        return None
    centre, size = box
    res_px = 256
    k = res_px / size
    m = np.array([[k, 0, res_px / 2 - k * centre[0]], [0, k, res_px / 2 - k * centre[1]]])
    m_cv = m.copy()
    m_cv[:, 2] = m[:, :2] @ [0.5, 0.5] + m[:, 2] - 0.5
    crop = cv2.warpAffine(photo_u8, m_cv, (res_px, res_px), flags=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
    found = detect_hand(crop, min_detection=0.4)
    if found is None:
        return None
    pts = found.landmarks[:, :2] * res_px
    pts = (pts - m[:, 2]) / k  # back to photo pixels
    score = found.score
    wrist = kp[MP_POSE_INDEX[f"{side}_wrist"], :2]
    if np.linalg.norm(pts[0] - wrist) > 0.45 * size:
        return None  # found some other hand
    # mediapipe labels assume a mirrored (selfie) image: on a plain photo its "Left" is the right hand.
    if ("right" if found.label == "Left" else "left") != side:
        score *= 0.5
    out = np.concatenate([pts, np.full((len(MP_HAND_NAMES), 1), score)], axis=1)
    return out


def _tiles(w: int, h: int) -> list[tuple[int, int, int, int]]:
    """Overlapping square tiles (x0, y0, x1, y1) for the small-people search."""
    side = min(w, h) if max(w, h) > 1.3 * min(w, h) else int(0.65 * min(w, h))
    # bounded: on an extreme aspect ratio the tiles grow until at most MAX_TILES cover the image
    while (1 + int(np.ceil(max(w - side, 0) / (0.75 * side)))) * (1 + int(np.ceil(max(h - side, 0) / (0.75 * side)))) > MAX_TILES:
        side = int(np.ceil(side * 1.25)) + 1
    out = []
    nx = 1 + int(np.ceil(max(w - side, 0) / (0.75 * side)))
    ny = 1 + int(np.ceil(max(h - side, 0) / (0.75 * side)))
    for iy in range(ny):
        for ix in range(nx):
            x0 = 0 if nx == 1 else round(ix * (w - side) / (nx - 1))
            y0 = 0 if ny == 1 else round(iy * (h - side) / (ny - 1))
            out.append((x0, y0, x0 + side, y0 + side))
    return out


def _find_in(work: np.ndarray, box: tuple[int, int, int, int], people: list[dict], taken: np.ndarray) -> bool:
    """Run pose on work[box] with the people found so far blanked; append a new person
    (landmarks and mask in work pixels) to `people`. True if one was added."""
    import cv2

    wh, ww = work.shape[:2]
    x0, y0, x1, y1 = box
    tile = work[y0:y1, x0:x1].copy()
    tile[taken[y0:y1, x0:x1]] = 127
    found = _run_pose(tile)
    if found is None:
        return False
    lm, world, tmask = found
    lm[:, 0] += x0
    lm[:, 1] += y0
    mask = np.zeros((wh, ww), np.float32)
    mask[y0:y1, x0:x1] = tmask
    mask[taken] = 0.0
    core = lm[[MP_POSE_INDEX[n] for n in ("left_shoulder", "right_shoulder", "nose")]]
    if core[:, 2].mean() < 0.4 or (mask > 0.5).sum() < 2e-3 * wh * ww:
        return False
    cx, cy = int(np.clip(core[:, 0].mean(), 0, ww - 1)), int(np.clip(core[:, 1].mean(), 0, wh - 1))
    if taken[cy, cx]:
        return False  # the same person again
    mask, dropped = _clean_mask(mask, lm)
    hard = mask > 0.5
    area = float(hard.sum())
    ys, xs = np.nonzero(hard)
    mx, my = (xs.mean(), ys.mean()) if xs.size else (lm[:, 0].mean(), lm[:, 1].mean())
    off = np.hypot((mx - ww / 2) / ww, (my - wh / 2) / wh) / np.hypot(0.5, 0.5)
    people.append(dict(lm=lm, world=world, mask=mask, area=area, score=np.sqrt(area) * (1.0 - 0.5 * off), dropped=dropped))
    taken |= cv2.dilate((mask > 0.3).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    return True


def detect_person(rgb: np.ndarray, alpha: np.ndarray | None = None, max_people: int = 3,
                  hands: bool = True, search_tiles: bool = True, name: str = "image") -> Detection:
    """rgb [H, W, 3] float in [0, 1] (+ optional alpha [H, W] used as the mask) -> Detection.
    Raises DetectionError when nobody usable is found."""
    import cv2

    assert rgb.ndim == 3 and rgb.shape[2] == 3, "rgb must be [H, W, 3]"
    h, w = rgb.shape[:2]
    if min(h, w) < MIN_SIDE:
        raise DetectionError(f"no person found in {name}: a {w}x{h} image is too thin to show one")
    matted = alpha is not None and (alpha > 0.5).mean() > 1e-3
    if matted:  # a cut-out: mediapipe sees it on grey, whatever the hidden pixels hold
        rgb = rgb * alpha[..., None] + 0.5 * (1.0 - alpha[..., None])
    photo_u8 = (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
    long_side = max(h, w)
    scale = min(1.0, WORK_MAX_SIDE / long_side) if long_side > WORK_MAX_SIDE else max(1.0, WORK_MIN_SIDE / long_side)
    work = _resize(photo_u8, scale).copy()
    wh, ww = work.shape[:2]
    people: list[dict] = []
    taken = np.zeros((wh, ww), bool)  # pixels of people found so far (blanked for later passes)
    for _ in range(max_people):  # whole image: find, blank out, find again
        if not _find_in(work, (0, 0, ww, wh), people, taken):
            break
    if search_tiles and len(people) < max_people:  # small people are missed on the whole image
        for box in _tiles(ww, wh):
            if len(people) >= max_people:
                break
            _find_in(work, box, people, taken)
    if not people:
        raise DetectionError(f"no person found in {name}")
    biggest = max(q["area"] for q in people)
    people = [q for q in people if q["area"] >= MIN_OTHER_AREA * biggest]  # drop tiny false finds
    best = max(range(len(people)), key=lambda i: people[i]["score"])
    p = people[best]
    warnings: list[str] = []
    n_people = len(people) + (1 if len(people) == 1 and p["dropped"] > 0.15 else 0)
    if n_people > 1:
        warnings.append(f"{n_people} people found; fitting the largest / most central one")

    kp = p["lm"].copy()
    kp[:, :2] /= scale
    if matted:
        mask = np.clip(alpha.astype(np.float32), 0, 1)  # the user's matte beats the segmentation
    else:
        mask = np.clip(cv2.resize(p["mask"], (w, h), interpolation=cv2.INTER_LINEAR), 0, 1)
    margin = 0.01 * long_side
    inside = (kp[:, 0] > -margin) & (kp[:, 0] < w + margin) & (kp[:, 1] > -margin) & (kp[:, 1] < h + margin)
    kp[:, 2] = np.where(inside, kp[:, 2], 0.0)
    legs = kp[[MP_POSE_INDEX[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")], 2]
    upper_only = int((legs > 0.5).sum()) < 2
    if upper_only:
        warnings.append("upper body only: legs are not visible, they keep a neutral pose")
    hard = mask > 0.5
    border = np.concatenate([hard[0], hard[-1], hard[:, 0], hard[:, -1]])
    truncated = bool(border.sum() > 0.02 * min(h, w)) or not bool(inside.all())
    if truncated and not upper_only:
        warnings.append("the person is partly outside the frame")
    ys, xs = np.nonzero(hard)
    if xs.size == 0:
        raise DetectionError(f"the person mask in {name} is empty")
    bbox = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    hand_kp: dict[str, np.ndarray | None] = {"left": None, "right": None}
    if hands:
        for side in ("left", "right"):
            if kp[MP_POSE_INDEX[f"{side}_wrist"], 2] > 0.5:
                hand_kp[side] = _detect_hand(photo_u8, kp, side)
    return Detection(keypoints=kp, world=p["world"], hands=hand_kp, mask=mask, image_size=(w, h), bbox=bbox,
                     upper_body_only=upper_only, truncated=truncated, num_people=n_people, warnings=warnings)


def torso_angle(det: Detection) -> float | None:
    """Degrees between the torso (mid-hips -> mid-shoulders) and image-up; None if not seen."""
    kp = det.keypoints
    idx = [MP_POSE_INDEX[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]
    if (kp[idx, 2] < 0.5).any():
        return None
    v = kp[idx[:2], :2].mean(0) - kp[idx[2:], :2].mean(0)
    n = float(np.linalg.norm(v))
    return None if n < 1e-6 else float(np.degrees(np.arccos(np.clip(-v[1] / n, -1.0, 1.0))))


def detect_upright(rgb: np.ndarray, alpha: np.ndarray | None = None, name: str = "image") -> tuple[Detection, int]:
    """detect_person, and when its person is not upright (torso > UPRIGHT_MAX_DEG off image-up:
    an upside-down or sideways photo) the photo turned by 90 / 180 / 270 degrees, the turn the
    torso points to first. Returns (detection in the turned photo, k) for np.rot90(rgb, k); k = 0:
    as it is (also when no turn gives an upright person). Nobody found: DetectionError, at once
    (mediapipe finds turned people; it is their fit that fails)."""
    def turned(k):
        a = None if alpha is None else np.ascontiguousarray(np.rot90(alpha, k))
        return detect_person(np.ascontiguousarray(np.rot90(rgb, k)), a, name=name, search_tiles=k == 0)

    first = turned(0)
    angle = torso_angle(first)
    if angle is None or angle <= UPRIGHT_MAX_DEG:
        return first, 0
    kp = first.keypoints
    v = kp[[MP_POSE_INDEX["left_shoulder"], MP_POSE_INDEX["right_shoulder"]], :2].mean(0) - \
        kp[[MP_POSE_INDEX["left_hip"], MP_POSE_INDEX["right_hip"]], :2].mean(0)
    best = 2 if abs(v[1]) >= abs(v[0]) else (3 if v[0] < 0 else 1)  # rot90 k turns counter-clockwise
    for k in [best] + [k for k in (1, 2, 3) if k != best]:
        try:
            det = turned(k)
        except DetectionError:
            continue
        a = torso_angle(det)
        if a is not None and a <= UPRIGHT_MAX_DEG:
            det.warnings.insert(0, f"the photo was turned by {90 * k} degrees counter-clockwise to stand the person "
                                   "upright (the fit and the crop refer to the turned photo)")
            return det, k
    return first, 0
