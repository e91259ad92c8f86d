"""Extra photos of the same person (issue 16): the joint fit (fit/multi.py, smplify.fit_smplify_joint),
the multi-photo colour blend (avatar/multiview.py), the avatar's record of its photos
(avatar/sources.py) and `idol reconstruct --extra`."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from idol_core.body import joints as J
from idol_core.body.params import BodyParams

ROOT = Path(__file__).resolve().parents[1]
FRONT = ROOT / "examples" / "photos" / "pose2sim_cam01_frame000.jpg"
BACK = ROOT / "examples" / "photos" / "pose2sim_cam03_frame000.jpg"


# ------------------------------------------------------------------ joint fit
def test_joint_fit_shares_the_shape_and_keeps_each_photos_pose(free_body):
    from idol_core.fit.smplify import FitBody, FitConfig, Observation, fit_smplify, fit_smplify_joint
    from idol_core.fit.synthetic import make_case, mpjpe_mm, random_params

    person = random_params(free_body, np.random.default_rng(7))
    poses = [random_params(free_body, np.random.default_rng(s)).full_pose for s in (11, 12)]
    poses[1][0] = [0.0, np.pi, 0.0]  # the second photo: from behind
    cases = [make_case(free_body, seed=s, width=360, height=480, params=replace(person, full_pose=p))
             for s, p in zip((1, 2), poses)]
    obs = [Observation(keypoints=c.detection.keypoints, mask=c.detection.mask, image_size=c.detection.image_size,
                       world=c.detection.world) for c in cases]
    cfg = FitConfig()
    fb = FitBody(free_body, cfg.num_betas, cfg.sil_points, cfg.seed)
    focals = [float(c.k[0, 0]) for c in cases]
    singles = [fit_smplify(fb, o, cfg, f) for o, f in zip(obs, focals)]
    outs = fit_smplify_joint(fb, obs, [(s.full_pose, s.betas, s.trans) for s in singles], focals, cfg, iters=20)
    assert np.array_equal(outs[0].betas, outs[1].betas)  # one shape
    assert not np.allclose(outs[0].full_pose, outs[1].full_pose)  # a pose each
    as_params = lambda o: BodyParams(full_pose=o.full_pose, betas=o.betas, transl=o.trans, expression=np.zeros(10))  # noqa: E731
    for i, (o, c) in enumerate(zip(outs, cases)):
        own = mpjpe_mm(free_body, as_params(o), c.joints, procrustes=True)
        other = mpjpe_mm(free_body, replace(as_params(o), full_pose=outs[1 - i].full_pose), c.joints, procrustes=True)
        assert own < 60.0 and own < other, (i, own, other)
        assert o.focal == focals[i]
    # the orientation stays each photo's own (the back photo's body faces away from its camera)
    assert abs(abs(outs[1].full_pose[0, 1]) - np.pi) < 0.5 or np.linalg.norm(outs[1].full_pose[0]) > 2.5


def test_same_person_check(free_body):
    from idol_core.errors import IdolError
    from idol_core.fit.multi import MAX_STATURE_RATIO, PhotoMismatchError, body_measures, check_same_person

    s = free_body.num_betas
    a, b = np.zeros(s), np.zeros(s)
    assert check_same_person(free_body, [a, b], ["f.jpg", "b.jpg"])["stature_ratio"] == 1.0
    big = np.zeros(s)
    big[0] = 5.0 * (free_body.shape_std[0] if free_body.shape_std is not None else 1.0)
    r = body_measures(free_body, big)["stature"] / body_measures(free_body, a)["stature"]
    assert max(r, 1 / r) > MAX_STATURE_RATIO  # the shape used below is a different person
    with pytest.raises(PhotoMismatchError) as e:
        check_same_person(free_body, [a, big], ["f.jpg", "b.jpg"])
    assert isinstance(e.value, IdolError) and "b.jpg" in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------------ colour blend
@dataclass
class _Fit:
    params: BodyParams
    intrinsics: np.ndarray
    world_to_camera: np.ndarray
    mask: np.ndarray


def _two_cameras(body):
    from idol_core.data.cameras import look_at_opencv

    k = np.array([[500.0, 0, 200], [0, 500.0, 300], [0, 0, 1]])
    params = BodyParams(full_pose=np.zeros((J.NUM_JOINTS, 3)), betas=np.zeros(10), transl=np.zeros(3),
                        expression=np.zeros(10))
    target = np.array([0.0, -0.3, 0.0])
    mask = np.ones((600, 400), np.float32)
    return [_Fit(params, k, look_at_opencv(target + [0, 0, z], target), mask) for z in (3.5, -3.5)]


def test_a_gaussian_seen_only_by_the_back_photo_takes_its_colour(free_body):
    from idol_core.avatar.complete import PARTS, part_labels
    from idol_core.avatar.multiview import multi_photo_prior
    from idol_core.body.sampling import sample_surface_by_uv, vertex_normals
    from idol_core.skinning import weight_volume_for

    samples = sample_surface_by_uv(free_body, 4000, 0)
    fits = _two_cameras(free_body)
    red, blue = np.zeros((600, 400, 3)), np.zeros((600, 400, 3))
    red[..., 0], blue[..., 2] = 0.9, 0.8
    mp = multi_photo_prior(free_body, samples, fits, [red, blue], weight_volume_for(free_body))
    n = samples.interpolate(vertex_normals(free_body.v_template, free_body.faces), free_body.faces)
    torso = part_labels(mp.color_prior.weights) == PARTS.index("torso")
    back, front = torso & (n[:, 2] < -0.8), torso & (n[:, 2] > 0.8)
    prior = mp.color_prior.prior
    assert back.sum() > 50 and front.sum() > 50
    np.testing.assert_allclose(prior[back, :3], np.tile([0, 0, 0.8], (back.sum(), 1)), atol=0.02)
    np.testing.assert_allclose(prior[front, :3], np.tile([0.9, 0, 0], (front.sum(), 1)), atol=0.02)
    assert (prior[back | front, 3] == 1).all()
    assert mp.share[1, back].min() > 0.99 and mp.share[0, front].min() > 0.99
    assert mp.color_prior.reference_share[back].max() < 0.01  # the back's discs get the completion's floor


def test_blend_weights_are_continuous_across_the_seam():
    from idol_core.avatar.baseline import FACING_COS
    from idol_core.avatar.multiview import PhotoSight, blend_weights, mask_interior
    from idol_core.avatar.complete import GRAZING_COS

    cos = np.linspace(-1.0, 1.0, 4001)  # a ring of points round the body, front camera cos, back camera -cos

    def sight(c, res=1.0):
        vis = c > FACING_COS
        t = np.clip((c - GRAZING_COS[0]) / (GRAZING_COS[1] - GRAZING_COS[0]), 0, 1)
        return PhotoSight(colors=np.zeros((len(c), 3)), visible=vis, confidence=vis * t * t * (3 - 2 * t), cos=c,
                          px_per_m=np.full(len(c), res), interior=np.ones(len(c)))

    w = blend_weights([sight(cos), sight(-cos)])
    assert np.abs(np.diff(w, axis=1)).max() < 0.01  # no step anywhere, the visibility limit included
    assert w[0, np.searchsorted(cos, FACING_COS) + 1] < 1e-4
    assert w[0, -1] == pytest.approx(1.0) and w[1, -1] == 0.0
    # the colour a seen point gets moves smoothly from one photo to the other where both see it
    w2 = blend_weights([sight(np.full(5, 0.7), 2.0), sight(np.full(5, 0.7), 1.0)])
    np.testing.assert_allclose(w2[0] / w2.sum(0), 2 / 3)  # a photo with twice the pixels per metre: twice the say
    m = np.zeros((800, 800), np.float32)
    m[100:700, 100:700] = 1  # a 600 px tall person: the edge ramp spans 0.8 % of it, ~5 px
    inner = mask_interior(m)
    assert inner[0, 0] == 0 and inner[100, 400] == 0 and inner[400, 400] == 1
    assert np.abs(np.diff(inner[400])).max() < 0.35


# ------------------------------------------------------------------ the avatar's record of its photos
def test_source_photos_round_trip_and_older_files(free_body, tmp_path):
    from idol_core.avatar.avatar import AvatarFileError, load_avatar, save_avatar
    from idol_core.avatar.build import build_avatar
    from idol_core.avatar.sources import SourcePhoto, file_sha256, photo_record, source_photos
    from idol_core.body.sampling import sample_surface_by_uv

    samples = sample_surface_by_uv(free_body, 1000, 0)
    av = build_avatar(free_body, samples, colors=np.full((1000, 3), 0.5), betas=np.zeros(10))
    av.meta = {"source_image": FRONT.name, "source_photos": [photo_record(FRONT, "front"), photo_record(BACK, "extra")]}
    save_avatar(tmp_path / "a.npz", av)
    got = source_photos(load_avatar(tmp_path / "a.npz").meta)
    assert got == [SourcePhoto(FRONT.name, file_sha256(FRONT), "front"), SourcePhoto(BACK.name, file_sha256(BACK), "extra")]
    av.meta = {"source_image": "old.jpg"}  # an avatar written before issue 16
    save_avatar(tmp_path / "old.npz", av)
    assert source_photos(load_avatar(tmp_path / "old.npz").meta) == [SourcePhoto("old.jpg", None, "front")]
    av.meta = {"source_photos": [{"name": "x.jpg", "sha256": "zz", "role": "front"}]}
    save_avatar(tmp_path / "bad.npz", av)
    with pytest.raises(AvatarFileError, match="source_photos"):
        load_avatar(tmp_path / "bad.npz")


# ------------------------------------------------------------------ the CLI
def test_reconstruct_with_an_extra_photo(tmp_path):
    from idol_core.avatar.avatar import load_avatar
    from idol_core.avatar.sources import file_sha256, source_photos
    from idol_core.cli import main

    out = tmp_path / "out"
    assert main(["reconstruct", str(FRONT), "--extra", str(BACK), "-o", str(out), "--num-gaussians", "3000"]) == 0
    sources = source_photos(load_avatar(out / "avatar.npz").meta)
    assert [(s.name, s.sha256, s.role) for s in sources] == [
        (FRONT.name, file_sha256(FRONT), "front"), (BACK.name, file_sha256(BACK), "extra")]
    report = json.loads((out / "report.json").read_text())
    assert [p["name"] for p in report["photos"]] == [FRONT.name, BACK.name]
    back = report["photos"][1]
    assert {"read", "detect", "fit", "joint_fit", "clothing", "colour"} <= set(back["seconds"])
    assert back["colour_share"] > 0.2  # the back photo colours a good part of the avatar
    assert report["same_person"]["stature_ratio"] < 1.15
    from idol_core.io.images import read_image

    h, w = read_image(out / "preview.png").rgb.shape[:2]  # crop + 3 renders (w ~ 2.9 h), then the back photo's crop
    assert h == 896 and w > 3.4 * h


@pytest.mark.parametrize("case", ["no_person", "unreadable", "too_many"])
def test_bad_extra_photo_is_one_line_and_writes_nothing(case, tmp_path):
    import cv2

    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 320, 3), 255, np.uint8))
    junk = tmp_path / "junk.jpg"
    junk.write_text("not a photo")
    extras = {"no_person": [blank], "unreadable": [junk], "too_many": [BACK] * 9}[case]
    out = tmp_path / "out"
    args = [a for x in extras for a in ("--extra", str(x))]
    r = subprocess.run([sys.executable, "-m", "idol_core.cli", "reconstruct", str(FRONT), *args, "-o", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    errors = [line for line in r.stderr.strip().splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in r.stderr
    assert {"no_person": "extra photo 1 (blank.png)", "unreadable": "extra photo 1",
            "too_many": "at most 8 extra photos"}[case] in errors[0]
    assert not out.exists()
