"""One person's 2-D pose through a clip: mediapipe pose (idol_core.detect) the way its legacy
tracking graph runs on video, and identity following.

Frame 0: the detector on the whole frame, repeated with each found person blanked out, finds
up to `max_people`; they are ordered by box area (0 = the largest) and `person` picks one.
Later frames: the landmark model on the ROI predicted from the previous frame's auxiliary
landmarks (detect.pose.roi_from_landmarks; the detector is skipped). When that fails or its
box jumps away from the last box (another person, a false find), the detector searches the
whole frame again and the person whose box best matches the last one (IoU, centre distance,
size ratio; the gate widens while the person stays lost) is taken; none: the frame is lost.
`consistent_legs` (run by video.motion's fit_track on the followed detections) relabels the
frames where mediapipe read the legs the other way round (seen side-on, the far leg hides behind
the near one).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..detect.pose import PoseResult, detect_pose, landmarks_in_roi, roi_from_landmarks
from ..fit.landmarks import MP_POSE_INDEX
from .decode import VideoError

TORSO = tuple(MP_POSE_INDEX[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip"))
LIMBS = tuple(MP_POSE_INDEX[f"{s}_{n}"] for s in ("left", "right") for n in ("elbow", "wrist", "knee", "ankle"))
LEG_LEFT = tuple(MP_POSE_INDEX[f"left_{n}"] for n in ("hip", "knee", "ankle", "heel", "foot_index"))
LEG_RIGHT = tuple(MP_POSE_INDEX[f"right_{n}"] for n in ("hip", "knee", "ankle", "heel", "foot_index"))
LEG_STEP = 0.05  # consistent_legs: the leg landmarks' frame-to-frame motion scale (fraction of the person's height)
LEG_SWAP_COST = 4.0  # ... and the cost of reading one frame's legs against mediapipe's labels (in squared LEG_STEPs)
MIN_CONF = 0.5  # a landmark counts as seen above this visibility
BLANK_PAD = 0.1  # a found person's box, padded by this fraction, is blanked before the next search


@dataclass
class FrameDetection:
    """One frame's landmarks of the followed person (keypoints in frame pixels)."""

    keypoints: np.ndarray  # [33, 3] x, y, visibility (0 outside the frame)
    world: np.ndarray  # [33, 3] mediapipe metric landmarks (m, camera-aligned, hip-centred)
    box: np.ndarray  # [4] x0, y0, x1, y1 of all 33 landmarks (pixels, may extend past the frame)
    status: str  # "tracked" (torso seen, limbs in the frame), "partial" (a limb outside the frame) or "lost"
    quality: float  # mean visibility of the torso and limb landmarks (0 when lost)
    redetected: bool = False  # the detector ran on this frame (the ROI track failed)


def lost_frame() -> FrameDetection:
    return FrameDetection(np.zeros((33, 3)), np.zeros((33, 3)), np.zeros(4), "lost", 0.0)


