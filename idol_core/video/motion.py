"""Motion from a video: decode -> follow one person -> the clip's shape -> per-frame warm-started
pose fits -> gap filling + zero-phase smoothing -> gravity -> foot-contact clean-up -> IDOL
per-frame JSON (read by `idol animate --motion` and the add-on's Retarget panel).

World: the camera is assumed static. The fitting world is the camera's (OpenCV camera at the
origin; see fit/smplify.py), turned once for the whole clip so the body's mean up direction is
near +y (fit/gravity.py); the root moves in that world, in metres, so a person walking across
the frame walks across the world. A moving (panning, hand-held) camera's motion ends up in
the root trajectory.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .. import quat as Q
from ..body import joints as J
from ..body.model import BodyModelData
from ..fit.api import torch_threads
from ..fit.camera import focal_from_mm
from ..fit.gravity import body_up, gravity_rotation
from ..fit.landmarks import MP_POSE_INDEX
from ..fit.smplify import CAM_R, FitBody, FitConfig, Observation
from ..fit.temporal import FramePose, TemporalConfig, fit_clip_shape, fit_frame, fit_window
from ..motion.footcontact import clean_feet
from ..motion.skeleton import fk
from ..motion.smplx_rig import rest_joints_of, smplx_skeleton
from ..progress import Progress
from .decode import VideoError, planned_frames, probe_video, read_frames
from .smooth import fill_gaps, smooth_rotations, gaussian_filter
from .track import FrameDetection, PersonTracker, consistent_legs

FORMAT = "idol_video_motion"
VERSION = 1
DEPTH_TRUST = 0.3  # contact detection: ankle motion along the line of sight counts this much
FILLED_WEIGHT = 0.01  # smoothing weight of a filled frame (a tracked frame: its detection quality)
FOOT_LANDMARKS = {side: tuple(MP_POSE_INDEX[f"{side}_{n}"] for n in ("ankle", "heel", "foot_index"))
                  for side in ("left", "right")}  # mediapipe's ankle, heel and toe of each foot
CONTACT_2D_SIGMA_S = 0.05  # contact detection: the foot landmarks' image paths low-passed this much
CONTACT_2D_MEDIAN_S = 0.17  # ... and their speed median-filtered over this window
FOOT_VISIBLE = 0.3  # ... where their mean visibility is above this (a hidden foot's landmarks are mediapipe's guesses)


@dataclass
class VideoMotionOptions:
    fps: float | None = None  # output rate; None: the video's
    start: float = 0.0  # seconds
    end: float | None = None
    person: int = 0  # 0 = the largest person at the start
    shape_frames: int = 4  # frames the shape (betas) and focal are fitted on
    shape_iters: tuple[int, int, int] = (20, 40, 50)  # smplify stages on each (FitConfig.iters; single photos: 30, 60, 80)
    focal_mm: float | None = None  # full-frame-equivalent focal; None: estimated on the shape frames
    pose_sigma_s: float = 0.04  # Gaussian smoothing of the joint rotations (seconds)
    root_sigma_s: float = 0.08  # ... of the root trajectory
    cold_gap_s: float = 0.5  # after the person was lost this long, the next frame starts cold
    gravity: bool = True
    foot_cleanup: bool = True
    contact_sigma_s: float = 0.1  # ankle paths low-passed this much before finding contacts
    contact_speed: float = 0.4  # m/s
    contact_height: float = 0.08  # m above the local floor
    contact_grow_s: float = 0.13  # contact runs widened by this much at both ends (the low-pass shortens them)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    threads: int | None = None  # torch threads for the fits (as fit_image's; None: left alone)


@dataclass
class VideoMotion:
    """A fitted clip, in the gravity-aligned static-camera world."""

    fps: float
    full_pose: np.ndarray  # [T, 55, 3] axis-angle (hands at the body's hand mean, face zero)
    transl: np.ndarray  # [T, 3] SMPL-X transl (pelvis = rest pelvis + transl)
    betas: np.ndarray  # [S] the clip's shape
    camera: dict  # R [3, 3] world -> camera, t [3], focal [2], princpt [2] (pixels of image_size)
    image_size: tuple[int, int]  # (W, H)
    status: list[str]  # [T] "tracked" | "partial" | "filled"
    confidence: np.ndarray  # [T] detection quality (0 for filled frames)
    times: np.ndarray  # [T] seconds from the clip's start
    body_name: str
    source: str
    report: dict = field(default_factory=dict)  # people, timings, feet, shape frames, warnings

    @property
    def num_frames(self) -> int:
        return int(self.full_pose.shape[0])


def _observation(det: FrameDetection, size: tuple[int, int], mask: np.ndarray | None = None) -> Observation:
    legs = det.keypoints[[25, 26, 27, 28], 2]
    return Observation(keypoints=det.keypoints, mask=np.zeros((1, 1), np.float32) if mask is None else mask,
                       image_size=size, world=det.world, upper_body_only=int((legs > 0.5).sum()) < 2)


def _shape_slots(n_expected: int, k: int) -> Callable[[int], int]:
    return lambda i: min(k - 1, i * k // max(n_expected, 1))


@dataclass
class ClipTrack:
    """The followed person through a clip (step 1 of extract_motion)."""

    source: str
    fps: float
    size: tuple[int, int]  # (W, H) of the frames
    detections: list[FrameDetection]  # [T]
    times: list[float]  # [T] seconds
    shape_frames: list[tuple[int, np.ndarray]]  # (frame, person mask [H, W]) of the frames the shape is fitted on
    num_people: int
    redetections: int
    seconds: float


def track_clip(path: str | Path, options: VideoMotionOptions | None = None, progress: Progress | None = None,
               cancelled: Callable[[], bool] | None = None) -> ClipTrack:
    """Decode and follow the person; keeps the best wholly visible frame of each of
    options.shape_frames equal parts of the clip, with its person mask."""
    from ..detect.pose import landmarks_in_roi, roi_from_landmarks

    opt = options or VideoMotionOptions()
    report = progress or (lambda stage, frac: None)
    stop = cancelled or (lambda: False)
    path = Path(path)
    info = probe_video(path)
    fps = float(opt.fps or info.fps)
    expected = planned_frames(info, fps, opt.start, opt.end)
    t0 = time.perf_counter()
    tracker = PersonTracker(opt.person)
    dets: list[FrameDetection] = []
    times: list[float] = []
    slot_of = _shape_slots(expected, opt.shape_frames)
    best: dict[int, tuple[float, int, np.ndarray, object]] = {}  # slot -> (quality, frame, rgb, PoseResult)
    size = (info.width, info.height)
    for fr in read_frames(path, fps, opt.start, opt.end):
        if stop():
            raise VideoError("cancelled")
        h, w = fr.rgb.shape[:2]
        size = (w, h)
        det = tracker.step(fr.rgb)
        dets.append(det)
        times.append(fr.time)
        if det.status == "tracked":
            s = slot_of(fr.index)
            if s not in best or det.quality > best[s][0]:
                best[s] = (det.quality, fr.index, fr.rgb, tracker.last)
        report(f"detect {fr.index + 1}/{expected or '?'}", 0.5 * min(1.0, (fr.index + 1) / max(expected, 1)))
    if not any(d.status != "lost" for d in dets):
        raise VideoError(f"{path.name}: no person found in the clip")
    if not best:
        raise VideoError(f"{path.name}: the person is never wholly in view; the shape needs a few frames showing "
                         "the whole body")
    shape_frames = []
    for _, i, rgb, res in sorted(best.values(), key=lambda b: b[1]):
        full = landmarks_in_roi(rgb, roi_from_landmarks(res, size), segmentation=True)
        if full is not None and full.mask is not None:
            shape_frames.append((i, full.mask))
    if not shape_frames:
        raise VideoError(f"{path.name}: no frame gives a person mask for the shape fit")
    return ClipTrack(path.name, fps, size, dets, times, shape_frames, tracker.num_people, tracker.redetections,
                     time.perf_counter() - t0)


def extract_motion(path: str | Path, body: BodyModelData, options: VideoMotionOptions | None = None,
                   progress: Progress | None = None, cancelled: Callable[[], bool] | None = None) -> VideoMotion:
    """The motion of one person in a video: fit_track(track_clip(...)). progress(stage,
    fraction); cancelled() -> True stops with VideoError("cancelled"). Raises VideoError
    (unreadable video, nobody found)."""
    track = track_clip(path, options, progress, cancelled)
    return fit_track(track, body, options, progress, cancelled)


def fit_track(track: ClipTrack, body: BodyModelData, options: VideoMotionOptions | None = None,
              progress: Progress | None = None, cancelled: Callable[[], bool] | None = None) -> VideoMotion:
    """Steps 2-4: the clip's shape, the per-frame poses, filling, smoothing, gravity, feet."""
    with torch_threads((options or VideoMotionOptions()).threads):
        return _fit_track(track, body, options, progress, cancelled)


