"""Synthetic fitting inputs with known answers: a body in a random A-pose-like pose and shape,
seen by a known camera; the "detection" is the exact silhouette plus projected landmarks
(with pixel noise) and metric landmarks with mediapipe's measured depth biases (plus noise).
Used by tests/test_fit.py and benchmarks/fit_bench.py."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import quat as Q
from ..body import joints as J
from ..body.model import BodyModelData
from ..body.params import BodyParams, body_vertices, posed_body
from . import render
from .api import model_keypoints
from .detect import Detection
from .landmarks import MP_HAND_NAMES, hand_targets, vertex_landmarks, with_depth_bias
from .camera import focal_from_mm
from .gravity import rotate_world
from .smplify import CAM_R


@dataclass
class SyntheticCase:
    params: BodyParams  # the ground truth
    detection: Detection  # exact mask + noisy projected keypoints
    image: np.ndarray  # [H, W, 3] shaded render on grey
    k: np.ndarray  # [3, 3] true intrinsics
    joints: np.ndarray  # [J, 3] true posed joints, world
    mask: np.ndarray  # [H, W] bool true silhouette
    camera_r: np.ndarray = field(default_factory=lambda: CAM_R.copy())  # [3, 3] true world -> camera rotation


def random_params(body: BodyModelData, rng: np.random.Generator, num_betas: int = 10,
                  shape_sigma: float = 0.8) -> BodyParams:
    """A-pose-like random pose and shape (transl zero)."""
    ix = J.JOINT_INDEX
    pose = rng.normal(0.0, 0.05, (J.NUM_JOINTS, 3))
    pose[list(J.HAND_JOINTS)] = 0.0
    pose[list(J.FACE_JOINTS)] = 0.0
    for s, sg in (("left", 1.0), ("right", -1.0)):
        pose[ix[f"{s}_shoulder"]] += [0.0, rng.uniform(-0.3, 0.3), -sg * rng.uniform(0.8, 1.3)]
        pose[ix[f"{s}_elbow"]] += [0.0, -sg * rng.uniform(0.0, 0.7), 0.0]
        pose[ix[f"{s}_hip"]] += [rng.uniform(-0.3, 0.1), 0.0, sg * rng.uniform(0.0, 0.2)]
        pose[ix[f"{s}_knee"], 0] = rng.uniform(0.0, 0.4)
    pose[0] = [rng.normal(0, 0.05), rng.uniform(-0.5, 0.5), rng.normal(0, 0.03)]
    s = min(num_betas, body.num_betas)
    std = body.shape_std[:s] if body.shape_std is not None else np.ones(s)
    return BodyParams(full_pose=pose, betas=rng.normal(0.0, shape_sigma, s) * std, transl=np.zeros(3),
                      expression=np.zeros(10))


def make_case(body: BodyModelData, seed: int = 0, width: int = 720, height: int = 960, kp_noise: float = 0.004,
              num_betas: int = 10, world_noise: float = 0.03, with_hands: bool = False,
              vfov_deg: tuple[float, float] | None = None, yaw_deg: float | None = None,
              lean_deg: float = 0.0, pitch_deg: float = 0.0, params: BodyParams | None = None) -> SyntheticCase:
    """Render one case. kp_noise is the keypoint noise as a fraction of the person's height
    (mediapipe is ~0.5-1 %), world_noise the metric-landmark noise in metres.
    Camera and orientation (default: 35-80 mm full-frame equivalent, level camera, yaw +-29
    degrees, no lean): vfov_deg draws the vertical field of view from that range, yaw_deg the
    body's turn from +-yaw_deg, lean_deg a torso lean at the hips (the legs stay where they
    were) from +-lean_deg, pitch_deg the camera's pitch (looking down or up) from +-pitch_deg.
    The truth (params, joints, camera_r) is in the gravity world (y up); the level fitting
    camera sees it turned by the pitch. params: this body (its transl is replaced) instead of a
    random one (e.g. one person in two photos)."""
    rng = np.random.default_rng(seed)
    drawn = random_params(body, rng, num_betas)
    params = drawn if params is None else replace(params, transl=np.zeros(3))
    if yaw_deg is not None or lean_deg:
        pose = params.full_pose.copy()
        # (the yaw draw is negated: a symmetric draw, kept so the documented benchmark cases stay)
        yaw = -np.radians(rng.uniform(-yaw_deg, yaw_deg)) if yaw_deg is not None else pose[0, 1]
        lean = np.radians(rng.uniform(-lean_deg, lean_deg))
        pose[0] = Q.to_axis_angle(Q.mul(Q.from_axis(1, yaw), Q.from_axis(0, lean)))  # turned, the pelvis leaning
        for side in ("left", "right"):  # the thighs turned back: the torso leans, the legs do not
            j = J.JOINT_INDEX[f"{side}_hip"]
            pose[j] = Q.to_axis_angle(Q.mul(Q.from_axis(0, -lean), Q.from_axis_angle(pose[j])))
        params = replace(params, full_pose=pose)
    r_pitch = Q.to_matrix(Q.from_axis(0, np.radians(rng.uniform(-pitch_deg, pitch_deg)))) if pitch_deg else np.eye(3)
    params = rotate_world(body, params, r_pitch)  # gravity world -> the level camera's world
    verts, joints = body_vertices(body, params)
    if vfov_deg is not None:
        f = 0.5 * height / np.tan(np.radians(rng.uniform(*vfov_deg)) / 2.0)
    else:
        f = focal_from_mm(rng.uniform(35.0, 80.0), width, height)
    k = render.intrinsics(f, (width / 2.0, height / 2.0))
    tall = verts[:, 1].max() - verts[:, 1].min()
    dist = f * tall / (rng.uniform(0.65, 0.85) * height)
    centre = 0.5 * (verts.max(0) + verts.min(0))
    params = replace(params, transl=params.transl + np.array([rng.normal(0, 0.05), 0.0, -dist]) - centre)
    verts, joints, rotations = posed_body(body, params)
    cam = verts @ CAM_R.T
    uv = render.project(cam, k)
    mask = render.rasterize_silhouette(uv, body.faces, width, height, cam[:, 2])
    kp3 = model_keypoints(body, verts, joints, rotations) @ CAM_R.T
    kp = render.project(kp3, k)
    person_px = tall * f / dist
    kp = kp + rng.normal(0.0, kp_noise * person_px, kp.shape)
    keypoints = np.concatenate([kp, np.full((len(kp), 1), 0.95)], axis=1)
    world = with_depth_bias(kp3 - 0.5 * (kp3[23] + kp3[24]))  # hip-centred, camera-aligned, biased like mediapipe
    world = world + rng.normal(0.0, world_noise, world.shape)
    hands = {"left": None, "right": None}
    if with_hands:
        vl = vertex_landmarks(body)
        for side in ("left", "right"):
            tg = hand_targets(side)
            p3 = np.array([verts[vl[tg[n].name]] if tg[n].kind == "vertex" else joints[J.JOINT_INDEX[tg[n].name]]
                           for n in MP_HAND_NAMES]) @ CAM_R.T
            huv = render.project(p3, k) + rng.normal(0.0, 0.002 * person_px, (len(MP_HAND_NAMES), 2))
            hands[side] = np.concatenate([huv, np.full((len(huv), 1), 0.9)], axis=1)
    ys, xs = np.nonzero(mask)
    bbox = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    det = Detection(keypoints=keypoints, world=world, hands=hands, mask=mask.astype(np.float32),
                    image_size=(width, height), bbox=bbox)
    image = np.full((height, width, 3), 0.5, np.float32)
    image = render.render_overlay(image, cam, body.faces, k, max_side=max(width, height), opacity=1.0)
    truth = rotate_world(body, params, r_pitch.T)
    _, joints_true = body_vertices(body, truth)
    return SyntheticCase(params=truth, detection=det, image=image, k=k, joints=joints_true, mask=mask,
                         camera_r=CAM_R @ r_pitch)


def root_angle_deg(a: BodyParams, b: BodyParams) -> float:
    """Angle (degrees) between two bodies' global orientations."""
    qa, qb = Q.from_axis_angle(a.full_pose[0]), Q.from_axis_angle(b.full_pose[0])
    return float(np.degrees(Q.angle(Q.mul(Q.conj(qa), qb))))


