"""Mediapipe's legacy Hands (model_complexity=1, static images, one hand) in torch.

palm detector (192 px, letterboxed) -> the best palm -> a rotated ROI (wrist -> middle-finger
knuckle, scaled 2.6, shifted towards the fingers) -> hand landmark model (224 px) -> 21
landmarks in the image, with handedness as mediapipe reports it (for a mirrored image).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from . import geometry as geo
from .models import graph

NUM_LANDMARKS = 21
_PALM_SIZE = 192
_LANDMARK_SIZE = 224
_ANCHORS = geo.ssd_anchors(_PALM_SIZE, 4, (8, 16, 16, 16))


@dataclass
class HandResult:
    landmarks: np.ndarray  # [21, 3] x, y (image-normalised), z
    label: str  # "Left" / "Right", mediapipe's (selfie-view) handedness
    score: float  # the handedness score of that label
    presence: float  # the hand-presence score


def detect_hand(image_u8: np.ndarray, min_detection: float = 0.4, min_presence: float = 0.5) -> HandResult | None:
    """The most confident hand in an RGB uint8 image [H, W, 3], or None."""
    h, w = image_u8.shape[:2]
    crop = geo.image_to_tensor(image_u8, _PALM_SIZE, (0.0, 1.0), border_zero=True)
    boxes, scores = graph("palm_detection_full")(torch.from_numpy(crop.tensor))
    dets = geo.decode_detections(boxes[0].numpy(), scores[0, :, 0].numpy(), _ANCHORS, float(_PALM_SIZE), 7,
                                 min_detection)
    if not dets:
        return None
    det = geo.remove_letterbox(geo.weighted_nms(dets)[0], crop.padding)
    rect = geo.transform_rect(geo.rect_from_box(det, 0, 2, (w, h)), (w, h), 2.6, shift_y=-0.5)
    crop = geo.image_to_tensor(image_u8, _LANDMARK_SIZE, (0.0, 1.0), rect)
    raw, flag, handedness, _world = (t[0].numpy() for t in graph("hand_landmark_full")(torch.from_numpy(crop.tensor)))
    presence = float(flag.reshape(-1)[0])
    if presence <= min_presence:
        return None
    lm = raw.reshape(NUM_LANDMARKS, 3).astype(np.float32)
    xy = lm[:, :2] / _LANDMARK_SIZE
    xy = geo.unletterbox(xy, crop.padding)
    left, right = crop.padding[0], crop.padding[2]
    z = lm[:, 2] / _LANDMARK_SIZE / 0.4 / (1 - left - right) * rect.width
    left_score = float(handedness.reshape(-1)[0])  # binary classification: class 0 "Left"
    label, score = ("Left", left_score) if left_score >= 1.0 - left_score else ("Right", 1.0 - left_score)
    return HandResult(np.concatenate([geo.project_landmarks(xy, rect), z[:, None]], 1).astype(np.float64),
                      label, score, presence)
