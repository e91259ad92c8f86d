"""The landmark correspondence's measured parts (fit/landmarks.py; issue #20): leg targets off
the joints, carried by their bones, and the metric-landmark depths the fit believes. Fast."""
from __future__ import annotations

import numpy as np
import torch

from idol_core.body import joints as J
from idol_core.fit.landmarks import (BONE_DEPTH, JOINT_OFFSETS, MP_BONES, MP_POSE_INDEX, MP_POSE_NAMES, POSE_TARGETS,
                                     body_backward, metric_bone_depths, with_depth_bias)


def test_leg_targets_are_offset_points_carried_by_their_bone(free_body):
    """The optimiser's target points (FitBody's skinned landmark points) are the posed joint plus
    the joint's world rotation times the rest-frame offset, as model_keypoints puts them, in any pose."""
    from idol_core.body.params import BodyParams, posed_body
    from idol_core.fit.api import model_keypoints
    from idol_core.fit.smplify import FitBody, Observation, _Targets

    assert {"left_knee", "right_ankle"} <= set(JOINT_OFFSETS) and POSE_TARGETS["left_knee"].offset != (0.0, 0.0, 0.0)
    fb = FitBody(free_body, 10)
    rng = np.random.default_rng(0)
    pose = rng.normal(0.0, 0.3, (55, 3))
    betas = rng.normal(0.0, 1.0, 10)
    trans = np.array([0.1, -0.2, -3.0])
    obs = Observation(keypoints=np.ones((33, 3)), mask=np.ones((8, 8)), image_size=(8, 8), hands={})
    tg = _Targets(fb, obs)
    with torch.no_grad():
        joints, lm, _, _ = fb.forward(torch.tensor(betas, dtype=torch.float32), torch.tensor(pose, dtype=torch.float32),
                                      torch.tensor(trans, dtype=torch.float32))
        pts = tg.points(joints, lm)[:33].double().numpy()
    expected = model_keypoints(free_body, *posed_body(free_body, BodyParams(full_pose=pose, betas=betas, transl=trans,
                                                                           expression=np.zeros(10))))
    np.testing.assert_allclose(pts, expected, atol=2e-4)
    knee = MP_POSE_INDEX["left_knee"]
    assert np.linalg.norm(pts[knee] - joints[J.JOINT_INDEX["left_knee"]].double().numpy()) > 0.01  # not the joint itself


def test_metric_depths_drop_the_untrusted_bones_and_remove_the_bias():
    rng = np.random.default_rng(1)
    world = rng.normal(0.0, 0.3, (33, 3))
    kp = np.concatenate([rng.uniform(0, 100, (33, 2)), np.full((33, 1), 0.9)], 1)
    dz, w = metric_bone_depths(world, kp)
    for k, (a, b) in enumerate(MP_BONES):
        bias, trust = BONE_DEPTH[f"{a.split('_', 1)[1]}-{b.split('_', 1)[1]}"]
        assert w[k] == (0.0 if trust == 0 else 0.9 * trust)
        d = world[MP_POSE_INDEX[b]] - world[MP_POSE_INDEX[a]]
        assert abs(dz[k] - np.clip(d[2] / np.linalg.norm(d) - bias * body_backward(world)[2], -1, 1)) < 1e-12
    assert (w[[k for k, (a, _) in enumerate(MP_BONES) if a.endswith("shoulder") and _.endswith("hip")]] == 0).all()
    kp[MP_POSE_INDEX["left_wrist"], 2] = 0.3  # an unsure end: the bone does not count
    assert metric_bone_depths(world, kp)[1][MP_BONES.index(("left_elbow", "left_wrist"))] == 0
    assert metric_bone_depths(None, kp)[1].sum() == 0


def test_synthetic_bias_is_what_the_fit_removes(free_body):
    """with_depth_bias (synthetic detections) adds, to first order, what metric_bone_depths takes off:
    exact landmarks of a person facing the camera come back within a few hundredths."""
    from idol_core.body.params import posed_body
    from idol_core.fit.api import model_keypoints
    from idol_core.fit.smplify import CAM_R
    from idol_core.fit.synthetic import make_case

    case = make_case(free_body, seed=3, world_noise=0.0)
    exact = model_keypoints(free_body, *posed_body(free_body, case.params)) @ CAM_R.T
    back = body_backward(exact)
    assert back[2] > 0.5  # facing the camera: the body's back points away from it
    dz, w = metric_bone_depths(with_depth_bias(exact - exact[23:25].mean(0)), case.detection.keypoints)
    for k, (a, b) in enumerate(MP_BONES):
        if w[k] > 0:
            d = exact[MP_POSE_INDEX[b]] - exact[MP_POSE_INDEX[a]]
            assert abs(dz[k] - d[2] / np.linalg.norm(d)) < 0.05, (a, b)
    assert np.abs(with_depth_bias(exact) - exact).max() > 0.01  # the bias is there to remove
    assert len(MP_POSE_NAMES) == 33
