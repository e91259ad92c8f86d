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


# ---------------------------------------------------------------- the fit

def test_vertex_landmarks_on_the_free_body(free_body):
    from idol_core.body import joints as J
    from idol_core.fit.landmarks import vertex_landmarks

    v = free_body.v_template
    jt = free_body.j_regressor @ v
    lm = {k: v[i] for k, i in vertex_landmarks(free_body).items()}
    head = jt[J.JOINT_INDEX["head"]]
    assert lm["nose"][2] > head[2] + 0.08 and abs(lm["nose"][0]) < 0.01
    assert lm["left_eye"][0] > 0.015 > -0.015 > lm["right_eye"][0] and lm["left_eye"][1] > lm["nose"][1]
    assert lm["left_ear"][0] > 0.06 and lm["right_ear"][0] < -0.06
    for s in ("left", "right"):
        ankle = jt[J.JOINT_INDEX[f"{s}_ankle"]]
        assert lm[f"{s}_heel"][2] < ankle[2] < lm[f"{s}_foot_index"][2]
        assert lm[f"{s}_heel"][1] < ankle[1]


@pytest.mark.parametrize("yaw", [90.0, -90.0])
def test_a_person_seen_side_on_is_fitted_side_on(free_body, yaw):
    """Started frontal, the fit turned side-on people 3-8 degrees short of the truth, towards the
    camera (the 2-D keypoints hardly change with the heading there): smplify._initial_trans now
    starts them side-on, on the side the nose points to. The start alone is checked: without the
    learned pose prior, which on this random pose trades heading for the pose (-90: 4.0 degrees
    with it; mediapipe's side views of the runner's renders turn less wrong with it, docs/FIT.md)."""
    from dataclasses import replace

    from idol_core.fit.smplify import FitConfig

    from idol_core import quat as Q
    from idol_core.fit.api import fit_image
    from idol_core.fit.synthetic import make_case, random_params

    person = random_params(free_body, np.random.default_rng(1))
    pose = person.full_pose.copy()
    pose[0] = Q.to_axis_angle(Q.from_axis(1, np.radians(yaw)))
    case = make_case(free_body, seed=1, width=480, height=640, params=replace(person, full_pose=pose))
    res = fit_image(case.image, free_body, FitConfig(w_gmm=0.0), focal_px=float(case.k[0, 0]), detection=case.detection,
                    make_crop=False, evaluate=False, clothing=False)

    def heading(world_to_camera, root):  # of the body's forward axis about the camera's vertical, degrees
        r = world_to_camera @ Q.to_matrix(Q.from_axis_angle(root))
        return np.degrees(np.arctan2(r[0, 2], -r[2, 2]))

    err = heading(res.world_to_camera[:3, :3], res.params.full_pose[0]) - heading(case.camera_r, case.params.full_pose[0])
    assert abs((err + 180.0) % 360.0 - 180.0) < 2.5, err  # (started frontal: 3.3 and 5.2 degrees)


@pytest.fixture(scope="module")
def synthetic_fit(free_body):
    from idol_core.fit.api import fit_image
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=3, width=480, height=640, with_hands=True)
    return case, fit_image(case.image, free_body, detection=case.detection)


def test_fit_recovers_synthetic_pose_and_shape(free_body, synthetic_fit):
    from idol_core.fit.synthetic import mpjpe_mm

    case, res = synthetic_fit
    assert mpjpe_mm(free_body, res.params, case.joints) < 70.0
    assert mpjpe_mm(free_body, res.params, case.joints, procrustes=True) < 45.0
    assert res.metrics["mask_iou"] > 0.88 and res.metrics["reproj_px"] < 6.0
    # the focal search's error on one case reaches ~50 % (this one: 60 mm found as ~31 mm; median
    # 11-15 % in benchmarks/fit_camera_bench.py); a focal stuck at the grid's end would fail
    assert abs(res.camera["focal"][0] / case.k[0, 0] - 1.0) < 0.6
    # shape beyond overall size: the fitted rest body is close to the truth once scale is removed
    from idol_core.body.model import BodyModel
    import torch

    m = BodyModel(free_body)
    rest = lambda b: m.rest_shape(torch.as_tensor(np.asarray(b, np.float32))[None])[0][0].numpy()  # noqa: E731
    a, b = rest(res.params.betas), rest(case.params.betas)
    a, b = a - a.mean(0), b - b.mean(0)
    a *= np.sqrt((b ** 2).sum() / (a ** 2).sum())
    zero = rest(np.zeros(1)) - rest(np.zeros(1)).mean(0)
    zero *= np.sqrt((b ** 2).sum() / (zero ** 2).sum())
    assert np.linalg.norm(a - b, axis=1).mean() < np.linalg.norm(zero - b, axis=1).mean()
    assert not res.upper_body_only and res.timings["fit"] < 30


