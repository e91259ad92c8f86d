"""Which focal the fit uses: EXIF (35 mm equivalent, or focal length + focal-plane resolution),
the user's, the caller's, or an estimate; and that smplx.json says which."""
from __future__ import annotations

import math

import numpy as np
import pytest

from idol_core.fit.camera import choose_focal, focal_from_exif, focal_from_mm, mm_from_focal, vertical_fov_deg
from idol_core.io.images import LoadedImage, read_image


def _jpeg_with_exif(path, width, height, **tags):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(width, height, 3, oiio.UINT8)
    for tag, value in tags.items():
        spec.attribute(f"Exif:{tag}", value)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.zeros((height, width, 3), np.uint8))
    out.close()
    return path


def test_exif_35mm_equivalent_is_read_from_the_file(tmp_path):
    im = read_image(_jpeg_with_exif(tmp_path / "a.jpg", 300, 400, FocalLengthIn35mmFilm=26))
    assert im.meta["exif_camera"]["FocalLengthIn35mmFilm"] == 26
    choice = focal_from_exif(im.meta["exif_camera"], 300, 400)
    assert choice.source == "exif:FocalLengthIn35mmFilm"
    assert choice.focal_px == pytest.approx(26 * 500 / 43.27)  # on the diagonal (500 px)
    assert mm_from_focal(choice.focal_px, 300, 400) == pytest.approx(26)


def test_exif_focal_length_with_the_sensor_resolution(tmp_path):
    # A 4.25 mm lens on a sensor of 1000 px per mm: 4250 px at the sensor's 4000 px width.
    tags = dict(FocalLength=4.25, FocalPlaneXResolution=1000.0, FocalPlaneResolutionUnit=4, PixelXDimension=4000,
                PixelYDimension=3000)
    im = read_image(_jpeg_with_exif(tmp_path / "b.jpg", 400, 300, **tags))
    choice = focal_from_exif(im.meta["exif_camera"], 400, 300)
    assert choice.source == "exif:FocalLength"
    assert choice.focal_px == pytest.approx(425.0)  # the file is the sensor image at 1/10
    inch = dict(tags, FocalPlaneXResolution=25400.0, FocalPlaneResolutionUnit=2)  # the same sensor, per inch
    assert focal_from_exif(inch, 400, 300).focal_px == pytest.approx(425.0)


def test_implausible_or_missing_exif_is_ignored():
    assert focal_from_exif({}, 640, 480) is None
    assert focal_from_exif({"FocalLengthIn35mmFilm": 3000.0}, 640, 480) is None  # a 3 m lens: garbage
    assert focal_from_exif({"FocalLength": 4.0}, 640, 480) is None  # no sensor size


def test_precedence_given_user_exif_estimated():
    exif = {"FocalLengthIn35mmFilm": 28.0}
    assert choose_focal(640, 480, exif, focal_px=500.0).source == "given"
    user = choose_focal(640, 480, exif, focal_mm=50.0)
    assert user.source == "user" and user.focal_px == pytest.approx(focal_from_mm(50.0, 640, 480))
    assert choose_focal(640, 480, exif).source == "exif:FocalLengthIn35mmFilm"
    assert choose_focal(640, 480, {}).focal_px is None and choose_focal(640, 480, {}).source == "estimated"
    assert vertical_fov_deg(240.0, 480) == pytest.approx(90.0)


def test_the_fit_uses_the_exif_focal_and_smplx_json_says_so(free_body):
    from idol_core.fit.api import fit_image, fit_to_json
    from idol_core.fit.smplify import FitConfig
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=3, width=360, height=480)
    f_true = float(case.k[0, 0])
    f35 = mm_from_focal(f_true, 360, 480)
    image = LoadedImage(rgb=case.image, alpha=None, path="exif.jpg", meta={"exif_camera": {"FocalLengthIn35mmFilm": f35}})
    cfg = FitConfig(iters=(5, 5, 5))
    res = fit_image(image, free_body, cfg, detection=case.detection, make_crop=False, evaluate=False, clothing=False)
    assert res.focal_source == "exif:FocalLengthIn35mmFilm"
    assert res.camera["focal"][0] == pytest.approx(f_true, rel=1e-6)  # fixed, not re-estimated
    info = fit_to_json(res)["camera_info"]
    assert info["focal_source"] == "exif:FocalLengthIn35mmFilm" and info["mm_35mm_equivalent"] == pytest.approx(f35, abs=0.01)
    assert info["vertical_fov_deg"] == pytest.approx(math.degrees(2 * math.atan(240 / f_true)), abs=0.01)
    plain = fit_image(case.image, free_body, cfg, detection=case.detection, make_crop=False, evaluate=False,
                      clothing=False)
    assert plain.focal_source == "estimated"