def _keypoints(res: PoseResult, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """[33, 3] pixels + visibility (0 outside the frame), [4] the landmarks' box."""
    w, h = size
    kp = np.stack([res.landmarks[:, 0] * w, res.landmarks[:, 1] * h, res.landmarks[:, 3]], 1)
    margin = 0.01 * max(w, h)
    inside = (kp[:, 0] > -margin) & (kp[:, 0] < w + margin) & (kp[:, 1] > -margin) & (kp[:, 1] < h + margin)
    kp[:, 2] = np.where(inside, kp[:, 2], 0.0)
    return kp, np.array([kp[:, 0].min(), kp[:, 1].min(), kp[:, 0].max(), kp[:, 1].max()])


def frame_detection(res: PoseResult, size: tuple[int, int], redetected: bool = False) -> FrameDetection:
    kp, box = _keypoints(res, size)
    conf = kp[:, 2]
    if (conf[list(TORSO)] < MIN_CONF).sum() > 1:  # fewer than 3 of the 4 torso points: no usable pose
        return FrameDetection(kp, res.world, box, "lost", 0.0, redetected)
    limbs = res.landmarks[list(LIMBS), :2]
    in_view = bool(((limbs >= 0) & (limbs <= 1)).all())  # occluded limbs (low visibility) still count as in view
    status = "tracked" if in_view else "partial"
    return FrameDetection(kp, res.world, box, status, float(conf[list(TORSO + LIMBS)].mean()), redetected)


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def box_match(a: np.ndarray, b: np.ndarray, widen: float = 1.0) -> float | None:
    """How well box b continues box a (higher is better), None when b is outside the gate:
    centre distance over a's diagonal < 0.5 * widen and side ratio within 1 / (1.6 widen) .. 1.6 widen."""
    diag = float(np.hypot(a[2] - a[0], a[3] - a[1])) or 1.0
    d = float(np.hypot((a[0] + a[2] - b[0] - b[2]) / 2, (a[1] + a[3] - b[1] - b[3]) / 2)) / diag
    ratio = float(np.hypot(b[2] - b[0], b[3] - b[1])) / diag
    if d > 0.5 * widen or not 1.0 / (1.6 * widen) < ratio < 1.6 * widen:
        return None
    return box_iou(a, b) - d


def find_people(rgb: np.ndarray, max_people: int = 4) -> list[PoseResult]:
    """Everyone the detector finds in a frame [H, W, 3] uint8: detect, blank the person's
    padded landmark box out, detect again. Ordered by box area, largest first."""
    h, w = rgb.shape[:2]
    work = rgb.copy()
    found: list[tuple[float, PoseResult]] = []
    for _ in range(max_people):
        res = detect_pose(work, segmentation=False)
        if res is None:
            break
        _, box = _keypoints(res, (w, h))
        pw, ph = BLANK_PAD * (box[2] - box[0]), BLANK_PAD * (box[3] - box[1])
        x0, y0 = int(max(0, box[0] - pw)), int(max(0, box[1] - ph))
        x1, y1 = int(min(w, box[2] + pw + 1)), int(min(h, box[3] + ph + 1))
        if x1 <= x0 or y1 <= y0:
            break
        work[y0:y1, x0:x1] = 128
        found.append(((x1 - x0) * (y1 - y0), res))
    return [r for _, r in sorted(found, key=lambda t: -t[0])]


class PersonTracker:
    """Follows one person; `step(rgb)` -> FrameDetection for each frame in order."""

    def __init__(self, person: int = 0, max_people: int = 4):
        self.person, self.max_people = person, max_people
        self.num_people = 0  # people found on the first frame where anyone was found
        self.last: PoseResult | None = None  # the previous frame's result (its ROI predicts the next)
        self.last_box: np.ndarray | None = None
        self.lost_for = 0
        self.redetections = 0

    def _accept(self, res: PoseResult, size, redetected: bool) -> FrameDetection:
        det = frame_detection(res, size, redetected)
        if det.status == "lost":
            return self._lose()
        self.last, self.last_box, self.lost_for = res, det.box, 0
        return det

    def _lose(self) -> FrameDetection:
        self.last = None
        self.lost_for += 1
        return lost_frame()

    def step(self, rgb: np.ndarray) -> FrameDetection:
        h, w = rgb.shape[:2]
        size = (w, h)
        if self.last is not None and self.last.aux is not None:
            res = landmarks_in_roi(rgb, roi_from_landmarks(self.last, size), segmentation=False)
            if res is not None and box_match(self.last_box, _keypoints(res, size)[1]) is not None:
                return self._accept(res, size, False)
        self.redetections += 1
        people = find_people(rgb, self.max_people)
        if self.last_box is None:  # the start: pick by size
            if not people:
                return self._lose()
            self.num_people = len(people)
            if self.person >= len(people):
                raise VideoError(f"--person {self.person}: only {len(people)} "
                                 f"{'person' if len(people) == 1 else 'people'} found at the start of the clip (0 = the largest)")
            return self._accept(people[self.person], size, True)
        widen = 1.0 + 0.25 * min(self.lost_for, 8)
        scored = [(box_match(self.last_box, _keypoints(r, size)[1], widen), r) for r in people]
        scored = [(s, r) for s, r in scored if s is not None]
        if not scored:
            return self._lose()
        return self._accept(max(scored, key=lambda t: t[0])[1], size, True)


def consistent_legs(dets: list[FrameDetection]) -> tuple[list[FrameDetection], int]:
    """The clip's detections with the legs' left / right labels made continuous in time, and the
    number of frames relabelled. Seen side-on, mediapipe sometimes swaps the legs for a few
    frames: each leg's landmarks then jump onto the other leg. Per frame two readings (mediapipe's
    labels, or the legs swapped: hip, knee, ankle, heel, toe); the Viterbi path minimises the
    leg landmarks' squared motion between consecutive tracked frames (in LEG_STEPs of the
    person's height) + LEG_SWAP_COST for each swapped frame. Where the legs overlap nothing is
    told and mediapipe's labels stay. Measured on 12 synthetic clips (benchmarks/
    video_motion_bench.py, seeds 0-3): frames with the ankles the wrong way round 22 -> 7, no
    frame made wrong."""
    n = len(dets)
    if n < 2:
        return list(dets), 0
    order = list(LEG_LEFT + LEG_RIGHT)
    swapped = list(LEG_RIGHT + LEG_LEFT)
    kp = np.stack([d.keypoints for d in dets])
    readings = np.stack([kp[:, order, :2], kp[:, swapped, :2]], 1)  # [T, 2, 10, 2]
    tracked = np.array([d.status != "lost" for d in dets])
    height = np.maximum(np.ptp(kp[:, :, 1], axis=1), 8.0)
    unary = np.array([0.0, LEG_SWAP_COST])
    cost = unary.copy()
    back = np.zeros((n, 2), int)
    for t in range(1, n):
        if tracked[t] and tracked[t - 1]:
            step = ((readings[t][None] - readings[t - 1][:, None]) ** 2).sum((-1, -2)) / (LEG_STEP * height[t]) ** 2
            total = cost[:, None] + step  # [previous reading, this reading]
        else:
            total = np.repeat(cost[:, None], 2, 1)
        back[t] = total.argmin(0)
        cost = total.min(0) + unary
    path = np.zeros(n, int)
    path[-1] = int(cost.argmin())
    for t in range(n - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    out = list(dets)
    for t in np.nonzero(path)[0]:
        d = dets[t]
        k, w = d.keypoints.copy(), d.world.copy()
        k[order], w[order] = d.keypoints[swapped], d.world[swapped]
        out[t] = replace(d, keypoints=k, world=w)
    return out, int(path.sum())

