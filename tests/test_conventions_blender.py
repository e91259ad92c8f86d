"""Conversions for the avatar's Blender scene: Gaussian orientations and armature bones.

The bone test re-implements Blender's pose evaluation (PoseBone.matrix = parent pose matrix
@ parent rest^-1 @ rest @ basis; deform = pose matrix @ rest^-1) in numpy and checks that
bone_basis_from_smplx reproduces idol_core's SMPL-X skinning transforms for ANY bone rest
orientation (bones pointing at their children, rolled arbitrarily)."""
from __future__ import annotations

import numpy as np
import torch

from idol_core import conventions as C
from idol_core import rotations as R
from idol_core.body import joints as J
from idol_core.body.lbs import transform_chain


def _random_rotations(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    return R.axis_angle_to_matrix(torch.as_tensor(rng.normal(size=(n, 3)) * scale)).numpy()


def _homogeneous(rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    m = np.zeros((*rot.shape[:-2], 4, 4))
    m[..., :3, :3], m[..., :3, 3], m[..., 3, 3] = rot, t, 1.0
    return m


def test_orientation_quats():
    rng = np.random.default_rng(0)
    q = R.axis_angle_to_quat(torch.as_tensor(rng.normal(size=(20, 3)))).numpy()
    qb = C.orientation_quat_smplx_to_blender(q)
    m, mb = (R.quat_to_matrix(torch.as_tensor(x)).numpy() for x in (q, qb))
    # The local axes of the object, seen in Blender, are the SMPL-X axes converted.
    np.testing.assert_allclose(mb, C.SMPLX_TO_BLENDER @ m, atol=1e-12)
    # A Gaussian's covariance converts like a tensor.
    s2 = np.diag([0.01, 0.04, 0.09])
    cov, cov_b = m @ s2 @ np.swapaxes(m, 1, 2), mb @ s2 @ np.swapaxes(mb, 1, 2)
    np.testing.assert_allclose(cov_b, C.SMPLX_TO_BLENDER @ cov @ C.BLENDER_TO_SMPLX, atol=1e-12)
    np.testing.assert_allclose(C.orientation_quat_blender_to_smplx(qb), q, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(qb, axis=-1), 1, atol=1e-12)


def test_bone_basis_reproduces_smplx_skinning():
    rng = np.random.default_rng(1)
    n = J.NUM_JOINTS
    rest_joints = rng.normal(0, 0.3, (n, 3))
    local = _random_rotations(rng, n, 0.5)
    transl = rng.normal(size=3)
    # idol_core's SMPL-X forward kinematics (skinning transforms), converted to Blender.
    _, tr = transform_chain(torch.as_tensor(local)[None], torch.as_tensor(rest_joints)[None], J.PARENTS)
    tr = tr[0].numpy().copy()
    tr[:, :3, 3] += transl
    want = C.matrix_smplx_to_blender(tr)
    # Blender: bones with heads at the converted joints and arbitrary rest rotations.
    heads = C.points_smplx_to_blender(rest_joints)
    bone_rest = _random_rotations(rng, n, 2.0)
    rest = _homogeneous(bone_rest, heads)
    basis_rot = C.bone_basis_from_smplx(local, bone_rest)
    loc = np.zeros((n, 3))
    loc[0] = C.bone_location_from_smplx(transl, bone_rest[0])
    basis = _homogeneous(basis_rot, loc)
    pose = np.zeros((n, 4, 4))
    for j, p in enumerate(J.PARENTS):
        pose[j] = rest[j] @ basis[j] if p < 0 else pose[p] @ np.linalg.inv(rest[p]) @ rest[j] @ basis[j]
    deform = pose @ np.linalg.inv(rest)
    np.testing.assert_allclose(deform, want, atol=1e-10)
    # With rest rotation = SMPLX_TO_BLENDER the basis is the SMPL-X rotation itself.
    np.testing.assert_allclose(C.bone_basis_from_smplx(local, C.SMPLX_TO_BLENDER), local, atol=1e-12)
    # Inverses.
    np.testing.assert_allclose(C.bone_basis_to_smplx(basis_rot, bone_rest), local, atol=1e-12)
    np.testing.assert_allclose(C.bone_location_to_smplx(loc[0], bone_rest[0]), transl, atol=1e-12)


def test_opencv_intrinsics_from_blender_inverts_blender_intrinsics():
    for w, h, fx, cx, cy in ((640, 896, 1100.0, 300.5, 470.25), (1920, 1080, 1500.0, 980.0, 530.0), (512, 512, 400.0, 256.0, 256.0)):
        k = np.array([[fx, 0.0, cx], [0.0, fx, cy], [0.0, 0.0, 1.0]])
        b = C.blender_intrinsics(k, w, h)
        got = C.opencv_intrinsics_from_blender(b["lens"], b["sensor_width"], 24.0, "AUTO", b["shift_x"], b["shift_y"], w, h)
        np.testing.assert_allclose(got, k, atol=1e-9)


def test_opencv_intrinsics_from_blender_fits_and_pixel_aspect():
    # HORIZONTAL always spans the width with sensor_width; VERTICAL spans the height with sensor_height.
    k = C.opencv_intrinsics_from_blender(50.0, 36.0, 24.0, "HORIZONTAL", 0.1, -0.05, 600, 900)
    np.testing.assert_allclose(k, [[50 * 600 / 36, 0, 300 - 0.1 * 600], [0, 50 * 600 / 36, 450 - 0.05 * 600], [0, 0, 1]])
    k = C.opencv_intrinsics_from_blender(50.0, 36.0, 24.0, "VERTICAL", 0.1, 0.2, 600, 400)
    np.testing.assert_allclose(k, [[50 * 400 / 24, 0, 300 - 0.1 * 400], [0, 50 * 400 / 24, 200 + 0.2 * 400], [0, 0, 1]])
    # AUTO on a portrait frame: sensor_width spans the height.
    k = C.opencv_intrinsics_from_blender(36.0, 36.0, 24.0, "AUTO", 0.0, 0.0, 400, 800)
    np.testing.assert_allclose(k[0, 0], 800.0)
    # Pixels twice as wide as tall: the same view in half the columns -> fx halves, fy stays.
    sq = C.opencv_intrinsics_from_blender(50.0, 36.0, 24.0, "HORIZONTAL", 0.0, 0.0, 800, 600)
    wide = C.opencv_intrinsics_from_blender(50.0, 36.0, 24.0, "HORIZONTAL", 0.0, 0.0, 400, 600, 2.0, 1.0)
    np.testing.assert_allclose(wide[0, 0], sq[0, 0] / 2)
    np.testing.assert_allclose(wide[1, 1], sq[1, 1])
    import pytest
    with pytest.raises(ValueError):
        C.opencv_intrinsics_from_blender(50.0, 36.0, 24.0, "DIAGONAL", 0, 0, 10, 10)
