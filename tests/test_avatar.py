"""Avatar assembly, file round-trip/validation and posing against the body mesh."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from idol_core.avatar.avatar import AvatarFileError, load_avatar, save_avatar
from idol_core.avatar.build import build_avatar
from idol_core.avatar.deform import AvatarDeformer
from idol_core.body import BodyModel, joints as J, load_body
from idol_core.body.sampling import sample_surface_by_uv


@pytest.fixture(scope="module")
def body():
    return load_body("free")


@pytest.fixture(scope="module")
def avatar(body):
    s = sample_surface_by_uv(body, 8000, seed=0)
    rng = np.random.default_rng(0)
    betas = rng.uniform(-1.5, 1.5, body.num_betas)
    return build_avatar(body, s, colors=s.uv[:, [0, 1, 0]], betas=betas, meta={"model": "test"})


def test_save_load_roundtrip(avatar, tmp_path):
    save_avatar(tmp_path / "a.npz", avatar)
    back = load_avatar(tmp_path / "a.npz")
    assert back.body_name == avatar.body_name and back.meta == {"model": "test"}
    np.testing.assert_allclose(back.means, avatar.means, atol=1e-6)
    np.testing.assert_array_equal(back.weight_idx, avatar.weight_idx)
    np.testing.assert_allclose(back.dense_weights().sum(1), 1, atol=1e-5)


def test_bad_avatar_files(avatar, tmp_path):
    with pytest.raises(AvatarFileError, match="no such"):
        load_avatar(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(AvatarFileError, match="not a readable"):
        load_avatar(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(AvatarFileError, match="no header"):
        load_avatar(tmp_path / "other.npz")
    bad = np.copy(avatar.means)
    bad[0, 0] = np.nan
    with pytest.raises(AvatarFileError, match="NaN"):
        type(avatar)(**{**vars(avatar), "means": bad})


def test_zero_pose_zero_shape_is_canonical(body, avatar):
    d = AvatarDeformer(avatar, BodyModel(body, torch.float64), torch.float64)
    out = d(torch.zeros(1, J.NUM_JOINTS, 3, dtype=torch.float64), betas=torch.zeros(1, body.num_betas, dtype=torch.float64))
    np.testing.assert_allclose(out.means[0].numpy(), avatar.means, atol=1e-6)  # weights are stored float32
    np.testing.assert_allclose(np.abs((out.quats[0].numpy() * avatar.quats).sum(1)), 1, atol=1e-9)


def test_posed_avatar_follows_posed_mesh(body, avatar):
    """Gaussians with zero offsets sit on the surface: posing them must match posing the mesh."""
    model = BodyModel(body, torch.float64)
    d = AvatarDeformer(avatar, model, torch.float64)
    g = torch.Generator().manual_seed(0)
    pose = torch.randn(2, J.NUM_JOINTS, 3, generator=g, dtype=torch.float64) * 0.25
    transl = torch.tensor([[0.1, 0.2, 3.0], [-0.5, 0.0, 1.0]], dtype=torch.float64)
    betas = torch.as_tensor(avatar.betas)[None]
    out = d(pose, transl=transl)
    mesh = model(betas=betas, full_pose=pose, transl=transl)
    tri = mesh.vertices[:, torch.as_tensor(body.faces[avatar.face])]  # [B, N, 3, 3]
    truth = (tri * torch.as_tensor(avatar.bary)[None, :, :, None]).sum(2)
    err = (out.means - truth).norm(dim=-1) * 1000
    print(f"\navatar vs mesh under random poses: mean {err.mean():.2f} mm, p99 {err.quantile(0.99):.2f} mm")
    assert err.mean() < 8 and err.quantile(0.99) < 30
    assert torch.allclose(out.joints, mesh.joints, atol=1e-9)
    # Rotations: the Gaussian frame's normal axis stays the posed face normal.
    from idol_core.rotations import quat_to_matrix

    normal = quat_to_matrix(out.quats)[..., :, 2]
    e1, e2 = tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :]
    n = torch.cross(e1, e2, dim=-1)
    n = n / n.norm(dim=-1, keepdim=True)
    cos = (normal * n).sum(-1)
    print(f"normal agreement: median cos {cos.median():.4f}, p5 {cos.quantile(0.05):.4f}")
    assert cos.median() > 0.99 and cos.quantile(0.05) > 0.8


def test_shape_edit_reposes(body, avatar):
    d = AvatarDeformer(avatar, BodyModel(body, torch.float64), torch.float64)
    pose = torch.zeros(1, J.NUM_JOINTS, 3, dtype=torch.float64)
    a = d(pose).means
    b = d(pose, betas=torch.zeros(1, body.num_betas, dtype=torch.float64)).means
    assert (a - b).norm(dim=-1).max() > 0.01  # the avatar's own shape differs from zero shape


def test_uv_color_map_roundtrip_and_recolour(avatar):
    from idol_core.avatar.texture import apply_uv_color_map, bake_uv_color_map

    img = bake_uv_color_map(avatar, 512)
    assert img.shape == (512, 512, 3) and np.isfinite(img).all()
    back = apply_uv_color_map(avatar, img)
    err = np.abs(back.colors - avatar.colors).mean()
    print(f"\nUV colour map round trip: mean abs error {err:.4f}")
    assert err < 0.03
    painted = img.copy()
    painted[:256] = (1.0, 0.0, 0.0)  # paint the top half of the UV map red (v > 0.5)
    red = apply_uv_color_map(avatar, painted)
    top = avatar.uv[:, 1] > 0.51
    assert np.allclose(red.colors[top], (1, 0, 0), atol=1e-6)
    assert np.allclose(red.colors[avatar.uv[:, 1] < 0.49], back.colors[avatar.uv[:, 1] < 0.49], atol=1e-6)


def test_numpy_sparse_posing_is_the_deformers(body, avatar):
    """avatar.deform's numpy rule on top-K weights (the add-on's read-back of a posed scene) poses
    the shaped rest like AvatarDeformer: positions to float precision, orientations within 1e-5."""
    from idol_core.avatar.deform import shaped_rest, sparse_blend_quats, sparse_skin_points

    d = AvatarDeformer(avatar, BodyModel(body, torch.float64), torch.float64)
    pose = torch.randn(1, J.NUM_JOINTS, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64) * 0.3
    out = d(pose, transl=torch.tensor([[0.2, -0.1, 2.0]], dtype=torch.float64))
    a = out.transforms[0].numpy()  # [J, 4, 4] shaped rest -> posed
    rest = shaped_rest(avatar, body)
    idx, val = avatar.weight_idx.astype(np.int64), avatar.weight_val
    np.testing.assert_allclose(sparse_skin_points(rest.means, a, idx, val), out.means[0].numpy(), atol=1e-6)
    q = sparse_blend_quats(a[:, :3, :3], idx, val, avatar.quats)
    assert np.abs(np.abs((q * out.quats[0].numpy()).sum(1)) - 1).max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-12)