def _fit_track(track: ClipTrack, body: BodyModelData, options: VideoMotionOptions | None,
               progress: Progress | None, cancelled: Callable[[], bool] | None) -> VideoMotion:
    opt = options or VideoMotionOptions()
    report = progress or (lambda stage, frac: None)
    stop = cancelled or (lambda: False)
    dets, relabelled = consistent_legs(track.detections)
    size, fps = track.size, track.fps
    timings: dict[str, float] = {"detect": track.seconds}
    t_count = len(dets)
    valid = np.array([d.status != "lost" for d in dets])
    t0 = time.perf_counter()
    fb = FitBody(body, FitConfig().num_betas, FitConfig().sil_points)
    shape_obs = [_observation(dets[i], size, mask) for i, mask in track.shape_frames]
    shape_idx = [i for i, _ in track.shape_frames]
    focal_px = focal_from_mm(opt.focal_mm, *size) if opt.focal_mm else None
    shape = fit_clip_shape(fb, shape_obs, FitConfig(iters=opt.shape_iters), focal_px)
    betas, focal = shape.betas, float(focal_px or shape.focal)
    timings["shape"] = time.perf_counter() - t0
    report("shape", 0.55)

    # 3. per-frame poses, warm-started
    t0 = time.perf_counter()
    poses: list[FramePose | None] = [None] * len(dets)
    prev = prev2 = None
    cold_gap = max(1, int(round(opt.cold_gap_s * fps)))
    todo = [i for i, d in enumerate(dets) if d.status != "lost"]
    k = 0
    while k < len(todo):
        if stop():
            raise VideoError("cancelled")
        i = todo[k]
        if prev is None or (k > 0 and i - todo[k - 1] > cold_gap):
            prev2, prev = None, fit_frame(fb, _observation(dets[i], size), betas, focal, opt.temporal)
            poses[i] = prev
            k += 1
            continue
        win = todo[k:k + opt.temporal.window]
        if k > 0 and any(b - a > cold_gap for a, b in zip(win[:-1], win[1:])):
            win = win[:next(j for j in range(1, len(win)) if win[j] - win[j - 1] > cold_gap)]
        sols = fit_window(fb, [_observation(dets[j], size) for j in win], betas, focal, opt.temporal, prev, prev2)
        for j, sol in zip(win, sols):
            poses[j] = sol
        prev2, prev = (sols[-2] if len(sols) > 1 else prev), sols[-1]
        k += len(win)
        report(f"fit {win[-1] + 1}/{t_count}", 0.55 + 0.4 * (win[-1] + 1) / t_count)
    timings["fit"] = time.perf_counter() - t0

    # 4. fill, smooth, gravity, feet
    t0 = time.perf_counter()
    hands_mean = fb.hands_mean.numpy().astype(np.float64)
    rest = rest_joints_of(body, betas)
    first = next(p for p in poses if p is not None)
    full = np.stack([(p or first).full_pose(hands_mean) for p in poses])  # [T, 55, 3]
    pelvis = np.stack([(p or first).trans for p in poses]) + rest[0]
    local, pelvis = fill_gaps(Q.from_axis_angle(full), pelvis, valid)
    conf = np.array([d.quality for d in dets])
    w = np.where(valid, np.maximum(conf, 0.05), FILLED_WEIGHT)
    local = smooth_rotations(local, opt.pose_sigma_s * fps, w)
    pelvis = gaussian_filter(pelvis, opt.root_sigma_s * fps, w)
    cam_r = CAM_R.copy()
    skel = smplx_skeleton(rest)
    if opt.gravity:
        _, pos = fk(skel, local, pelvis)
        up = np.mean([body_up(pos[t]) for t in np.nonzero(valid)[0]], axis=0)
        upper = np.mean([d.keypoints[[25, 26, 27, 28], 2].mean() < 0.5 for d in dets if d.status != "lost"]) > 0.5
        r_g = gravity_rotation(up, bool(upper))
        local = local.copy()
        local[:, 0] = Q.mul(Q.from_matrix(r_g)[None], local[:, 0])
        pelvis = pelvis @ r_g.T
        cam_r = CAM_R @ r_g.T
    feet = {}
    if opt.foot_cleanup and t_count >= 3:
        _, pos = fk(skel, local, pelvis)
        keypoints = np.stack([d.keypoints for d in dets])
        keypoints[~valid, :, 2] = 0.0  # filled frames: the 3-D fallback
        contacts = video_contacts(pos, cam_r, fps, opt, keypoints, focal)
        pelvis = lock_root(pos, pelvis, contacts, opt.root_sigma_s * fps)
        local, pelvis, feet = clean_feet(local, pelvis, rest, fps, contacts=contacts)
    timings["smooth"] = time.perf_counter() - t0
    report("done", 1.0)
    status = ["filled" if not v else d.status for v, d in zip(valid, dets)]
    warnings = []
    if track.num_people > 1:
        warnings.append(f"{track.num_people} people at the start; following person {opt.person} (0 = the largest)")
    if (~valid).any():
        warnings.append(f"{int((~valid).sum())} of {t_count} frames without the person: filled in (status 'filled')")
    out = {"people_at_start": track.num_people, "redetections": track.redetections, "legs_relabelled": relabelled,
           "timings": timings,
           "shape_frames": shape_idx, "focal_per_frame": shape.per_frame_focal.tolist(), "feet": feet,
           "warnings": warnings, "seconds_per_frame": sum(timings.values()) / t_count}
    return VideoMotion(fps=fps, full_pose=Q.to_axis_angle(local), transl=pelvis - rest[0], betas=betas,
                       camera={"R": cam_r, "t": np.zeros(3), "focal": np.array([focal, focal]),
                               "princpt": np.array([size[0] / 2.0, size[1] / 2.0])},
                       image_size=size, status=status, confidence=np.where(valid, conf, 0.0), times=np.array(track.times),
                       body_name=body.name, source=track.source, report=out)


