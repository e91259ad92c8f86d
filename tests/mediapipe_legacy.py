"""mediapipe 0.10.21's legacy solutions (pose complexity 1 + segmentation, hands) behind the
interface of idol_core.detect, for the parity test of the torch port.

    python tests/mediapipe_legacy.py        # (Python <= 3.12 with mediapipe==0.10.21)
        rewrites tests/data/detect_reference.npz: detect_person's output with the legacy
        backend on the parity cases, so that the Python 3.13 line checks parity too.
"""
from __future__ import annotations

import contextlib
import importlib.util
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "detect_reference.npz"
PHOTOS = ("pose2sim_cam01_frame000.jpg", "opencv_messi5.jpg", "skimage_astronaut.png")
VARIANTS = ("as_is", "mirrored", "rotated")  # the geometry of the ROI crops gets other angles


def available() -> bool:
    """True where mediapipe with the legacy solutions imports (mediapipe 0.10.21 on <= 3.12)."""
    spec = importlib.util.find_spec("mediapipe")
    return spec is not None and spec.origin is not None and \
        (Path(spec.origin).parent / "python" / "solutions" / "pose.py").is_file()


def cases():
    """(case name, rgb [H, W, 3] float32) for every parity case."""
    from idol_core.io.images import read_image

    for photo in PHOTOS:
        rgb = read_image(ROOT / "examples" / "photos" / photo).rgb
        for variant in VARIANTS:
            img = {"as_is": rgb, "mirrored": rgb[:, ::-1], "rotated": np.rot90(rgb, -1)}[variant]
            yield f"{Path(photo).stem}:{variant}", np.ascontiguousarray(img)


class _Legacy:
    def __init__(self):
        import mediapipe as mp

        self.pose = mp.solutions.pose.Pose(static_image_mode=True, model_complexity=1, enable_segmentation=True,
                                           min_detection_confidence=0.5)
        self.hands = mp.solutions.hands.Hands(static_image_mode=True, max_num_hands=1, model_complexity=1,
                                              min_detection_confidence=0.4)

    def detect_pose(self, image_u8, min_detection=0.5, min_presence=0.5, segmentation=True):
        from idol_core.detect.pose import PoseResult

        res = self.pose.process(image_u8)
        if res.pose_landmarks is None:
            return None
        lm = np.array([[p.x, p.y, p.z, p.visibility, p.presence] for p in res.pose_landmarks.landmark])
        world = np.array([[p.x, p.y, p.z] for p in res.pose_world_landmarks.landmark])
        return PoseResult(lm, world, np.asarray(res.segmentation_mask, np.float32))

    def detect_hand(self, image_u8, min_detection=0.4, min_presence=0.5):
        from idol_core.detect.hands import HandResult

        res = self.hands.process(image_u8)
        if not res.multi_hand_landmarks:
            return None
        lm = np.array([[p.x, p.y, p.z] for p in res.multi_hand_landmarks[0].landmark])
        c = res.multi_handedness[0].classification[0]
        return HandResult(lm, c.label, float(c.score), 1.0)


@contextlib.contextmanager
def legacy_backend():
    """Inside: idol_core.fit.detect.detect_person runs mediapipe's legacy solutions."""
    from idol_core.fit import detect

    legacy = _Legacy()
    saved = detect.detect_pose, detect.detect_hand
    detect.detect_pose, detect.detect_hand = legacy.detect_pose, legacy.detect_hand
    try:
        yield
    finally:
        detect.detect_pose, detect.detect_hand = saved


def summary(det) -> dict[str, np.ndarray]:
    """What the parity test compares: keypoints, hands (NaN when not found), the hard mask."""
    nan = np.full((21, 3), np.nan)
    hard = det.mask > 0.5
    return {"keypoints": det.keypoints, "hand_left": nan if det.hands["left"] is None else det.hands["left"],
            "hand_right": nan if det.hands["right"] is None else det.hands["right"],
            "mask_bits": np.packbits(hard), "mask_shape": np.array(hard.shape)}


def write_reference() -> None:
    from idol_core.fit.detect import detect_person

    out = {}
    with legacy_backend():
        for name, rgb in cases():
            for key, value in summary(detect_person(rgb, name=name)).items():
                out[f"{name}/{key}"] = value
            print(name, "hands:", [k for k in ("left", "right") if not np.isnan(out[f"{name}/hand_{k}"]).all()])
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE, **out)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes)")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    if not available():
        sys.exit("mediapipe 0.10.21 (with mediapipe.solutions) is not importable here")
    write_reference()
