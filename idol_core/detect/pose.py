"""BlazePose (mediapipe's legacy Pose, model_complexity=1, static images) in torch.

detector (224 px, letterboxed whole image) -> the best detection -> a rotated square ROI
around the hips (keypoints 0 -> 1) -> landmark model (256 px) -> 33 landmarks (heatmap-
refined), metric world landmarks and the person mask, all mapped back to the image.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from . import geometry as geo
from .models import graph

NUM_LANDMARKS = 39  # 33 pose + 6 auxiliary
NUM_POSE = 33
_DETECTOR_SIZE = 224
_LANDMARK_SIZE = 256
_ANCHORS = geo.ssd_anchors(_DETECTOR_SIZE, 5, (8, 16, 32, 32, 32))


@dataclass
class PoseResult:
    landmarks: np.ndarray  # [33, 5] x, y (image-normalised), z (scaled as x), visibility, presence
    world: np.ndarray  # [33, 3] metres, hip-centred (mediapipe's world landmarks)
    mask: np.ndarray | None  # [H, W] float32 person probability, or None without segmentation
    aux: np.ndarray | None = None  # [6, 2] auxiliary landmarks (image-normalised x, y): 0, 1 = the next frame's ROI


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return (1.0 / (1.0 + np.exp(-np.clip(x, -80.0, 80.0)))).astype(np.float32)


def detect_pose(image_u8: np.ndarray, min_detection: float = 0.5, min_presence: float = 0.5,
                segmentation: bool = True) -> PoseResult | None:
    """One person's pose in an RGB uint8 image [H, W, 3], or None when nobody is found."""
    h, w = image_u8.shape[:2]
    crop = geo.image_to_tensor(image_u8, _DETECTOR_SIZE, (-1.0, 1.0), border_zero=True)
    boxes, scores = graph("pose_detection")(torch.from_numpy(crop.tensor))
    dets = geo.decode_detections(boxes[0].numpy(), scores[0, :, 0].numpy(), _ANCHORS, float(_DETECTOR_SIZE),
                                 4, min_detection)
    if not dets:
        return None
    det = geo.remove_letterbox(geo.weighted_nms(dets)[0], crop.padding)
    rect = geo.rect_from_alignment_points(det, 0, 1, (w, h))
    rect = geo.transform_rect(rect, (w, h), 1.25)
    return landmarks_in_roi(image_u8, rect, min_presence, segmentation)


def landmarks_in_roi(image_u8: np.ndarray, rect: geo.NormRect, min_presence: float = 0.5,
                     segmentation: bool = True) -> PoseResult | None:
    """PoseLandmarkByRoiCpu: the landmark model on one ROI."""
    h, w = image_u8.shape[:2]
    crop = geo.image_to_tensor(image_u8, _LANDMARK_SIZE, (0.0, 1.0), rect)
    raw, flag, seg, heatmap, raw_world = (t[0].numpy() for t in graph("pose_landmark_full")(torch.from_numpy(crop.tensor)))
    if float(flag.reshape(-1)[0]) <= min_presence:
        return None
    lm = raw.reshape(NUM_LANDMARKS, 5).astype(np.float32)
    xy = lm[:, :2] / _LANDMARK_SIZE
    xy = _refine_from_heatmap(xy, heatmap)
    xy = geo.unletterbox(xy, crop.padding)
    left, right = crop.padding[0], crop.padding[2]
    image_xy = geo.project_landmarks(xy, rect)
    z = lm[:, 2] / _LANDMARK_SIZE / (1 - left - right) * rect.width
    landmarks = np.concatenate([image_xy, z[:, None], _sigmoid(lm[:, 3:5])], 1)[:NUM_POSE]
    world = geo.rotate_world(raw_world.reshape(NUM_LANDMARKS, 3).astype(np.float32), rect.rotation)[:NUM_POSE]
    mask = None
    if segmentation:
        mask = geo.warp_mask_to_image(_sigmoid(seg[..., 0].astype(np.float32)), crop, (w, h))
    return PoseResult(landmarks.astype(np.float64), world.astype(np.float64), mask, image_xy[NUM_POSE:].astype(np.float64))


def roi_from_landmarks(result: PoseResult, size: tuple[int, int]) -> geo.NormRect:
    """PoseLandmarksToRoi (the legacy tracking graph): the next frame's ROI from this frame's
    auxiliary landmarks (hip centre -> scale point), scaled by 1.25, so video frames after the
    first skip the detector."""
    det = geo.Detection(box=np.zeros(4), keypoints=result.aux, score=1.0)
    return geo.transform_rect(geo.rect_from_alignment_points(det, 0, 1, size), size, 1.25)


def _refine_from_heatmap(xy: np.ndarray, heatmap: np.ndarray, kernel: int = 7, min_conf: float = 0.5) -> np.ndarray:
    """RefineLandmarksFromHeatmapCalculator: a confidence-weighted mean of the heatmap cells
    (sigmoid) in a kernel x kernel window around each landmark. heatmap [64, 64, 39]."""
    hm_h, hm_w, _ = heatmap.shape
    conf = _sigmoid(heatmap.astype(np.float32))
    out = xy.copy()
    off = (kernel - 1) // 2
    for i in range(xy.shape[0]):
        col, row = int(xy[i, 0] * hm_w), int(xy[i, 1] * hm_h)  # C++ truncation towards zero
        if not (0 <= col < hm_w and 0 <= row < hm_h):
            continue
        r0, r1 = max(0, row - off), min(hm_h, row + off + 1)
        c0, c1 = max(0, col - off), min(hm_w, col + off + 1)
        win = conf[r0:r1, c0:c1, i]
        total = float(win.sum())
        if win.max() >= min_conf and total > 0:
            rows, cols = np.mgrid[r0:r1, c0:c1]
            out[i, 0] = float((cols * win).sum()) / hm_w / total
            out[i, 1] = float((rows * win).sum()) / hm_h / total
    return out