def pelvis_depth(joints: np.ndarray) -> float:
    """Distance (m) of the pelvis along the fitting camera's axis (the camera looks down -z)."""
    return float(-joints[0, 2])


def mpjpe_mm(body: BodyModelData, fitted: BodyParams, truth_joints: np.ndarray, joints: int = 22,
             procrustes: bool = False) -> float:
    """Mean joint position error (mm) over the first `joints` SMPL-X joints (the body, no hands)
    after aligning the pelvis, or (procrustes=True) after the best similarity transform."""
    _, fj = body_vertices(body, fitted)
    if procrustes:
        return pa_mpjpe_mm(fj[:joints], truth_joints[:joints])
    a = fj[:joints] - fj[:1]
    b = truth_joints[:joints] - truth_joints[:1]
    return float(np.linalg.norm(a - b, axis=1).mean() * 1000.0)


def pa_mpjpe_mm(est: np.ndarray, true: np.ndarray) -> float:
    """Mean joint position error (mm) of joints est [N, 3] against true [N, 3] after the best
    similarity transform (rotation, scale, translation) of est onto true."""
    a, b = est - est.mean(0), true - true.mean(0)
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    s[-1] *= d
    u[:, -1] *= d
    r = u @ vt  # rotation taking a onto b: a @ r
    a = (s.sum() / (a ** 2).sum()) * a @ r
    return float(np.linalg.norm(a - b, axis=1).mean() * 1000.0)


def shape_fullness(body: BodyModelData, params: BodyParams) -> float:
    """Volume / height^3 of the shaped body in the zero pose: how full (thin or fat) a shape is,
    independent of its size (which one photo cannot tell)."""
    verts, _ = body_vertices(body, replace(params, full_pose=np.zeros((J.NUM_JOINTS, 3)), transl=np.zeros(3)))
    tri = verts[body.faces]
    volume = abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0
    return float(volume / (verts[:, 1].max() - verts[:, 1].min()) ** 3)


def loose_clothes(case: SyntheticCase, fraction: float = 0.02) -> SyntheticCase:
    """The same case with its mask dilated by `fraction` of the person's height, a stand-in for
    loose clothes (the keypoints stay on the body)."""
    import cv2

    ys, _ = np.nonzero(case.mask)
    r = max(1, round(fraction * (ys.max() - ys.min())))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    mask = cv2.dilate(case.mask.astype(np.uint8), kernel) > 0
    det = replace(case.detection, mask=mask.astype(np.float32))
    return replace(case, detection=det, mask=mask)