def test_loose_clothes_do_not_inflate_the_body(free_body):
    """A mask dilated by 2 % of the height (loose clothes): the fitted shape's fullness (volume /
    height^3) stays within 20 % of the truth (the old mask-filling fit made it 28 % fuller)."""
    from idol_core.fit.api import fit_image
    from idol_core.fit.synthetic import loose_clothes, make_case, shape_fullness

    case = loose_clothes(make_case(free_body, seed=3, width=480, height=640))
    res = fit_image(case.image, free_body, detection=case.detection, make_crop=False, evaluate=False)
    assert abs(shape_fullness(free_body, res.params) / shape_fullness(free_body, case.params) - 1.0) < 0.2


def test_sphere_proxies_penalise_interpenetration_only(free_body):
    import torch

    from idol_core.body import joints as J
    from idol_core.fit.collision import SphereProxies
    from idol_core.fit.smplify import FitBody, forward_kinematics
    from idol_core.rotations import axis_angle_to_matrix

    sp, fb = SphereProxies(free_body), FitBody(free_body, sil_points=10)
    shoulder = J.JOINT_INDEX["left_shoulder"]

    def pen(z: torch.Tensor) -> torch.Tensor:
        pose = torch.zeros(J.NUM_JOINTS, 3)
        pose = pose.index_put((torch.tensor([shoulder]), torch.tensor([2])), z.reshape(1))
        return sp.penetration(*forward_kinematics(axis_angle_to_matrix(pose), fb.j_rest))

    # T-pose, A-pose, arm hanging at the side: no cost; the arm swung through the torso: a cost
    assert float(pen(torch.tensor(0.0))) == 0.0 and float(pen(torch.tensor(-0.9))) == 0.0
    assert float(pen(torch.tensor(-1.45))) == 0.0
    z = torch.tensor(-2.0, requires_grad=True)
    p = pen(z)
    p.backward()
    assert float(p) > 1e-3 and float(z.grad) < 0  # descent raises z: the arm swings back out


def test_fit_json_roundtrip_and_keys(tmp_path, synthetic_fit):
    from idol_core.fit import load_fit_json, save_fit_json

    _, res = synthetic_fit
    p = save_fit_json(res, tmp_path / "fit.json")
    d = json.loads(p.read_text())
    idol_keys = {"root_pose", "body_pose", "jaw_pose", "leye_pose", "reye_pose", "lhand_pose", "rhand_pose",
                 "expr", "trans", "betas", "camera"}
    assert idol_keys <= set(d) and {"body_model", "warnings", "upper_body_only", "image_size"} <= set(d)
    assert set(d["camera"]) == {"R", "t", "focal", "princpt"}
    assert d["body_model"] == {"name": "free", "num_betas": len(res.params.betas)}
    assert len(d["body_pose"]) == 63 and len(d["lhand_pose"]) == 45 and len(d["expr"]) == 10
    back = load_fit_json(p)
    for k, v in res.params.to_idol_json().items():
        assert np.allclose(back[k], v)
    from idol_core.body.params import BodyParams

    again = BodyParams.from_idol_json(back)
    assert np.allclose(again.full_pose, res.params.full_pose) and np.allclose(again.transl, res.params.transl)
    assert np.allclose(back["camera"]["R"], res.camera["R"]) and np.allclose(back["camera"]["focal"], res.camera["focal"])
    d["body_pose"] = d["body_pose"][:60]
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(FitFileError, match="body_pose"):
        load_fit_json(tmp_path / "bad.json")
    (tmp_path / "bad2.json").write_text("{not json")
    with pytest.raises(FitFileError):
        load_fit_json(tmp_path / "bad2.json")


def test_cli_fit_upper_body_photo(tmp_path, free_body, capsys):
    from idol_core.fit.cli_fit import main

    out = tmp_path / "astro.json"
    rc = main([str(ASTRONAUT), "-o", str(out), "--preview", str(tmp_path / "p.png"), "--crop", str(tmp_path / "c.png")])
    assert rc == 0, capsys.readouterr().err
    d = json.loads(out.read_text())
    assert d["upper_body_only"] is True and any("upper body" in w for w in d["warnings"])
    assert d["image_size"] == [512, 512] and d["metrics"]["mask_iou"] > 0.6
    crop = read_image(tmp_path / "c.png")
    assert crop.rgb.shape == (896, 640, 3) and np.allclose(crop.rgb[5, 5], 1.0, atol=0.02)
    assert read_image(tmp_path / "p.png").rgb.shape[2] == 3