def video_contacts(pos: np.ndarray, cam_r: np.ndarray, fps: float, opt: VideoMotionOptions,
                   keypoints: np.ndarray | None = None, focal: float | None = None) -> dict[str, np.ndarray]:
    """Foot contacts of a fitted clip [T, 55, 3]: an ankle is planted where the foot is slow
    (< contact_speed) for at least 3 frames; each run is widened by contact_grow_s at both ends.

    The speed is read from the IMAGE where the video gives it (keypoints [T, 33, 3] of the
    followed person, in frame pixels, and the focal in pixels): with a static camera a planted
    foot stands still in the frame, whatever the monocular fit makes of its depth. Per frame the
    median of the 2-D speeds of the foot's ankle, heel and toe landmarks (their paths low-passed
    by CONTACT_2D_SIGMA_S), in metres per second at the ankle's fitted depth, then a running
    median over CONTACT_2D_MEDIAN_S (a landmark's one-frame jump is not a step). Measured on 12
    synthetic clips (benchmarks/video_motion_bench.py, docs/VIDEO.md): this finds 97 % of the
    true contact frames where the fit's 3-D ankle paths found 94 %, at a higher precision.

    Frames without the foot in view (lost or filled, its landmarks outside the frame, or hidden:
    their mean visibility <= FOOT_VISIBLE, e.g. the far foot seen side-on) fall back to the fit's
    3-D ankle paths: low-passed (contact_sigma_s: fitted ankles jitter by ~1 cm a
    frame, i.e. 0.3 m/s), their motion along the camera's line of sight (the least certain
    direction of a monocular fit) scaled by DEPTH_TRUST, and low (within contact_height of a
    local floor: a depth error of 10 % moves the feet of a person seen from 1.3 m up by ~13 cm)."""
    from scipy.ndimage import median_filter, minimum_filter1d

    cam_r = np.asarray(cam_r)
    look = cam_r[2]  # the camera's viewing direction in the world
    paths = {}
    for side in ("left", "right"):
        ankle = gaussian_filter(pos[:, J.JOINT_INDEX[f"{side}_ankle"]], opt.contact_sigma_s * fps)
        along = (ankle - ankle.mean(0)) @ look
        paths[side] = ankle - (1.0 - DEPTH_TRUST) * along[:, None] * look
    floor = minimum_filter1d(np.minimum(paths["left"][:, 1], paths["right"][:, 1]), max(3, int(round(fps))) | 1)
    out = {}
    for side, p in paths.items():
        speed = np.linalg.norm(np.gradient(p, axis=0), axis=1) * fps if len(p) > 1 else np.zeros(len(p))
        mask = (speed < opt.contact_speed) & (p[:, 1] < floor + opt.contact_height)
        if keypoints is not None and focal and len(p) > 1:
            ids = list(FOOT_LANDMARKS[side])
            vis = keypoints[:, ids, 2]
            seen = (vis > 0).all(1) & (vis.mean(1) > FOOT_VISIBLE)  # [T] in the frame, not hidden
            xy = gaussian_filter(keypoints[:, ids, :2], CONTACT_2D_SIGMA_S * fps, seen.astype(float))  # [T, 3, 2]
            px = np.median(np.linalg.norm(np.gradient(xy, axis=0), axis=-1), axis=1)  # [T] pixels a frame
            depth = gaussian_filter((pos[:, J.JOINT_INDEX[f"{side}_ankle"]] @ cam_r.T)[:, 2], opt.root_sigma_s * fps)
            image_speed = median_filter(px * np.maximum(depth, 0.1) / focal * fps,
                                        max(1, int(round(CONTACT_2D_MEDIAN_S * fps))) | 1, mode="nearest")
            mask = np.where(seen, image_speed < opt.contact_speed, mask)
        d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
        runs = [(a, b) for a, b in zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]) if b - a >= 3]
        mask = np.zeros_like(mask)
        grow = int(round(opt.contact_grow_s * fps))  # low-passed speeds blur a landing: runs start late, end early
        for a, b in runs:
            mask[max(0, a - grow):b + grow] = True
        out[side] = mask
    return out


