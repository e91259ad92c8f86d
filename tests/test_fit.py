"""idol fit: image IO, framing geometry, mediapipe detection, the SMPLify fit on a synthetic
render with known parameters, the JSON, the CLI. Fast (CPU, well under 90 s)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from idol_core.errors import DetectionError, FitFileError, IdolError, ImageError
from idol_core.fit import framing as FR
from idol_core.io.images import read_image, write_image

ROOT = Path(__file__).resolve().parents[1]
PHOTOS = ROOT / "examples" / "photos"
POSE2SIM = PHOTOS / "pose2sim_cam01_frame000.jpg"
ASTRONAUT = PHOTOS / "skimage_astronaut.png"


# ---------------------------------------------------------------- image IO

def _write_with_orientation(path: Path, pixels: np.ndarray, orientation: int) -> None:
    import OpenImageIO as oiio

    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
    spec.attribute("Orientation", orientation)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(pixels)
    out.close()


def test_jpeg_exif_orientation_is_applied(tmp_path):
    stored = np.zeros((48, 80, 3), np.uint8)
    stored[:16, :24] = 255  # a white block at the stored top-left
    for orientation, expect in ((6, np.rot90(stored, -1)), (8, np.rot90(stored, 1)), (3, stored[::-1, ::-1])):
        p = tmp_path / f"o{orientation}.jpg"
        _write_with_orientation(p, stored, orientation)
        im = read_image(p)
        assert im.orientation == orientation
        assert im.rgb.shape == expect.shape
        assert np.abs(im.rgb - expect / 255.0).mean() < 0.03


def test_png_alpha_roundtrip_straight_colour(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.random((9, 13, 3)).astype(np.float32)
    alpha = np.tile(np.linspace(0.1, 1.0, 13, dtype=np.float32), (9, 1))
    p = write_image(tmp_path / "a.png", rgb, alpha)
    im = read_image(p)
    assert im.rgb.dtype == np.float32 and im.rgb.shape == (9, 13, 3)
    assert np.abs(im.rgb - rgb).max() < 1.5 / 255 and np.abs(im.alpha - alpha).max() < 1.5 / 255
    assert not list(tmp_path.glob(".*")), "no temporary files left behind"


def test_exr_is_read_as_srgb(tmp_path):
    rgb = np.random.default_rng(1).random((5, 7, 3)).astype(np.float32)
    im = read_image(write_image(tmp_path / "a.exr", rgb))
    assert im.meta["linear_source"] and np.abs(im.rgb - rgb).max() < 3e-3


def test_bad_inputs_raise_one_line_image_errors(tmp_path):
    good = (PHOTOS / "opencv_messi5.jpg").read_bytes()
    (tmp_path / "trunc.jpg").write_bytes(good[: len(good) // 2])
    (tmp_path / "text.png").write_text("not an image")
    (tmp_path / "empty.jpg").write_bytes(b"")
    for name in ("trunc.jpg", "text.png", "empty.jpg", "missing.jpg"):
        with pytest.raises(ImageError) as e:
            read_image(tmp_path / name)
        assert "\n" not in str(e.value) and isinstance(e.value, IdolError)


def test_huge_image_refused(tmp_path, monkeypatch):
    p = write_image(tmp_path / "big.png", np.zeros((200, 300, 3), np.float32))
    with pytest.raises(ImageError, match="megapixels"):
        read_image(p, max_mp=0.05)
    monkeypatch.setenv("IDOL_MAX_IMAGE_MEGAPIXELS", "0.01")
    with pytest.raises(ImageError, match="megapixels"):
        read_image(p)
    monkeypatch.delenv("IDOL_MAX_IMAGE_MEGAPIXELS")
    assert read_image(p).rgb.shape == (200, 300, 3)


# ---------------------------------------------------------------- framing

def test_framing_geometry():
    h, w = 600, 500
    rgb = np.zeros((h, w, 3), np.float32)
    rgb[..., 0] = 1.0  # red photo
    alpha = np.zeros((h, w), np.float32)
    alpha[100:400, 150:250] = 1.0  # a 100 x 300 person box
    fr = FR.frame_person(rgb, alpha)
    assert fr.image.shape == (896, 640, 3) and fr.alpha.shape == (896, 640)
    assert fr.box == (150.0, 100.0, 250.0, 400.0)
    # the box height fills 85 % of 896, centred
    corners = FR.apply_affine(np.array([[150.0, 100.0], [250.0, 400.0]]), fr.affine)
    assert np.allclose(corners[1, 1] - corners[0, 1], 0.85 * 896, atol=1e-6)
    assert np.allclose(corners.mean(0), [320.0, 448.0], atol=1e-6)
    ys, xs = np.nonzero(fr.alpha > 0.5)
    assert abs(ys.mean() - 448) < 2 and abs(xs.mean() - 320) < 2
    assert np.allclose(fr.image[5, 5], 1.0) and np.allclose(fr.image[448, 320], [1, 0, 0], atol=1e-3)
    # the crop camera projects like the photo camera followed by the affine
    k = np.array([[800.0, 0, 250], [0, 800.0, 300], [0, 0, 1]])
    x = np.array([0.1, -0.2, 3.0])
    photo_px = (k @ x)[:2] / x[2]
    kc = FR.crop_intrinsics(k, fr.affine)
    assert np.allclose((kc @ x)[:2] / x[2], FR.apply_affine(photo_px, fr.affine))


def test_framing_needs_a_mask():
    with pytest.raises(DetectionError):
        FR.frame_person(np.zeros((10, 10, 3), np.float32), np.zeros((10, 10), np.float32))


# ---------------------------------------------------------------- detection

@pytest.fixture(scope="module")
def pose2sim_detection():
    from idol_core.fit.detect import detect_person

    im = read_image(POSE2SIM)
    return im, detect_person(im.rgb, name=POSE2SIM.name)


def test_detection_on_photo(pose2sim_detection):
    from idol_core.fit.landmarks import MP_POSE_INDEX

    im, det = pose2sim_detection
    assert det.keypoints.shape == (33, 3) and det.mask.shape == (im.height, im.width)
    core = [MP_POSE_INDEX[n] for n in ("nose", "left_shoulder", "right_shoulder", "left_hip", "right_hip", "left_ankle")]
    assert (det.keypoints[core, 2] > 0.5).all()
    frac = (det.mask > 0.5).mean()
    assert 0.02 < frac < 0.2, frac
    for i in core:  # the torso/ankle keypoints lie on the mask
        x, y = det.keypoints[i, :2].astype(int)
        assert det.mask[max(0, y - 15):y + 15, max(0, x - 15):x + 15].max() > 0.5
    assert not det.upper_body_only
    assert det.keypoints[MP_POSE_INDEX["left_shoulder"], 0] > det.keypoints[MP_POSE_INDEX["right_shoulder"], 0]
    # a second person stands in the background: found, reported, not chosen
    assert det.num_people >= 2 and any("people" in w for w in det.warnings)
    assert det.bbox[0] > 150, "the main person (centre), not the one at the left edge"


def test_detection_upper_body_and_blank():
    from idol_core.fit.detect import detect_person

    im = read_image(ASTRONAUT)
    det = detect_person(im.rgb, name="astronaut")
    assert det.upper_body_only and det.truncated
    with pytest.raises(DetectionError, match="no person"):
        detect_person(np.full((240, 320, 3), 0.7, np.float32), name="blank")