def test_preview_side_view_shows_the_body_and_the_camera(free_body):
    from idol_core.fit.api import fit_image, preview_image
    from idol_core.fit.smplify import FitConfig
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=4, width=300, height=400)
    res = fit_image(case.image, free_body, FitConfig(iters=(5, 5, 5)), detection=case.detection, make_crop=False,
                    evaluate=False, clothing=False)
    front = preview_image(res, free_body, case.image)
    both = preview_image(res, free_body, case.image, side_view=True)
    assert both.shape[0] == front.shape[0] and both.shape[1] > front.shape[1]
    side = both[:, front.shape[1]:]
    background = np.all(np.abs(side - 0.18) < 1e-3, axis=-1)
    assert 0.005 < (~background).mean() < 0.5  # the body, the camera and its lines, on the grey


def test_rotate_world_turns_every_vertex_and_tilt_angles(free_body):
    from idol_core.body.params import body_vertices
    from idol_core import quat as Q
    from idol_core.fit.gravity import rotate_world, tilt_angles_deg
    from idol_core.fit.smplify import CAM_R
    from idol_core.fit.synthetic import make_case

    params = make_case(free_body, seed=1, width=200, height=300).params
    r_g = Q.to_matrix(Q.from_axis_angle(0.4 * np.array([1.0, 0.0, 0.3]) / np.hypot(1.0, 0.3)))
    v0, _ = body_vertices(free_body, params)
    v1, _ = body_vertices(free_body, rotate_world(free_body, params, r_g))
    assert np.abs(v1 - v0 @ r_g.T).max() < 1e-6
    pitch = np.radians(10.0)  # the level camera turned to look down by 10 degrees
    look_down = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]]) @ CAM_R
    assert tilt_angles_deg(look_down)[0] == pytest.approx(10.0, abs=1e-6)
    assert tilt_angles_deg(CAM_R) == (pytest.approx(0.0), pytest.approx(0.0))


def test_gravity_step_finds_a_camera_looking_down(free_body):
    """A person photographed from 20 degrees above: the level-camera fit leans the body back;
    the gravity step gives most of that tilt to the camera (the image is unchanged)."""
    from idol_core.fit.api import fit_image, fit_to_json
    from idol_core.fit.gravity import tilt_angles_deg
    from idol_core.fit.smplify import FitConfig
    from idol_core.fit.synthetic import make_case, root_angle_deg

    case = next(c for c in (make_case(free_body, seed=s, width=360, height=480, pitch_deg=25.0) for s in range(20))
                if tilt_angles_deg(c.camera_r)[0] > 15.0)
    cfg = FitConfig(iters=(20, 30, 20))
    kw = dict(detection=case.detection, make_crop=False, evaluate=False, clothing=False)
    level = fit_image(case.image, free_body, cfg, gravity=False, **kw)
    upright = fit_image(case.image, free_body, cfg, **kw)
    true_pitch = tilt_angles_deg(case.camera_r)[0]
    found = fit_to_json(upright)["camera_info"]["pitch_deg"]
    assert found > 0 and abs(found - true_pitch) < 0.5 * true_pitch  # the level camera's error is true_pitch
    # the torso's metric depth no longer leans the level fit (landmarks.BONE_DEPTH): 22.7 -> 18.3 deg here
    assert root_angle_deg(upright.params, case.params) < root_angle_deg(level.params, case.params) - 3.0
    np.testing.assert_allclose(upright.camera["R"] @ upright.camera["R"].T, np.eye(3), atol=1e-9)


def test_profile_minimum_is_the_parabola_vertex_inside_the_grid():
    from idol_core.fit.smplify import profile_minimum

    mm = np.array([20.0, 27.0, 36.0, 48.0, 64.0])
    energy = (np.log(mm) - np.log(31.0)) ** 2  # a parabola in log-focal, minimum at 31 mm
    assert profile_minimum(mm, energy) == pytest.approx(31.0, rel=1e-6)
    assert profile_minimum(mm, -np.log(mm)) == 64.0  # falling to the end: the grid's end, no extrapolation
    assert profile_minimum(mm, energy, reach=1) == pytest.approx(31.0, rel=1e-6)
    noisy = energy + np.array([0.0, 0.0, 0.02, -0.01, 0.0])  # one candidate in its own local minimum
    assert abs(profile_minimum(mm, noisy) / 31.0 - 1.0) < 0.1


