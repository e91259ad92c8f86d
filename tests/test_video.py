"""idol motion (issue #18): video decoding, tracking, the temporal fit, smoothing, gap
flags, the JSON round trip through the motion reader and the CLI's one-line errors.
Small synthetic clips rendered here (256 px, a handful of frames)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from idol_core import quat as Q
from idol_core.video import VideoError, probe_video, read_frames, write_video
from idol_core.video.smooth import continuous, fill_gaps, mean_acceleration, smooth_rotations

ROOT = Path(__file__).resolve().parents[1]


def _grey_clip(path, n=20, fps=10.0, size=(48, 64)):
    return write_video(path, [np.full((size[1], size[0], 3), 10 * i, np.uint8) for i in range(n)], fps)


def test_decode_rate_and_range(tmp_path):
    clip = _grey_clip(tmp_path / "grey.mp4")
    info = probe_video(clip)
    assert (info.width, info.height, info.fps) == (48, 64, 10.0) and abs(info.duration - 2.0) < 1e-6
    frames = list(read_frames(clip))
    assert [round(f.rgb.mean() / 10) for f in frames] == list(range(20))
    half = list(read_frames(clip, fps=5, start=0.5, end=1.5))  # every other frame from 0.5 s
    assert [f.index for f in half] == list(range(5)) and [round(f.rgb.mean() / 10) for f in half] == [5, 7, 9, 11, 13]
    double = list(read_frames(clip, fps=20))
    assert len(double) == 40 and round(double[3].rgb.mean() / 10) == 1  # nearest earlier frame


@pytest.mark.parametrize("case", ["text", "image", "missing", "folder", "audio_only"])
def test_unreadable_videos_are_one_line_errors(tmp_path, case):
    if case == "text":
        p = tmp_path / "x.mp4"
        p.write_text("not a video")
    elif case == "image":
        p = ROOT / "examples/photos/opencv_messi5.jpg"
    elif case == "missing":
        p = tmp_path / "none.mp4"
    elif case == "folder":
        p = tmp_path
    else:
        import av

        p = tmp_path / "a.wav"
        with av.open(str(p), "w") as out:
            s = out.add_stream("pcm_s16le", rate=8000)
            frame = av.AudioFrame.from_ndarray(np.zeros((1, 800), np.int16), format="s16", layout="mono")
            frame.sample_rate = 8000
            for pk in s.encode(frame):
                out.mux(pk)
            for pk in s.encode():
                out.mux(pk)
    with pytest.raises(VideoError) as e:
        probe_video(p)
    assert "\n" not in str(e.value) and p.name in str(e.value)


def test_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 100)
    grey = _grey_clip(tmp_path / "grey.mp4", n=4)
    for args, text in (([str(bad)], "not a readable video"), ([str(grey)], "no person found"),
                       ([str(grey), "--start", "2", "--end", "1"], "must be after --start"),
                       ([str(grey), "--fps", "0"], "out of range")):
        r = subprocess.run([sys.executable, "-m", "idol_core.cli", "motion", *args, "-o", str(tmp_path / "m.json")],
                           capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and text in lines[0], r.stderr
        assert not (tmp_path / "m.json").exists()


def test_smoothing_reduces_jitter_and_keeps_a_steady_rotation():
    rng = np.random.default_rng(0)
    t = np.arange(90) / 30.0
    truth = Q.from_axis_angle(np.stack([np.sin(2 * t), 0.5 * np.cos(t), 0.2 * t], -1))[:, None]  # [T, 1, 4]
    noisy = Q.mul(truth, Q.from_axis_angle(rng.normal(0, 0.05, (90, 1, 3))))
    noisy[::7] *= -1  # sign flips must not matter
    smooth = smooth_rotations(noisy, 1.5)

    def err(q):
        return float(np.degrees(Q.angle(Q.mul(Q.conj(truth), q))).mean())

    def jitter(q):
        v = Q.to_axis_angle(Q.mul(Q.conj(continuous(q)[:-1]), continuous(q)[1:]))
        return float(np.linalg.norm(np.diff(v, axis=0), axis=-1).mean())

    assert err(smooth) < 0.5 * err(noisy)
    assert jitter(smooth) < 0.25 * jitter(noisy)
    steady = np.repeat(Q.from_axis_angle(np.array([[0.3, -1.0, 0.2]]))[None], 30, 0)
    assert np.allclose(np.abs(np.sum(smooth_rotations(steady, 2.0) * steady, -1)), 1.0, atol=1e-12)
    pos = np.cumsum(rng.normal(0, 0.01, (60, 2, 3)), 0)
    assert mean_acceleration(pos, 30) > 0
    from idol_core.video.smooth import gaussian_filter

    short = rng.normal(size=(4, 3))  # a window wider than the clip
    assert np.allclose(gaussian_filter(short, 3.0).mean(0), short.mean(0), atol=0.3) and gaussian_filter(short, 3.0).shape == (4, 3)


def _walking_legs(n=40):
    """Image keypoints [T, 33, 3] of a person seen side-on (100 px tall): the left foot planted
    for the first half while the right one swings past it, then the other way round."""
    from idol_core.fit.landmarks import MP_POSE_INDEX

    kp = np.zeros((n, 33, 3))
    kp[:, :, 2] = 0.9
    kp[:, :, 1] = np.linspace(100, 200, 33)  # a 100 px tall person
    t = np.arange(n)
    left_x = np.where(t < n // 2, 100.0, 100.0 + 3.0 * (t - n // 2))  # planted, then moving at 3 px a frame
    right_x = np.where(t < n // 2, 70.0 + 3.0 * t, 70.0 + 3.0 * (n // 2))
    for side, x in (("left", left_x), ("right", right_x)):
        for part, dy in (("hip", 50.0), ("knee", 75.0), ("ankle", 96.0), ("heel", 98.0), ("foot_index", 100.0)):
            kp[:, MP_POSE_INDEX[f"{side}_{part}"], 0] = x if part != "hip" else 85.0 + (10.0 if side == "left" else -10.0)
            kp[:, MP_POSE_INDEX[f"{side}_{part}"], 1] = 100.0 + dy
    return kp


def test_consistent_legs_undoes_a_swap_of_the_legs():
    from idol_core.fit.landmarks import MP_POSE_INDEX
    from idol_core.video.track import LEG_LEFT, LEG_RIGHT, FrameDetection, consistent_legs

    kp = _walking_legs()
    dets = [FrameDetection(k.copy(), k.copy(), np.zeros(4), "tracked", 0.9) for k in kp]
    same, n = consistent_legs(dets)
    assert n == 0 and all(np.array_equal(a.keypoints, b.keypoints) for a, b in zip(same, dets))
    wrong = [FrameDetection(d.keypoints.copy(), d.world.copy(), d.box, d.status, d.quality) for d in dets]
    for t in range(5, 9):  # mediapipe reads four frames the other way round (the feet 45-57 px apart)
        for k in (wrong[t].keypoints, wrong[t].world):
            k[list(LEG_LEFT + LEG_RIGHT)] = k[list(LEG_RIGHT + LEG_LEFT)]
    wrong[20] = FrameDetection(np.zeros((33, 3)), np.zeros((33, 3)), np.zeros(4), "lost", 0.0)
    fixed, n = consistent_legs(wrong)
    assert n == 4
    ankle = MP_POSE_INDEX["left_ankle"]
    for t in range(len(kp)):
        if t != 20:
            assert np.array_equal(fixed[t].keypoints, kp[t]) and fixed[t].world[ankle, 0] == kp[t, ankle, 0]


def test_video_contacts_read_planted_feet_from_the_image():
    """The fitted left ankle slides (0.6 m/s: the fit got the leg's pose wrong, as seen side-on)
    where the image shows the foot still for the first half: that is a contact, the swinging
    foot is not."""
    from idol_core.body import joints as J
    from idol_core.fit.smplify import CAM_R
    from idol_core.video.motion import VideoMotionOptions, video_contacts

    n, fps, focal = 40, 30.0, 500.0
    kp = _walking_legs(n)
    pos = np.zeros((n, 55, 3))
    pos[:, :, 2] = -5.0  # 5 m in front of the camera (CAM_R: the camera looks along -z)
    for side in ("left", "right"):
        x = (kp[:, 27 if side == "left" else 28, 0] - 85.0) * 5.0 / focal
        pos[:, J.JOINT_INDEX[f"{side}_ankle"], 0] = x
    pos[:, J.JOINT_INDEX["left_ankle"], 0] += 0.6 * np.arange(n) / fps
    opt = VideoMotionOptions()
    from_3d = video_contacts(pos, CAM_R, fps, opt)
    from_image = video_contacts(pos, CAM_R, fps, opt, kp, focal)
    assert from_image["left"][: n // 2 - 3].all() and not from_image["left"][n // 2 + 6:].any()
    assert not from_image["right"][: n // 2 - 6].any()
    assert from_3d["left"][: n // 2 - 3].mean() < 0.5  # the 3-D path alone misses it
    for visibility in (0.0, 0.2):  # no landmark in the frame, or the foot hidden: the 3-D paths decide
        hidden = kp.copy()
        hidden[:, :, 2] = visibility
        for side in ("left", "right"):
            assert np.array_equal(video_contacts(pos, CAM_R, fps, opt, hidden, focal)[side], from_3d[side])


def test_fill_gaps_interpolates_and_holds():
    q = Q.from_axis_angle(np.array([[[0.0, 0.0, 0.0]], [[9, 9, 9]], [[9, 9, 9]], [[0.0, 0.9, 0.0]], [[9, 9, 9]]]))
    p = np.array([[0.0, 0, 0], [9, 9, 9], [9, 9, 9], [3.0, 0, 0], [9, 9, 9]])
    valid = np.array([True, False, False, True, False])
    fq, fp = fill_gaps(q, p, valid)
    assert np.allclose(Q.to_axis_angle(fq[1, 0]), [0, 0.3, 0], atol=1e-9) and np.allclose(fp[2], [2, 0, 0])
    assert np.allclose(fq[4], fq[3]) and np.allclose(fp[4], fp[3])


def _two_people_frame(body, size=256):
    """Two standing bodies, the left one nearer (larger)."""
    from idol_core.body.params import BodyParams, body_vertices
    from idol_core.fit import render
    from idol_core.fit.camera import focal_from_mm
    from idol_core.fit.smplify import CAM_R

    k = render.intrinsics(focal_from_mm(35.0, size, size), (size / 2, size / 2))
    img = np.full((size, size, 3), 0.5, np.float32)
    pose = np.zeros((55, 3))
    pose[16, 2], pose[17, 2] = -1.1, 1.1  # arms down
    for x, z in ((0.9, -7.0), (-0.6, -4.0)):  # the far one first (painter's order)
        v, _ = body_vertices(body, BodyParams(full_pose=pose, betas=np.zeros(10), transl=np.array([x, -0.3, z]),
                                              expression=np.zeros(10)))
        img = render.render_overlay(img, v @ CAM_R.T, body.faces, k, max_side=size, opacity=1.0)
    return (img * 255 + 0.5).astype(np.uint8)


def test_person_selection(free_body):
    from idol_core.video.track import PersonTracker, find_people

    frame = _two_people_frame(free_body)
    people = find_people(frame)
    assert len(people) == 2
    xs = [float(r.landmarks[:, 0].mean()) for r in people]
    assert xs[0] < 0.5 < xs[1]  # the largest (nearer, left) first
    second = PersonTracker(person=1)
    det = second.step(frame)
    assert det.status != "lost" and det.keypoints[:, 0].mean() > 128 and second.num_people == 2
    again = second.step(frame)  # tracked by its ROI, the same identity
    assert again.keypoints[:, 0].mean() > 128 and not again.redetected
    with pytest.raises(VideoError, match="only 2 people"):
        PersonTracker(person=3).step(frame)


@pytest.fixture(scope="module")
def fitted_clip(free_body, tmp_path_factory):
    """8 frames (256 px, 10 fps) of CMU 01_01 on a shaped free body; frames 3 and 4 blank
    (the person lost)."""
    from idol_core.motion import read_motion, retarget
    from idol_core.motion.smplx_rig import rest_joints_of
    from idol_core.video import VideoMotionOptions, extract_motion
    from idol_core.video.synthetic import place_motion, render_clip

    body = free_body
    betas = np.linspace(-0.5, 0.5, 10) * body.shape_std[:10]
    res = retarget(read_motion(ROOT / "examples/motion/cmu_01_01.bvh"), body, fps=10, betas=betas)
    fp, tr = place_motion(res.full_pose()[60:68], res.params["transl"][60:68], rest_joints_of(body, betas), 70.0, 4.0, 1.3)
    clip = render_clip(body, fp, tr, betas, 10.0, (256, 256))
    frames = list(clip.frames)
    frames[3] = frames[4] = np.full_like(frames[0], 128)
    tmp = tmp_path_factory.mktemp("video")
    video = write_video(tmp / "walk.mp4", frames, 10.0)
    m = extract_motion(video, body, VideoMotionOptions(shape_frames=1, focal_mm=35.0))
    return m, clip, video, tmp


def test_temporal_fit_recovers_the_pose(fitted_clip, free_body):
    from idol_core.fit.smplify import CAM_R
    from idol_core.video import joint_positions

    m, clip, _, _ = fitted_clip
    assert m.num_frames == 8 and m.full_pose.shape == (8, 55, 3) and m.transl.shape == (8, 3)
    est = joint_positions(m, free_body) @ m.camera["R"].T @ CAM_R  # seen from the clip's level camera
    gt = clip.joints
    seen = [0, 1, 2, 5, 6, 7]
    mpjpe = 1000 * np.linalg.norm((est[seen, :22] - est[seen, :1]) - (gt[seen, :22] - gt[seen, :1]), axis=-1).mean()
    rest = np.broadcast_to(gt[0, :22] - gt[0, :1], (len(seen), 22, 3))  # frame 0 held: the no-motion guess
    held = 1000 * np.linalg.norm(rest - (gt[seen, :22] - gt[seen, :1]), axis=-1).mean()
    tpose = 1000 * np.linalg.norm((gj := _rest_joints(free_body, clip.betas))[:22] - gj[:1] - (gt[seen, :22] - gt[seen, :1]),
                                  axis=-1).mean()
    print(f"\nMPJPE {mpjpe:.0f} mm (T-pose {tpose:.0f}, frame 0 held {held:.0f})")
    assert mpjpe < 150.0 and mpjpe < 0.5 * tpose, (mpjpe, tpose)
    assert np.isfinite(m.betas).all() and m.report["shape_frames"]


def _rest_joints(body, betas):
    from idol_core.motion.smplx_rig import rest_joints_of

    return rest_joints_of(body, betas)


def test_lost_frames_are_filled_and_flagged(fitted_clip):
    m, _, _, _ = fitted_clip
    assert m.status[3] == m.status[4] == "filled" and m.status.count("filled") == 2
    assert m.confidence[3] == 0 and m.confidence[0] > 0.5
    step = np.linalg.norm(np.diff(m.transl, axis=0), axis=1)
    assert step.max() < 0.5  # the filled frames bridge the gap, no jump


def test_json_round_trip_through_the_motion_reader(fitted_clip, free_body):
    from idol_core.motion import read_motion, retarget
    from idol_core.video import save_motion_json

    m, _, _, tmp = fitted_clip
    path = save_motion_json(m, tmp / "walk.json")
    d = json.loads(path.read_text())
    assert d["filled_frames"] == [3, 4] and d["frames"][3]["video"]["filled"] and d["static_camera"]
    assert len(d["frames"][0]["body_pose"]) == 63 and len(d["frames"][0]["lhand_pose"]) == 45
    anim = read_motion(path, reset_root="none")
    assert anim.rotations.shape == (8, 55, 4) and anim.fps == 10.0
    assert np.allclose(anim.extras["betas"], m.betas, atol=1e-5)
    back = Q.to_axis_angle(anim.rotations)
    assert np.allclose(Q.angle(Q.mul(Q.conj(Q.from_axis_angle(back)), Q.from_axis_angle(m.full_pose))), 0, atol=1e-4)
    res = retarget(read_motion(path), free_body, fps=10)  # as `idol animate --motion` reads it
    assert res.num_frames == 8
