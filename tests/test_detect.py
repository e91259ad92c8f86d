"""The torch port of mediapipe's pose and hand models (idol_core.detect) against mediapipe
0.10.21's legacy solutions: keypoints, person mask and hands on the bundled photos, as
they are, mirrored and rotated by 90 degrees. Where mediapipe 0.10.21 imports (Python <= 3.12)
the legacy side runs live, and the stored reference (tests/data/detect_reference.npz, used
where it does not, e.g. Python 3.13) must equal it; elsewhere the stored reference is used."""
from __future__ import annotations

import numpy as np
import pytest

import mediapipe_legacy as legacy
from idol_core.detect import models, tflite
from idol_core.errors import DetectionError
from idol_core.fit.detect import detect_person

KEYPOINT_MEDIAN_PX = 1.0
MASK_IOU = 0.98


def _mask(summary: dict, shape) -> np.ndarray:
    n = int(np.prod(summary["mask_shape"]))
    return np.unpackbits(summary["mask_bits"])[:n].reshape(summary["mask_shape"]).astype(bool)


@pytest.fixture(scope="module")
def reference() -> dict[str, dict[str, np.ndarray]]:
    stored = np.load(legacy.REFERENCE, allow_pickle=False)
    out: dict[str, dict[str, np.ndarray]] = {}
    for key in stored.files:
        case, field = key.rsplit("/", 1)
        out.setdefault(case, {})[field] = stored[key]
    if legacy.available():  # the live legacy result, and the stored file must not be stale
        with legacy.legacy_backend():
            for case, rgb in legacy.cases():
                live = legacy.summary(detect_person(rgb, name=case))
                for field, value in live.items():
                    np.testing.assert_allclose(value, out[case][field], atol=1e-4, equal_nan=True,
                                               err_msg=f"{case}/{field}: rerun python tests/mediapipe_legacy.py")
    return out


@pytest.mark.parametrize("case", [name for name, _ in legacy.cases()])
def test_torch_port_matches_mediapipe_legacy(case, reference):
    rgb = dict(legacy.cases())[case]
    ref = reference[case]
    got = legacy.summary(detect_person(rgb, name=case))
    err = np.hypot(*(got["keypoints"][:, :2] - ref["keypoints"][:, :2]).T)
    assert np.median(err) <= KEYPOINT_MEDIAN_PX, f"keypoints median {np.median(err):.2f} px"
    # Visibility; a keypoint within a pixel of the frame's margin may be in on one side and out
    # (confidence 0) on the other: at most one such flip.
    vis, vis_ref = got["keypoints"][:, 2], ref["keypoints"][:, 2]
    both = (vis > 0) & (vis_ref > 0)
    assert np.abs(vis - vis_ref)[both].max() <= 0.02 and ((vis > 0) != (vis_ref > 0)).sum() <= 1
    a, b = _mask(ref, rgb.shape), _mask(got, rgb.shape)
    assert (a & b).sum() / (a | b).sum() >= MASK_IOU
    for side in ("left", "right"):
        found_ref, found = not np.isnan(ref[f"hand_{side}"]).all(), not np.isnan(got[f"hand_{side}"]).all()
        assert found == found_ref, f"{side} hand: legacy found {found_ref}, the port {found}"


def test_the_bundled_models_are_pinned(monkeypatch):
    monkeypatch.setitem(models.SHA256, "hand_landmark_full", "0" * 64)
    monkeypatch.setattr(models, "_GRAPHS", {})
    with pytest.raises(DetectionError, match="sha256"):
        models.graph("hand_landmark_full")


def test_a_damaged_model_file_is_a_value_error(tmp_path):
    data = (models.MODEL_DIR / "hand_landmark_full.tflite").read_bytes()
    for broken in (data[:1000], data[:8] + b"\xff" * 64):
        with pytest.raises(ValueError, match="tflite"):
            tflite.load(broken)


def test_no_person_is_none():
    from idol_core.detect.hands import detect_hand
    from idol_core.detect.pose import detect_pose

    grey = np.full((300, 200, 3), 128, np.uint8)
    assert detect_pose(grey) is None and detect_hand(grey) is None