def lock_root(pos: np.ndarray, pelvis: np.ndarray, contacts: dict[str, np.ndarray], sigma: float) -> np.ndarray:
    """The root trajectory [T, 3] corrected so that planted feet stay put: in each contact run
    the ankle's drift from its mean position is taken off the root (both feet planted: their
    mean), the correction interpolated between runs and low-passed (sigma frames). This fixes
    the depth wobble of a monocular fit that the leg IK alone (clean_feet) would fold into the
    knees."""
    t = pos.shape[0]
    corr, cnt = np.zeros((t, 3)), np.zeros(t)
    for side, mask in contacts.items():
        ankle = pos[:, J.JOINT_INDEX[f"{side}_ankle"]]
        d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
        for a, b in zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]):
            corr[a:b] += ankle[a:b].mean(0) - ankle[a:b]
            cnt[a:b] += 1
    have = cnt > 0
    if not have.any():
        return pelvis
    corr[have] /= cnt[have, None]
    frames = np.arange(t)
    corr = np.stack([np.interp(frames, frames[have], corr[have, k]) for k in range(3)], 1)
    return pelvis + gaussian_filter(corr, sigma)


def joint_positions(motion: VideoMotion, body: BodyModelData) -> np.ndarray:
    """[T, 55, 3] posed joints (world) of the motion on its own shape."""
    rest = rest_joints_of(body, motion.betas)
    _, pos = fk(smplx_skeleton(rest), Q.from_axis_angle(motion.full_pose), motion.transl + rest[0])
    return pos


