"""The embedded free body (idol_core/assets/free_body.npz): format, frame, T-pose rest,
skinning, shape space, joint regressor, and SMPL-X pose conventions."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from idol_core.body import joints as J
from idol_core.body.free_body import ASSET_PATH, load_free_body
from idol_core.body.model import BodyModel, BodyModelData

JI = J.JOINT_INDEX


@pytest.fixture(scope="module")
def body() -> BodyModelData:
    return load_free_body()


@pytest.fixture(scope="module")
def model(body) -> BodyModel:
    return BodyModel(body, dtype=torch.float64)


@pytest.fixture(scope="module")
def rest_joints(body) -> np.ndarray:
    return body.j_regressor @ body.v_template


def posed(model: BodyModel, betas=None, **rotvecs) -> tuple[np.ndarray, np.ndarray]:
    pose = torch.zeros(1, J.NUM_JOINTS, 3, dtype=torch.float64)
    for name, rv in rotvecs.items():
        pose[0, JI[name]] = torch.tensor(rv, dtype=torch.float64)
    out = model(betas=betas, full_pose=pose)
    return out.vertices[0].numpy(), out.joints[0].numpy()


def test_asset_is_compact_and_pickle_free():
    assert ASSET_PATH.stat().st_size < 8e6
    with np.load(ASSET_PATH, allow_pickle=False) as z:
        for k in z.files:
            assert z[k].dtype != object, k
        meta = json.loads(str(z["meta"][0]))
    assert meta["name"] == "free" and "CC0" in meta["license"]


def test_loads_with_valid_shapes(body):
    v = body.num_vertices
    assert body.name == "free"
    assert 5000 < v < 30000
    assert body.faces.shape[1] == 3 and body.faces.dtype == np.int64
    assert body.faces_uv.shape == body.faces.shape
    assert body.uv.min() >= 0.0 and body.uv.max() <= 1.0
    assert body.shapedirs.shape[:2] == (v, 3) and body.num_betas >= 10
    assert body.shape_std is not None and body.shape_std.shape == (body.num_betas,)
    assert body.lbs_weights.shape == (v, J.NUM_JOINTS)
    assert body.j_regressor.shape == (J.NUM_JOINTS, v)
    assert body.posedirs is None and body.exprdirs is None and body.hands_mean is None
    assert len(np.unique(body.faces)) == v  # every vertex is used by a face
    # UV faces are a consistent triangulation: same face count, every UV used
    assert len(np.unique(body.faces_uv)) == body.uv.shape[0]


def test_frame_and_units(body, rest_joints):
    v = body.v_template
    height = v[:, 1].max() - v[:, 1].min()
    assert 1.5 < height < 1.95  # metres
    assert np.allclose(rest_joints[JI["pelvis"]], [0.0, -0.35, 0.0], atol=0.01)
    feet = [JI["left_ankle"], JI["right_ankle"], JI["left_foot"], JI["right_foot"]]
    assert (rest_joints[feet, 1] < v[:, 1].min() + 0.1).all()  # feet at the bottom
    assert rest_joints[JI["head"], 1] > rest_joints[JI["neck"], 1] > rest_joints[JI["pelvis"], 1]
    assert rest_joints[JI["left_hip"], 0] > 0 > rest_joints[JI["right_hip"], 0]  # +x = body's left
    assert rest_joints[JI["left_foot"], 2] > rest_joints[JI["left_ankle"], 2] + 0.05  # toes point +z
    face = body.lbs_weights[:, JI["jaw"]] > 0.5  # chin in front of the jaw joint
    assert v[face, 2].mean() > rest_joints[JI["jaw"], 2]
    mirrored = rest_joints[list(J.MIRROR_INDEX)] * np.array([-1.0, 1.0, 1.0])
    assert np.abs(mirrored - rest_joints).max() < 0.005  # left/right symmetric


def test_rest_is_a_t_pose(rest_joints):
    for side, sgn in (("left", 1.0), ("right", -1.0)):
        sh, el, wr = (rest_joints[JI[f"{side}_{n}"]] for n in ("shoulder", "elbow", "wrist"))
        tip = rest_joints[JI[f"{side}_middle3"]]
        assert sgn * (el[0] - sh[0]) > 0.2 and sgn * (wr[0] - el[0]) > 0.2  # arms along +-x
        for p in (el, wr, tip):
            assert abs(p[1] - sh[1]) < 0.015 and abs(p[2] - sh[2]) < 0.015  # horizontal, straight
        thumb = rest_joints[JI[f"{side}_thumb3"]] - rest_joints[JI[f"{side}_thumb1"]]
        assert thumb[2] > 0.02 and sgn * thumb[0] > 0.02  # thumb forward and outward
        hip, knee, ankle = (rest_joints[JI[f"{side}_{n}"]] for n in ("hip", "knee", "ankle"))
        leg = ankle - hip
        assert leg[1] < -0.7 and abs(leg[0]) < 0.1 * abs(leg[1]) and abs(leg[2]) < 0.05  # legs straight down
        assert hip[1] > knee[1] > ankle[1]


def test_skinning_weights(body):
    w = body.lbs_weights
    assert (w >= 0).all() and np.allclose(w.sum(1), 1.0, atol=1e-5)
    dominant = np.bincount(w.argmax(1), minlength=J.NUM_JOINTS)
    assert (dominant > 0).all(), [J.JOINT_NAMES[j] for j in np.flatnonzero(dominant == 0)]  # every joint skins


def test_joint_regressor(body, rest_joints):
    r = body.j_regressor
    assert (r >= 0).all() and np.allclose(r.sum(1), 1.0, atol=1e-5)
    assert ((r > 0).sum(1) <= 200).all()  # sparse
    with np.load(ASSET_PATH, allow_pickle=False) as z:
        anny_joints = z["rest_joints_anny"]
    assert np.abs(rest_joints - anny_joints).max() < 0.005  # reproduces the rest joints (m)
    for eye in ("left_eye_smplhf", "right_eye_smplhf"):  # eye joint = eyeball centre
        ball = body.lbs_weights[:, JI[eye]] > 0.5
        assert np.linalg.norm(body.v_template[ball].mean(0) - rest_joints[JI[eye]]) < 0.003


def test_shape_space(body, model):
    assert np.allclose(body.shape_std, 1.0)
    heights, wrists = [], []
    for b0 in (-2.0, -1.0, 0.0, 1.0, 2.0):
        betas = torch.zeros(1, body.num_betas, dtype=torch.float64)
        betas[0, 0] = b0
        v, j = model.rest_shape(betas)
        v = v[0].numpy()
        heights.append(v[:, 1].max() - v[:, 1].min())
        wrists.append(j[0, JI["left_wrist"], 0].item())
    d = np.diff(heights)
    assert (d > 0).all() or (d < 0).all()  # component 0 changes the height monotonically
    assert abs(heights[-1] - heights[0]) > 0.05
    assert abs(wrists[-1] - wrists[0]) > 0.01  # joints follow the shape
    # components are ordered by variance and differ from each other
    norms = np.linalg.norm(body.shapedirs.reshape(-1, body.num_betas), axis=0)
    assert (np.diff(norms) <= 1e-6).all()


def test_left_shoulder_about_minus_z_lowers_the_left_arm(model, rest_joints):
    _, j = posed(model, left_shoulder=(0.0, 0.0, -math.pi / 2))
    sh, wr = j[JI["left_shoulder"]], j[JI["left_wrist"]]
    arm = np.linalg.norm(rest_joints[JI["left_wrist"]] - rest_joints[JI["left_shoulder"]])
    assert np.allclose(wr, sh + [0.0, -arm, 0.0], atol=0.01)  # arm straight down (-y)
    assert np.allclose(j[JI["right_wrist"]], rest_joints[JI["right_wrist"]], atol=1e-6)  # right arm untouched
    _, j = posed(model, right_shoulder=(0.0, 0.0, math.pi / 2))
    assert j[JI["right_wrist"], 1] < j[JI["right_shoulder"], 1] - 0.9 * arm  # mirror: +z lowers the right arm


def test_knee_jaw_and_fingers_follow_smplx_conventions(body, model, rest_joints):
    v0, _ = posed(model)
    _, j = posed(model, left_knee=(math.pi / 2, 0.0, 0.0))  # positive x: shin goes back (-z)
    assert j[JI["left_ankle"], 2] < j[JI["left_knee"], 2] - 0.3
    chin = body.lbs_weights[:, JI["jaw"]] > 0.5
    v, _ = posed(model, jaw=(0.4, 0.0, 0.0))  # positive x opens the mouth: chin down
    assert (v[chin, 1] - v0[chin, 1]).mean() < -0.01
    finger = body.lbs_weights[:, JI["left_index3"]] > 0.5
    v, _ = posed(model, left_index1=(0.0, 0.0, -1.2))  # left fingers curl about -z, towards the palm (-y)
    assert (v[finger, 1] - v0[finger, 1]).mean() < -0.02
    eye = body.lbs_weights[:, JI["left_eye_smplhf"]] > 0.5
    v, j = posed(model, left_eye_smplhf=(0.0, 0.5, 0.0))  # the eyeball turns in place
    assert np.abs(v[eye].mean(0) - v0[eye].mean(0)).max() < 0.002 and np.abs(v[eye] - v0[eye]).max() > 0.003