def test_the_batched_body_and_silhouette_equal_one_body_at_a_time(free_body):
    """The focal search poses K candidate bodies at once: the same numbers as K single calls."""
    import torch

    from idol_core.fit.silhouette import SilhouetteTarget
    from idol_core.fit.smplify import FitBody

    fb = FitBody(free_body, sil_points=300)
    g = torch.Generator().manual_seed(0)
    betas = torch.randn(3, fb.num_betas, generator=g) * fb.beta_scale
    pose = 0.3 * torch.randn(3, 55, 3, generator=g)
    trans = torch.randn(3, 3, generator=g) + torch.tensor([0.0, 0.0, -3.0])
    batched = fb.forward(betas, pose, trans, silhouette=True)
    mask = np.zeros((200, 150), np.float32)
    mask[40:170, 50:100] = 1.0
    uv = batched[2][..., :2] / batched[2][..., 2:].abs() * -100.0 + torch.tensor([75.0, 100.0])
    out_b, cover_b = SilhouetteTarget(mask, 64).distances(uv)
    for k in range(3):
        single = fb.forward(betas[k], pose[k], trans[k], silhouette=True)
        for a, b in zip(batched, single):
            torch.testing.assert_close(a[k], b, rtol=1e-5, atol=1e-6)
        out_1, cover_1 = SilhouetteTarget(mask, 64).distances(uv[k])
        torch.testing.assert_close(out_b[k], out_1)
        torch.testing.assert_close(cover_b[k], cover_1)


def test_the_focal_search_finds_a_wide_camera_that_the_prior_misses(free_body):
    """A person photographed with a 24 mm-equivalent lens (a phone's main camera), no EXIF: the
    single fit stays near its 50 mm prior; the focal search lands within 30 % and says so in
    smplx.json (the final energy per candidate)."""
    from dataclasses import replace

    from idol_core.fit.api import fit_image, fit_to_json
    from idol_core.fit.smplify import FitConfig
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=7, width=360, height=480, vfov_deg=(68.0, 68.0))
    f_true = float(case.k[0, 0])
    assert mm_from_focal(f_true, 360, 480) == pytest.approx(25.5, abs=0.5)
    kw = dict(detection=case.detection, make_crop=False, evaluate=False, clothing=False)
    searched = fit_image(case.image, free_body, FitConfig(), **kw)
    single = fit_image(case.image, free_body, replace(FitConfig(), focal_search_mm=()), **kw)
    assert abs(single.camera["focal"][0] / f_true - 1.0) > 0.5
    assert abs(searched.camera["focal"][0] / f_true - 1.0) < 0.3
    info = fit_to_json(searched)["camera_info"]
    assert info["focal_source"] == "estimated" and len(info["focal_search"]["energy"]) == len(FitConfig().focal_search_mm)
    assert "focal_search" not in fit_to_json(single)["camera_info"]


def test_a_clips_focal_is_the_minimum_of_its_frames_summed_energy_profiles(free_body):
    from idol_core.fit.smplify import FitBody, FitConfig, Observation, profile_minimum
    from idol_core.fit.synthetic import make_case
    from idol_core.fit.temporal import fit_clip_shape

    cases = [make_case(free_body, seed=s, width=300, height=400, vfov_deg=(50.0, 50.0)) for s in (11, 12)]
    obs = [Observation(keypoints=c.detection.keypoints, mask=c.detection.mask, image_size=c.detection.image_size,
                       world=c.detection.world) for c in cases]
    cfg = FitConfig(iters=(10, 15, 15))
    fb = FitBody(free_body, cfg.num_betas, cfg.sil_points, cfg.seed)
    shape = fit_clip_shape(fb, obs, cfg)
    from idol_core.fit.smplify import fit_smplify

    profiles = [fit_smplify(fb, o, cfg).focal_profile for o in obs]  # deterministic: the same profiles again
    summed = np.sum([p["energy"] for p in profiles], 0)
    assert shape.focal == pytest.approx(focal_from_mm(profile_minimum(np.array(profiles[0]["mm"]), summed), 300, 400))
    assert len(shape.per_frame_focal) == 2
    fixed = fit_clip_shape(fb, obs, cfg, focal_px=500.0)
    assert fixed.focal == pytest.approx(500.0)
