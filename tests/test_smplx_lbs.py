"""Our SMPL-X loader + LBS against the `smplx` package on a synthetic model file."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from idol_core.body import BodyModel, full_pose_from_groups, joints as J
from idol_core.body.smplx_file import SmplxFileError, load_smplx
from idol_core.io.safe_pickle import UnsafePickleError, safe_load
from synthetic_smplx import write_synthetic_smplx

smplx = pytest.importorskip("smplx")


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("smplx_models")
    write_synthetic_smplx(d / "smplx")  # smplx.create() looks in <dir>/smplx/
    return d


def _random_params(b, seed, dtype):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s, k=0.4: (torch.randn(*s, generator=g) * k).to(dtype)  # noqa: E731
    return dict(
        betas=r(b, 10, k=1.0), expression=r(b, 10, k=1.0), global_orient=r(b, 3), body_pose=r(b, 63),
        jaw_pose=r(b, 3, k=0.2), leye_pose=r(b, 3, k=0.1), reye_pose=r(b, 3, k=0.1),
        left_hand_pose=r(b, 45), right_hand_pose=r(b, 45), transl=r(b, 3, k=1.0),
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("flat_hand_mean", [True, False])
def test_matches_smplx_package(model_dir, dtype, flat_hand_mean):
    b = 4
    theirs = smplx.create(str(model_dir), model_type="smplx", gender="neutral", ext="npz", use_pca=False,
                          num_betas=10, num_expression_coeffs=10, flat_hand_mean=flat_hand_mean, batch_size=b,
                          dtype=dtype)
    ours = BodyModel(load_smplx(model_dir, "neutral"), dtype=dtype)
    p = _random_params(b, seed=1, dtype=dtype)
    with torch.no_grad():
        ref = theirs(**p, return_verts=True)
        pose = full_pose_from_groups(batch=b, dtype=dtype, **{k: p[k] for k in J.POSE_GROUP})
        out = ours(betas=p["betas"], full_pose=pose, transl=p["transl"], expression=p["expression"],
                   add_hands_mean=not flat_hand_mean)
    # smplx.batch_rodrigues adds 1e-8 to the rotation vector before its norm: ~1e-8 m in float64.
    tol = 2e-6 if dtype == torch.float32 else 5e-8
    v_err = (out.vertices - ref.vertices).abs().max().item()
    j_err = (out.joints - ref.joints[:, : J.NUM_JOINTS]).abs().max().item()
    print(f"\n{dtype} flat_hand_mean={flat_hand_mean}: max |dv| = {v_err:.2e} m, max |dj| = {j_err:.2e} m")
    assert v_err < tol and j_err < tol


def test_transforms_move_rest_joints_and_vertices(model_dir):
    m = BodyModel(load_smplx(model_dir), dtype=torch.float64)
    p = _random_params(2, seed=2, dtype=torch.float64)
    pose = full_pose_from_groups(batch=2, dtype=torch.float64, **{k: p[k] for k in J.POSE_GROUP})
    out = m(betas=p["betas"], full_pose=pose, transl=p["transl"])
    # transforms map rest joints to posed joints; joint frames carry world rotations
    rest_h = torch.cat([out.rest_joints, torch.ones_like(out.rest_joints[..., :1])], -1)
    moved = (out.transforms @ rest_h[..., None])[..., :3, 0]
    assert torch.allclose(moved, out.joints, atol=1e-10)
    assert torch.allclose(out.joint_frames[..., :3, :3], out.transforms[..., :3, :3])
    r = out.joint_frames[..., :3, :3]
    assert torch.allclose(r @ r.transpose(-1, -2), torch.eye(3, dtype=r.dtype).expand_as(r), atol=1e-10)


def test_lbs_is_differentiable(model_dir):
    m = BodyModel(load_smplx(model_dir), dtype=torch.float64)
    pose = (torch.randn(1, J.NUM_JOINTS, 3, dtype=torch.float64) * 0.3).requires_grad_()
    betas = torch.zeros(1, 10, dtype=torch.float64, requires_grad=True)
    out = m(betas=betas, full_pose=pose)
    (out.vertices.square().sum() + out.transforms.sum()).backward()
    assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0
    assert torch.isfinite(betas.grad).all() and betas.grad.abs().sum() > 0


def test_pkl_loads_through_restricted_unpickler(model_dir, tmp_path):
    with np.load(model_dir / "smplx" / "SMPLX_NEUTRAL.npz") as z:
        arrays = {k: z[k] for k in z.files}
    (tmp_path / "SMPLX_NEUTRAL.pkl").write_bytes(pickle.dumps(arrays, protocol=2))
    a, b = load_smplx(tmp_path), load_smplx(model_dir)
    np.testing.assert_array_equal(a.v_template, b.v_template)
    np.testing.assert_array_equal(a.posedirs, b.posedirs)


def test_malicious_pickle_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    (tmp_path / "SMPLX_NEUTRAL.pkl").write_bytes(pickle.dumps({"v_template": Evil()}))
    with pytest.raises(UnsafePickleError):
        safe_load(tmp_path / "SMPLX_NEUTRAL.pkl")
    with pytest.raises(UnsafePickleError):
        load_smplx(tmp_path)


def test_missing_and_wrong_files(tmp_path):
    with pytest.raises(SmplxFileError, match="no SMPLX_NEUTRAL"):
        load_smplx(tmp_path)
    np.savez(tmp_path / "SMPLX_NEUTRAL.npz", v_template=np.zeros((3, 3)))
    with pytest.raises(SmplxFileError, match="missing"):
        load_smplx(tmp_path)