def _r(a, nd: int = 5) -> list:
    return np.round(np.asarray(a, np.float64), nd).tolist()


def motion_to_json(m: VideoMotion) -> dict:
    """IDOL per-frame JSON: {"fps", "frames": [per-image objects: root_pose, body_pose, ...,
    trans, "video": {time, status, confidence}], "betas", "camera", ...}; the first frame also
    carries betas_save (the key the motion readers take the shape from)."""
    frames = []
    for t in range(m.num_frames):
        fp = m.full_pose[t]
        f = {k: _r(fp[J.POSE_GROUP[g].joints].reshape(-1)) for k, g in J.IDOL_JSON_POSE_KEYS.items()}
        f["expr"] = [0.0] * 10
        f["trans"] = _r(m.transl[t])
        if t == 0:
            f["betas_save"] = _r(m.betas, 6)
        f["video"] = {"time": round(float(m.times[t]), 4), "status": m.status[t], "filled": m.status[t] == "filled",
                      "confidence": round(float(m.confidence[t]), 3)}
        frames.append(f)
    cam = m.camera
    return {"format": FORMAT, "version": VERSION, "source": m.source, "fps": m.fps, "num_frames": m.num_frames,
            "body_model": {"name": m.body_name, "num_betas": int(len(m.betas))}, "betas": _r(m.betas, 6),
            "camera": {"R": _r(cam["R"], 7), "t": _r(cam["t"]), "focal": _r(cam["focal"], 3),
                       "princpt": _r(cam["princpt"], 3)},
            "image_size": list(m.image_size), "static_camera": True,
            "world": "static camera at the origin (OpenCV, camera.R = world -> camera), +y up (gravity estimate), metres",
            "filled_frames": [t for t, s in enumerate(m.status) if s == "filled"],
            "report": json.loads(json.dumps(m.report, default=float)), "frames": frames}


