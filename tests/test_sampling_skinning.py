"""UV surface sampling and computed skinning weights on the free body."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from idol_core.body import BodyModel, full_pose_from_groups, joints as J, load_body
from idol_core.body.lbs import skin_points
from idol_core.body.sampling import sample_surface_by_uv
from idol_core.skinning import build_weight_volume, compute_skinning_weights, template_weight_faces


@pytest.fixture(scope="module")
def body():
    return load_body("free")


@pytest.fixture(scope="module")
def volume(body):
    return build_weight_volume(body.v_template, body.lbs_weights)


def test_sampling_exact_count_and_deterministic(body):
    a = sample_surface_by_uv(body, 20000, seed=3)
    b = sample_surface_by_uv(body, 20000, seed=3)
    c = sample_surface_by_uv(body, 20000, seed=4)
    assert len(a) == 20000
    np.testing.assert_array_equal(a.face, b.face)
    np.testing.assert_array_equal(a.bary, b.bary)
    assert not np.array_equal(a.face, c.face)
    assert (a.bary >= 0).all() and np.allclose(a.bary.sum(1), 1)
    # the UV of each point is the barycentric combination of its host face's UVs
    uv = np.einsum("nkc,nk->nc", body.uv[body.faces_uv[a.face]], a.bary)
    np.testing.assert_allclose(uv, a.uv, atol=1e-6)


def test_sampling_covers_the_whole_surface(body):
    s = sample_surface_by_uv(body, 50000, seed=0)
    hit = np.bincount(s.face, minlength=len(body.faces)) > 0
    area = 0.5 * np.linalg.norm(np.cross(*(body.v_template[body.faces[:, k]] - body.v_template[body.faces[:, 0]] for k in (1, 2))), axis=1)
    covered = area[hit].sum() / area.sum()
    print(f"\n50K samples cover {covered:.1%} of the surface area ({hit.mean():.1%} of faces)")
    assert covered > 0.9


def test_weights_sum_to_one_and_template_points_get_template_weights(body, volume):
    w_vol = volume.query(torch.as_tensor(body.v_template, dtype=torch.float32))
    assert torch.allclose(w_vol.sum(1), torch.ones(len(w_vol)), atol=1e-5) and (w_vol >= 0).all()
    ref = torch.as_tensor(body.lbs_weights, dtype=torch.float32)
    l1 = (w_vol - ref).abs().sum(1)
    same_argmax = (w_vol.argmax(1) == ref.argmax(1)).float().mean().item()
    print(f"\nvolume vs template weights at the vertices: mean L1 {l1.mean():.3f}, argmax agreement {same_argmax:.1%}")
    assert same_argmax > 0.85 and l1.mean() < 0.35
    # Surface samples on hands/face get exactly their host face's interpolated template weights.
    s = sample_surface_by_uv(body, 20000, seed=1)
    pts = torch.as_tensor(s.points(body.v_template, body.faces), dtype=torch.float32)
    w = compute_skinning_weights(body, s, pts, volume)
    assert torch.allclose(w.sum(1), torch.ones(len(w)), atol=1e-5)
    tf = template_weight_faces(body)[s.face]
    assert tf.mean() > 0.05, "hands and face should take template weights"
    exact = torch.as_tensor(s.interpolate(body.lbs_weights, body.faces), dtype=torch.float32)
    assert torch.allclose(w[torch.as_tensor(tf)], exact[torch.as_tensor(tf)], atol=1e-6)


def test_posed_samples_follow_the_posed_mesh(body, volume):
    model = BodyModel(body, dtype=torch.float64)
    s = sample_surface_by_uv(body, 30000, seed=2)
    pose = full_pose_from_groups(dtype=torch.float64)
    pose[0, J.JOINT_INDEX["left_shoulder"], 2] = -1.0  # arms down towards an A-pose
    pose[0, J.JOINT_INDEX["right_shoulder"], 2] = 1.0
    pose[0, J.JOINT_INDEX["left_elbow"], 1] = 1.2
    pose[0, J.JOINT_INDEX["right_knee"], 0] = 1.0
    pose[0, J.JOINT_INDEX["left_hip"], 0] = -0.6
    pose[0, J.JOINT_INDEX["spine2"], 1] = 0.4
    pose[0, J.JOINT_INDEX["head"], 0] = 0.3
    for name in ("left_index2", "left_middle2", "right_thumb2"):
        pose[0, J.JOINT_INDEX[name], 2] = 0.8
    out = model(full_pose=pose)
    truth = s.points(out.vertices[0].numpy(), body.faces)
    canon = torch.as_tensor(s.points(body.v_template, body.faces))
    w = compute_skinning_weights(body, s, canon.float(), volume).double()
    posed, blended = skin_points(canon[None], w, out.transforms)
    err = np.linalg.norm(posed[0].numpy() - truth, axis=1) * 1000
    print(f"\nposed samples vs posed mesh: mean {err.mean():.2f} mm, p99 {np.percentile(err, 99):.2f} mm, max {err.max():.1f} mm")
    assert err.mean() < 5.0 and np.percentile(err, 99) < 25.0
    assert blended.shape == (1, len(s), 4, 4)
