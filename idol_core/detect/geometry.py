"""The image <-> tensor geometry of mediapipe's legacy pose and hand graphs, on the CPU.

Each function follows one mediapipe calculator (named in its docstring) so that the torch
port gives the keypoints and masks of mediapipe 0.10.21: SSD anchors and box decoding,
weighted non-maximum suppression, letterbox removal, detection -> rotated ROI, the ROI crop
(OpenCV perspective warp of the uint8 image, then a linear value range), and the way back.
Rectangles are normalised to the image (x, y, width, height in [0, 1]), rotation in radians.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NormRect:
    x_center: float
    y_center: float
    width: float
    height: float
    rotation: float = 0.0


@dataclass
class Detection:
    box: np.ndarray  # [4] xmin, ymin, width, height (normalised)
    keypoints: np.ndarray  # [K, 2] x, y (normalised)
    score: float


def normalize_radians(angle: float) -> float:
    return angle - 2 * math.pi * math.floor((angle + math.pi) / (2 * math.pi))


def ssd_anchors(input_size: int, num_layers: int, strides: tuple[int, ...], min_scale: float = 0.1484375,
                max_scale: float = 0.75) -> np.ndarray:
    """SsdAnchorsCalculator with one aspect ratio (1.0), the interpolated scale and fixed
    anchor size: [A, 2] anchor centres (x, y); width and height are 1."""
    del min_scale, max_scale  # fixed-size anchors: only the count per cell depends on them
    centres = []
    layer = 0
    while layer < num_layers:
        last = layer
        per_cell = 0
        while last < num_layers and strides[last] == strides[layer]:
            per_cell += 2  # aspect ratio 1.0 + the interpolated scale
            last += 1
        fm = math.ceil(input_size / strides[layer])
        ys, xs = np.meshgrid((np.arange(fm) + 0.5) / fm, (np.arange(fm) + 0.5) / fm, indexing="ij")
        grid = np.stack([xs.ravel(), ys.ravel()], 1)
        centres.append(np.repeat(grid, per_cell, axis=0))
        layer = last
    return np.concatenate(centres).astype(np.float32)


def decode_detections(raw_boxes: np.ndarray, raw_scores: np.ndarray, anchors: np.ndarray, scale: float,
                      num_keypoints: int, min_score: float) -> list[Detection]:
    """TensorsToDetectionsCalculator (reverse_output_order, sigmoid scores clipped at +-100):
    raw_boxes [A, 4 + 2K], raw_scores [A] -> detections with score >= min_score."""
    logits = np.clip(raw_scores.astype(np.float64), -100.0, 100.0)
    scores = (1.0 / (1.0 + np.exp(-logits))).astype(np.float32)
    keep = np.nonzero(scores >= min_score)[0]
    out = []
    for i in keep:
        r = raw_boxes[i].astype(np.float32)
        ax, ay = anchors[i]
        xc, yc = r[0] / scale + ax, r[1] / scale + ay
        w, h = r[2] / scale, r[3] / scale
        kp = r[4:4 + 2 * num_keypoints].reshape(num_keypoints, 2) / scale + anchors[i]
        if w <= 0 or h <= 0:
            continue
        out.append(Detection(np.array([xc - w / 2, yc - h / 2, w, h], np.float32), kp.astype(np.float32),
                             float(scores[i])))
    return out


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    union = a[2] * a[3] + b[2] * b[3] - inter
    return 0.0 if union <= 0 else float(inter / union)


def weighted_nms(dets: list[Detection], iou_threshold: float = 0.3) -> list[Detection]:
    """NonMaxSuppressionCalculator, WEIGHTED: each kept detection's box and keypoints are
    the score-weighted mean of the detections overlapping it (its score stays its own)."""
    remaining = sorted(dets, key=lambda d: -d.score)
    out = []
    while remaining:
        top = remaining[0]
        group = [d for d in remaining if _iou(top.box, d.box) > iou_threshold]
        rest = [d for d in remaining if _iou(top.box, d.box) <= iou_threshold]
        weights = np.array([d.score for d in group], np.float32)
        total = float(weights.sum())
        box = sum(w * d.box for w, d in zip(weights, group)) / total
        kps = sum(w * d.keypoints for w, d in zip(weights, group)) / total
        out.append(Detection(box.astype(np.float32), kps.astype(np.float32), top.score))
        remaining = rest
    return out


def unletterbox(xy: np.ndarray, padding: tuple[float, float, float, float]) -> np.ndarray:
    """[N, 2] normalised points of a letterboxed tensor -> of the padded-away content
    (LandmarkLetterboxRemovalCalculator); padding (left, top, right, bottom), normalised."""
    left, top, right, bottom = padding
    return np.stack([(xy[:, 0] - left) / (1.0 - left - right), (xy[:, 1] - top) / (1.0 - top - bottom)], 1)


def remove_letterbox(det: Detection, padding: tuple[float, float, float, float]) -> Detection:
    """DetectionLetterboxRemovalCalculator: the box and keypoints through unletterbox."""
    left, top, right, bottom = padding
    sx, sy = 1.0 - left - right, 1.0 - top - bottom
    box = np.array([(det.box[0] - left) / sx, (det.box[1] - top) / sy, det.box[2] / sx, det.box[3] / sy], np.float32)
    return Detection(box, unletterbox(det.keypoints, padding).astype(np.float32), det.score)


def _rotation(det: Detection, start: int, end: int, size: tuple[int, int], target_deg: float) -> float:
    w, h = size
    x0, y0 = det.keypoints[start, 0] * w, det.keypoints[start, 1] * h
    x1, y1 = det.keypoints[end, 0] * w, det.keypoints[end, 1] * h
    return normalize_radians(math.radians(target_deg) - math.atan2(-(y1 - y0), x1 - x0))


def rect_from_alignment_points(det: Detection, start: int, end: int, size: tuple[int, int],
                               target_deg: float = 90.0) -> NormRect:
    """AlignmentPointsRectsCalculator: a square centred on keypoint `start`, half-side the
    distance to keypoint `end`, rotated so that start -> end points at target_deg."""
    w, h = size
    xc, yc = det.keypoints[start, 0] * w, det.keypoints[start, 1] * h
    xs, ys = det.keypoints[end, 0] * w, det.keypoints[end, 1] * h
    side = 2.0 * math.hypot(xs - xc, ys - yc)
    return NormRect(xc / w, yc / h, side / w, side / h, _rotation(det, start, end, size, target_deg))


def rect_from_box(det: Detection, start: int, end: int, size: tuple[int, int], target_deg: float = 90.0) -> NormRect:
    """DetectionsToRectsCalculator: the detection box, rotated by keypoints start -> end."""
    x, y, bw, bh = (float(v) for v in det.box)
    return NormRect(x + bw / 2, y + bh / 2, bw, bh, _rotation(det, start, end, size, target_deg))


def transform_rect(rect: NormRect, size: tuple[int, int], scale: float, shift_y: float = 0.0) -> NormRect:
    """RectTransformationCalculator with square_long (and shift_x 0)."""
    w, h = size
    xc, yc, rw, rh, rot = rect.x_center, rect.y_center, rect.width, rect.height, rect.rotation
    if shift_y:
        if rot == 0.0:
            yc += rh * shift_y
        else:
            xc += (-h * rh * shift_y * math.sin(rot)) / w
            yc += (h * rh * shift_y * math.cos(rot)) / h
    long_side = max(rw * w, rh * h)
    return NormRect(xc, yc, long_side / w * scale, long_side / h * scale, rot)


@dataclass(frozen=True)
class Crop:
    """One ImageToTensorCalculator call: the tensor and how to map back."""
    tensor: np.ndarray  # [1, S, S, 3] float32
    padding: tuple[float, float, float, float]  # letterbox (left, top, right, bottom)
    roi: tuple[float, float, float, float, float]  # padded ROI in pixels: cx, cy, w, h, rotation


def image_to_tensor(image_u8: np.ndarray, size: int, value_range: tuple[float, float],
                    rect: NormRect | None = None, border_zero: bool = False) -> Crop:
    """ImageToTensorCalculator (OpenCV converter, keep_aspect_ratio): the rotated ROI
    (whole image when rect is None), padded to a square, warped to size x size."""
    import cv2

    ih, iw = image_u8.shape[:2]
    if rect is None:
        cx, cy, rw, rh, rot = 0.5 * iw, 0.5 * ih, float(iw), float(ih), 0.0
    else:
        cx, cy, rw, rh, rot = rect.x_center * iw, rect.y_center * ih, rect.width * iw, rect.height * ih, rect.rotation
    if rw <= 0 or rh <= 0:
        raise ValueError("empty region of interest")
    pad_x = pad_y = 0.0
    if rh / rw < 1.0:  # tensor aspect (1) > ROI aspect: pad vertically
        pad_y = (1.0 - rh / rw) / 2.0
        rh = rw
    else:
        pad_x = (1.0 - rw / rh) / 2.0
        rw = rh
    src = cv2.boxPoints(((np.float32(cx), np.float32(cy)), (np.float32(rw), np.float32(rh)),
                         np.float32(rot * 180.0 / math.pi)))
    dst = np.array([[0, size], [0, 0], [size, 0], [size, size]], np.float32)
    m = cv2.getPerspectiveTransform(src.astype(np.float32), dst)
    warped = cv2.warpPerspective(image_u8, m, (size, size), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT if border_zero else cv2.BORDER_REPLICATE)
    lo, hi = value_range
    tensor = warped.astype(np.float32) * np.float32((hi - lo) / 255.0) + np.float32(lo)
    return Crop(tensor[None], (pad_x, pad_y, pad_x, pad_y), (cx, cy, rw, rh, rot))


def project_landmarks(xy: np.ndarray, rect: NormRect) -> np.ndarray:
    """LandmarkProjectionCalculator (NORM_RECT input): [N, 2] ROI-normalised -> image-normalised."""
    x, y = xy[:, 0] - 0.5, xy[:, 1] - 0.5
    c, s = math.cos(rect.rotation), math.sin(rect.rotation)
    return np.stack([(c * x - s * y) * rect.width + rect.x_center,
                     (s * x + c * y) * rect.height + rect.y_center], 1)


def rotate_world(points: np.ndarray, rotation: float) -> np.ndarray:
    """WorldLandmarkProjectionCalculator: rotate x, y about z by the ROI rotation."""
    c, s = math.cos(rotation), math.sin(rotation)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


def warp_mask_to_image(mask: np.ndarray, crop: Crop, image_size: tuple[int, int]) -> np.ndarray:
    """The inverse-projection WarpAffineCalculator: the [S, S] ROI mask back onto the image
    (bilinear, zero outside the ROI)."""
    import cv2

    w, h = image_size
    cx, cy, rw, rh, rot = crop.roi
    c, s = math.cos(rot), math.sin(rot)
    # ROI-normalised (u, v) -> image-normalised (GetRotatedSubRectToRectTransformMatrix).
    fwd = np.array([[rw * c / w, -rh * s / w, (-0.5 * rw * c + 0.5 * rh * s + cx) / w],
                    [rw * s / h, rh * c / h, (-0.5 * rh * c - 0.5 * rw * s + cy) / h],
                    [0.0, 0.0, 1.0]], np.float32)
    inv = np.linalg.inv(fwd.astype(np.float64)).astype(np.float32)
    sm, dn = mask.shape[1], np.diag([1.0 / w, 1.0 / h, 1.0]).astype(np.float32)
    absolute = np.diag([float(sm), float(mask.shape[0]), 1.0]).astype(np.float32) @ inv @ dn
    return cv2.warpAffine(mask.astype(np.float32), absolute[:2], (w, h),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT)
