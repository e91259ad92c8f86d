"""The pose prior learned from motion capture (fit/pose_prior.py, scripts/make_pose_prior.py)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from idol_core.body import joints as J
from idol_core.errors import IdolError

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))


def _set(pose, name, rv):
    pose[..., J.JOINT_INDEX[name], :] = rv


def test_the_shipped_prior_prefers_what_people_do(free_body):
    """A-poses (never in its motion data) score far lower than the same poses with 0.3 rad of
    noise on every joint; a crouch (hips and knees bent together) lower than the same knees bent
    with straight hips; a knee bent forwards lower than backwards. Gradients reach the pose."""
    from idol_core.data.synthetic import apose
    from idol_core.fit.pose_prior import load_prior

    prior = load_prior()
    rng = np.random.default_rng(3)
    ap = np.stack([apose(rng) for _ in range(64)])
    e = lambda p: prior.energy(torch.as_tensor(p)).numpy()  # noqa: E731
    noisy = ap.copy()
    noisy[:, 1:22] += rng.normal(0, 0.3, (64, 21, 3))
    assert np.median(e(noisy)) > np.median(e(ap)) + 20
    crouch, kneel = ap.copy(), ap.copy()
    for s in ("left", "right"):
        _set(crouch, f"{s}_hip", (-1.6, 0.0, 0.0))
        _set(crouch, f"{s}_knee", (2.0, 0.0, 0.0))
        _set(kneel, f"{s}_knee", (2.0, 0.0, 0.0))
    assert np.median(e(crouch)) < np.median(e(kneel))
    back = ap.copy()
    _set(back, "left_knee", (-0.8, 0.0, 0.0))
    fwd = ap.copy()
    _set(fwd, "left_knee", (0.8, 0.0, 0.0))
    assert np.median(e(back)) > np.median(e(fwd)) + 1  # (the joint limits forbid it outright)
    p = torch.as_tensor(ap[:4], dtype=torch.float32).requires_grad_(True)
    prior.energy(p).sum().backward()
    assert float(p.grad[:, J.JOINT_INDEX["left_knee"]].abs().sum()) > 0
    assert prior.meta["frames"] > 1000 and len(prior.meta["clips"]) == 15


def test_a_damaged_prior_file_is_a_one_line_error(tmp_path):
    from idol_core.fit.pose_prior import PosePrior, load_prior, save_prior

    bad = tmp_path / "prior.npz"
    save_prior(bad, PosePrior(np.zeros((2, 5)), np.zeros((2, 5, 5)), np.ones(2), {"parts": ["x"]}))
    with pytest.raises(IdolError, match="not a pose prior") as e:
        load_prior(str(bad))
    assert "\n" not in str(e.value)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(IdolError):
        load_prior(str(tmp_path / "junk.npz"))


def test_deepmimic_clips_reach_the_smplx_skeleton_as_they_are(free_body):
    """The builder's reader: DeepMimic's humanoid in its rest pose (arms hanging, y up, facing +x)
    becomes an SMPL-X body with the arms down at its sides, facing +z (the left side at +x);
    a bent knee (DeepMimic: negative about z) bends the SMPL-X knee forwards (positive about x)
    by the same angle between the bones, and every bone points where the source's does."""
    import make_pose_prior as M

    from idol_core.motion import direction_errors, retarget

    frame = [1 / 30, 0.0, 0.85, 0.0, 1.0, 0.0, 0.0, 0.0]
    for _, _, _, ch in M.JOINTS[1:]:
        frame += [1.0, 0.0, 0.0, 0.0] if ch == 4 else [0.0]
    bent = list(frame)
    knee = 1 + 3 + 4 + sum(c for *_, c in M.JOINTS[1:9])  # left_knee's channel
    assert M.JOINTS[9][0] == "left_knee"
    bent[knee] = -1.0
    anim = M.read_clip(json.dumps({"Frames": [frame, bent]}).encode(), "test")
    res = retarget(anim, free_body, bone_map=M.BONE_MAP)
    jp = res.joint_positions()
    ix = J.JOINT_INDEX
    assert jp[0, ix["left_hip"], 0] > jp[0, ix["right_hip"], 0]  # left at +x
    for s in ("left", "right"):
        arm = jp[0, ix[f"{s}_wrist"]] - jp[0, ix[f"{s}_shoulder"]]
        assert arm[1] < -0.8 * np.linalg.norm(arm)  # hanging down
    toes = jp[0, ix["left_foot"]] - jp[0, ix["left_ankle"]]
    assert toes[2] > 0  # facing +z
    thigh = jp[1, ix["left_knee"]] - jp[1, ix["left_hip"]]
    shin = jp[1, ix["left_ankle"]] - jp[1, ix["left_knee"]]
    cos = thigh @ shin / np.linalg.norm(thigh) / np.linalg.norm(shin)
    assert np.arccos(cos) == pytest.approx(1.0, abs=0.02)  # the bones' angle is the source's
    assert res.full_pose()[1, ix["left_knee"], 0] > 0.7 and shin[2] < 0  # bent forwards: the foot goes back
    assert max(v[1] for v in direction_errors(anim, res).values()) < 0.5