def test_cli_fit_errors(tmp_path, capsys):
    from idol_core.fit.cli_fit import main

    (tmp_path / "x.jpg").write_text("garbage")
    assert main([str(tmp_path / "x.jpg"), "-o", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    write_image(tmp_path / "blank.png", np.full((200, 150, 3), 0.3, np.float32))
    assert main([str(tmp_path / "blank.png"), "-o", str(tmp_path / "o.json")]) == 2
    assert "no person" in capsys.readouterr().err
    assert main([str(ASTRONAUT), "-o", str(tmp_path / "o.json"), "--body", "smplx"]) == 2
    assert "smplx-dir" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()


def test_fit_runs_on_a_user_smplx_file(tmp_path):
    """The same pipeline on an SMPL-X file (synthetic random arrays: checks plumbing, not quality)."""
    from synthetic_smplx import write_synthetic_smplx

    from idol_core.body import load_body
    from idol_core.fit import FitConfig, fit_image, load_fit_json, save_fit_json
    from idol_core.fit.synthetic import make_case

    write_synthetic_smplx(tmp_path / "smplx")
    body = load_body("smplx", tmp_path / "smplx")
    case = make_case(body, seed=0, width=120, height=160)
    res = fit_image(case.image, body, FitConfig(iters=(5, 5, 5)), detection=case.detection, make_crop=False, evaluate=False)
    back = load_fit_json(save_fit_json(res, tmp_path / "f.json"))
    assert back["body_model"]["name"] == body.name and len(back["betas"]) == min(10, body.num_betas)
    assert np.isfinite(back["body_pose"]).all()


def test_detection_person_cut_by_the_frame():
    from idol_core.fit.detect import detect_person
    from idol_core.fit.landmarks import MP_POSE_INDEX

    im = read_image(POSE2SIM)
    det = detect_person(im.rgb[:1000], name="cut")  # the feet are below the frame
    assert det.truncated and any("outside the frame" in w for w in det.warnings)
    assert det.num_people == 2  # the background person, no spurious finds in the tiles
    beyond = det.keypoints[:, 1] > 1000 + 0.01 * 1080 * 1.0 + 10
    assert beyond.any() and (det.keypoints[beyond, 2] == 0.0).all()  # out of frame: not used by the fit
    assert det.keypoints[MP_POSE_INDEX["left_knee"], 2] > 0.5


def test_the_fit_leaves_torch_threads_alone_unless_asked(free_body, monkeypatch):
    """torch's thread count is process-wide: the fit never sets it (from Blender's worker thread
    neither), except on request (fit_image's threads), for its optimisation steps only, restored."""
    import torch

    from idol_core.fit import FitConfig, fit_image
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=0, width=120, height=160)
    calls, real = [], torch.set_num_threads
    monkeypatch.setattr(torch, "set_num_threads", lambda n: (calls.append(n), real(n))[1])
    before = torch.get_num_threads()
    kw = dict(detection=case.detection, make_crop=False, evaluate=False)
    fit_image(case.image, free_body, FitConfig(iters=(5, 5, 5)), **kw)
    assert calls == []
    fit_image(case.image, free_body, FitConfig(iters=(5, 5, 5)), threads=1, **kw)
    assert calls == [1, before, 1, before] and torch.get_num_threads() == before  # body fit, clothing layer


def test_config_overrides_take_numeric_fields_and_name_a_bad_pair():
    """The benchmarks' --fit-set FIELD=NUMBER: numbers for numeric FitConfig fields (ints stay
    ints); anything else is a ValueError naming the pair."""
    from idol_core.fit.smplify import FitConfig, config_overrides

    got = config_overrides(["w_gmm=0", "sil_points=1000", "focal_mm=50"])
    assert got == {"w_gmm": 0.0, "sil_points": 1000, "focal_mm": 50.0} and isinstance(got["sil_points"], int)
    assert FitConfig(**got).sil_points == 1000
    for bad in ("bogus=1", "w_gmm", "w_gmm=x", "iters=3", "sil_points=1.5"):
        with pytest.raises(ValueError, match=bad.split("=")[0]):
            config_overrides([bad])