def save_motion_json(m: VideoMotion, path: str | Path) -> Path:
    """Write the JSON atomically, one frame per line."""
    from ..io.atomic import write_text_atomic

    d = motion_to_json(m)
    frames = d.pop("frames")
    head = ",\n".join(f" {json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}" for k, v in d.items())
    body = ",\n".join("  " + json.dumps(f, separators=(",", ":")) for f in frames)
    write_text_atomic(path, "{\n" + head + ',\n "frames": [\n' + body + "\n ]\n}\n")
    return Path(path)


def load_motion_json(path: str | Path) -> VideoMotion:
    """A JSON written by save_motion_json back as a VideoMotion (the pose groups through the
    motion reader's checks: numbers, sizes, caps)."""
    from ..io.safe_files import SafeFileError, load_json
    from ..motion.motionx import read_motion_json

    path = Path(path)
    try:
        d = load_json(path, max_bytes=256 << 20, what="motion file")
    except SafeFileError as e:
        raise VideoError(str(e)) from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise VideoError(f"{path.name}: not an `idol motion` file (format {FORMAT!r})")
    anim = read_motion_json(path, reset_root="none")
    try:
        cam = {k: np.asarray(d["camera"][k], np.float64) for k in ("R", "t", "focal", "princpt")}
        cam["R"] = cam["R"].reshape(3, 3)
        frames = d["frames"]
        video = [f.get("video", {}) for f in frames]
        return VideoMotion(fps=float(d["fps"]), full_pose=Q.to_axis_angle(anim.rotations),
                           transl=anim.root_positions - anim.skeleton.offsets[0], betas=np.asarray(d["betas"], np.float64),
                           camera=cam, image_size=tuple(int(v) for v in d["image_size"]),
                           status=[str(v.get("status", "tracked")) for v in video],
                           confidence=np.array([float(v.get("confidence", 0.0)) for v in video]),
                           times=np.array([float(v.get("time", i / float(d["fps"]))) for i, v in enumerate(video)]),
                           body_name=str(d.get("body_model", {}).get("name", "free")), source=str(d.get("source", "")),
                           report=dict(d.get("report", {})))
    except (KeyError, TypeError, ValueError) as e:
        raise VideoError(f"{path.name}: malformed `idol motion` file ({e})") from None
