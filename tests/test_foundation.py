"""Layout-level guarantees: idol_core never needs bpy; conventions round-trip; joint tables."""
from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

import idol_core
from idol_core import conventions as C
from idol_core import rotations as R
from idol_core.body import joints as J

ROOT = Path(__file__).resolve().parents[1]


def test_idol_core_imports_without_bpy():
    """Import every idol_core module in a fresh interpreter where bpy/mathutils cannot import."""
    modules = [m.name for m in pkgutil.walk_packages(idol_core.__path__, "idol_core.")]
    assert len(modules) > 5
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('bpy', 'mathutils', 'bmesh'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import importlib\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        "assert not any(k.split('.')[0] in ('bpy', 'mathutils') for k in sys.modules)\n"
        "print('ok', len(sys.modules))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]


def test_no_bpy_import_in_source():
    offenders = [
        str(p) for p in (ROOT / "idol_core").rglob("*.py")
        if any(line.lstrip().startswith(("import bpy", "from bpy", "import mathutils", "from mathutils"))
               for line in p.read_text().splitlines())
    ]
    assert not offenders, offenders


def test_joint_table():
    assert J.NUM_JOINTS == 55 and J.JOINT_NAMES[0] == "pelvis" and J.JOINT_NAMES[-1] == "right_thumb3"
    assert J.PARENTS[J.JOINT_INDEX["left_index1"]] == J.JOINT_INDEX["left_wrist"]
    assert J.PARENTS[J.JOINT_INDEX["jaw"]] == J.JOINT_INDEX["head"]
    sizes = {g.name: g.size for g in J.POSE_GROUPS}
    assert sizes == {"global_orient": 3, "body_pose": 63, "jaw_pose": 3, "leye_pose": 3, "reye_pose": 3,
                     "left_hand_pose": 45, "right_hand_pose": 45}
    assert sum(sizes.values()) == J.FULL_POSE_SIZE == 165
    assert all(J.JOINT_NAMES[J.MIRROR_INDEX[J.MIRROR_INDEX[i]]] == n for i, n in enumerate(J.JOINT_NAMES))


def test_smplx_blender_frames():
    up, forward, left = np.array([0, 1, 0]), np.array([0, 0, 1]), np.array([1, 0, 0])
    np.testing.assert_allclose(C.points_smplx_to_blender(up), [0, 0, 1])  # y-up -> z-up
    np.testing.assert_allclose(C.points_smplx_to_blender(forward), [0, -1, 0])  # faces -y in Blender
    np.testing.assert_allclose(C.points_smplx_to_blender(left), [1, 0, 0])
    p = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_allclose(C.points_blender_to_smplx(C.points_smplx_to_blender(p)), p)
    # a transform and a quaternion convert consistently with points
    q = R.axis_angle_to_quat(torch.tensor([0.3, -0.5, 0.9], dtype=torch.float64)).numpy()
    m = R.quat_to_matrix(torch.as_tensor(q)).numpy()
    mb = C.matrix_smplx_to_blender(m)
    qb = C.quat_smplx_to_blender(q)
    np.testing.assert_allclose(R.quat_to_matrix(torch.as_tensor(qb)).numpy(), mb, atol=1e-12)
    np.testing.assert_allclose(C.points_smplx_to_blender(p @ m.T), C.points_smplx_to_blender(p) @ mb.T, atol=1e-12)


def test_opencv_blender_camera_roundtrip():
    rng = np.random.default_rng(1)
    rot = R.axis_angle_to_matrix(torch.as_tensor(rng.normal(size=3))).numpy()
    w2c = np.eye(4)
    w2c[:3, :3], w2c[:3, 3] = rot, rng.normal(size=3)
    mw = C.opencv_to_blender_camera_world(w2c)
    np.testing.assert_allclose(C.blender_camera_world_to_opencv(mw), w2c, atol=1e-12)
    # A point in front of the OpenCV camera (+z) lies along the Blender camera's -z axis.
    p_cam = np.array([0.0, 0.0, 2.0, 1.0])
    p_world_smplx = np.linalg.inv(w2c) @ p_cam
    p_world_blender = C.points_smplx_to_blender(p_world_smplx[:3])
    local = np.linalg.inv(mw) @ np.append(p_world_blender, 1)
    np.testing.assert_allclose(local[:3], [0, 0, -2], atol=1e-12)


def test_rotation_roundtrips():
    g = torch.Generator().manual_seed(0)
    aa = torch.randn(100, 3, generator=g, dtype=torch.float64)
    aa = aa / aa.norm(dim=-1, keepdim=True) * torch.rand(100, 1, generator=g, dtype=torch.float64) * 3.1
    m = R.axis_angle_to_matrix(aa)
    assert torch.allclose(R.quat_to_matrix(R.matrix_to_quat(m)), m, atol=1e-10)
    assert torch.allclose(R.matrix_to_axis_angle(m), aa, atol=1e-8)
    assert torch.allclose(R.quat_to_matrix(R.axis_angle_to_quat(aa)), m, atol=1e-10)
    q1, q2 = R.axis_angle_to_quat(aa[:50]), R.axis_angle_to_quat(aa[50:])
    assert torch.allclose(R.quat_to_matrix(R.quat_multiply(q1, q2)), m[:50] @ m[50:], atol=1e-10)
    assert torch.allclose(R.axis_angle_to_matrix(torch.zeros(3)), torch.eye(3))
    mid = R.quat_slerp(q1, q2, torch.full((50, 1), 0.5, dtype=torch.float64))
    d1 = (R.quat_multiply(mid, q1 * torch.tensor([1, -1, -1, -1])))[:, 0].abs()
    d2 = (R.quat_multiply(mid, q2 * torch.tensor([1, -1, -1, -1])))[:, 0].abs()
    assert torch.allclose(d1, d2, atol=1e-10)  # equal angles to both ends
