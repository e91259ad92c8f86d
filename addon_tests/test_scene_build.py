"""The avatar in the Blender scene (idol_blender.scene): objects, bones, groups, attributes;
posing checked in numbers against idol_core's AvatarDeformer; save/reopen without idol_core.

The body is synthetic (a UV'd cylinder per bone on a T-pose SMPL-X skeleton, blended weights,
a shape space), so the test needs no model files; the avatar comes from idol_core's own
build_avatar (UV sampling, computed skinning weights, random offsets/rotations)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import bpy
import numpy as np
import pytest
import torch

from conftest import ROOT, blender_env
from evaluated import HAS_EVALUATED_GEOMETRY, evaluated_geometry
from idol_core import conventions as C
from idol_core import quat as Q
from idol_core.avatar.build import build_avatar
from idol_core.avatar.deform import AvatarDeformer, shaped_rest
from idol_core.body import BodyModel, joints as J
from idol_core.body.model import BodyModelData
from idol_core.body.sampling import sample_surface_by_uv
from idol_core.rotations import matrix_to_quat
from idol_blender.scene import build_avatar_objects, pose_bones_to_smplx, smplx_pose_to_pose_bones
from idol_blender.scene import layout as L
from idol_blender.scene import nodes, splats as S

# ---------------------------------------------------------------------------- synthetic body

_SKELETON = {  # SMPL-X frame (y up, facing +z, +x = the body's left); right side mirrored
    "pelvis": (0, 0.95, 0), "left_hip": (0.09, 0.87, 0), "spine1": (0, 1.05, 0), "left_knee": (0.1, 0.5, 0.01),
    "spine2": (0, 1.18, 0), "left_ankle": (0.1, 0.09, -0.02), "spine3": (0, 1.26, 0), "left_foot": (0.1, 0.03, 0.12),
    "neck": (0, 1.45, 0), "left_collar": (0.07, 1.38, 0), "head": (0, 1.56, 0.02), "left_shoulder": (0.18, 1.39, 0),
    "left_elbow": (0.45, 1.39, -0.01), "left_wrist": (0.7, 1.39, 0), "jaw": (0, 1.53, 0.07), "left_eye_smplhf": (0.03, 1.6, 0.09),
}


def synthetic_joints() -> np.ndarray:
    out = np.zeros((J.NUM_JOINTS, 3))
    for j, name in enumerate(J.JOINT_NAMES):
        key = name.replace("right_", "left_")
        if key in _SKELETON:
            x, y, z = _SKELETON[key]
            out[j] = (-x if name.startswith("right_") else x, y, z)
    for side, s in (("left", 1.0), ("right", -1.0)):
        wrist = out[J.JOINT_INDEX[f"{side}_wrist"]]
        for finger, dz in (("index", 0.03), ("middle", 0.01), ("ring", -0.01), ("pinky", -0.03), ("thumb", 0.05)):
            base = wrist + (np.array([0.035 * s, -0.015, 0.045]) if finger == "thumb" else np.array([0.08 * s, 0, dz]))
            for k in (1, 2, 3):
                out[J.JOINT_INDEX[f"{side}_{finger}{k}"]] = base + np.array([0.028 * s * (k - 1), 0, 0])
    return out


def _radius(name: str) -> float:
    table = (("index", 0.009), ("middle", 0.009), ("ring", 0.009), ("pinky", 0.009), ("thumb", 0.009), ("eye", 0.012),
             ("jaw", 0.03), ("head", 0.09), ("wrist", 0.03), ("elbow", 0.045), ("shoulder", 0.045), ("collar", 0.045),
             ("knee", 0.06), ("hip", 0.06), ("ankle", 0.04), ("foot", 0.04))
    return next((r for key, r in table if key in name), 0.12)


def synthetic_body(rings: int = 6, segs: int = 10, num_betas: int = 10) -> BodyModelData:
    """A cylinder per bone (joint -> its child), weights blended with the parent near the joint,
    joints regressed exactly from the first ring, shape space = size, width and small shifts."""
    joints = synthetic_joints()
    verts, faces, uvs, faces_uv, weights, regress = [], [], [], [], [], []
    tile = int(np.ceil(np.sqrt(J.NUM_JOINTS)))
    tails = L.bone_tails(joints)  # any sensible "towards the child" end works
    for j, name in enumerate(J.JOINT_NAMES):
        a, b = joints[j], tails[j]
        axis = (b - a) / np.linalg.norm(b - a)
        ref = np.array([0, 0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0, 0])
        u = np.cross(axis, ref)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        v0, t0, r = len(verts), len(uvs), _radius(name)
        for i in range(rings):
            t = i / (rings - 1)
            for k in range(segs):
                ang = 2 * np.pi * k / segs
                verts.append(a + (b - a) * t + r * (np.cos(ang) * u + np.sin(ang) * v))
                w, p = np.zeros(J.NUM_JOINTS), J.PARENTS[j]
                wp = 0.5 * (1 - t / 0.3) if (t < 0.3 and p >= 0) else 0.0
                w[j] = 1 - wp
                if wp:
                    w[p] = wp
                weights.append(w)
        regress.append(range(v0, v0 + segs))
        tu, tv = (j % tile) / tile, (j // tile) / tile
        uvs += [(tu + 0.9 / tile * k / segs, tv + 0.9 / tile * i / (rings - 1)) for i in range(rings) for k in range(segs + 1)]
        for i in range(rings - 1):
            for k in range(segs):
                q = [v0 + i * segs + k, v0 + i * segs + (k + 1) % segs, v0 + (i + 1) * segs + (k + 1) % segs, v0 + (i + 1) * segs + k]
                qu = [t0 + i * (segs + 1) + k, t0 + i * (segs + 1) + k + 1, t0 + (i + 1) * (segs + 1) + k + 1, t0 + (i + 1) * (segs + 1) + k]
                faces += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
                faces_uv += [[qu[0], qu[1], qu[2]], [qu[0], qu[2], qu[3]]]
    verts = np.array(verts)
    jreg = np.zeros((J.NUM_JOINTS, len(verts)))
    for j, rows in enumerate(regress):
        jreg[j, list(rows)] = 1.0 / len(rows)
    shapedirs = np.zeros((len(verts), 3, num_betas))
    shapedirs[:, :, 0] = 0.04 * verts
    shapedirs[:, 0, 1] = 0.03 * (verts[:, 0] - verts[:, 0].mean())
    shapedirs[:, :, 2:] = np.random.default_rng(0).normal(0, 0.002, (3, num_betas - 2))[None]
    return BodyModelData(name="synthetic", v_template=verts, faces=np.array(faces), shapedirs=shapedirs, j_regressor=jreg,
                         lbs_weights=np.array(weights), uv=np.array(uvs), faces_uv=np.array(faces_uv))


def synthetic_avatar(body: BodyModelData, n: int, seed: int = 0, colors=None):
    rng = np.random.default_rng(seed)
    s = sample_surface_by_uv(body, n, seed=seed)
    return build_avatar(body, s, colors=s.uv[:, [0, 1, 0]] if colors is None else np.broadcast_to(colors, (len(s), 3)),
                        betas=np.linspace(-1.5, 1.5, body.num_betas), offsets=rng.normal(0, 0.004, (len(s), 3)),
                        rotation_aa=rng.normal(0, 1.0, (len(s), 3)), opacities=rng.uniform(0.2, 1.0, len(s)))


# ---------------------------------------------------------------------------- helpers

def evaluated_instances(obj) -> dict[str, np.ndarray]:
    """The GN display's instances (splats mode): positions, wxyz rotations, scales [N, ...]."""
    m = evaluated_geometry(obj).transforms
    scale = np.linalg.norm(m[:, :3, :3], axis=1)
    rot = matrix_to_quat(torch.as_tensor(m[:, :3, :3] / scale[:, None, :])).numpy()
    return {"positions": m[:, :3, 3], "rotations": rot, "scales": scale}


def evaluated_points(obj) -> dict[str, np.ndarray]:
    geom = evaluated_geometry(obj)
    return {"positions": geom.point_positions, "radius": geom.point_radius}


def quat_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between wxyz rotations (float64, robust for tiny angles)."""
    rel = Q.mul(a * np.array([1.0, -1.0, -1.0, -1.0]), b)
    return np.degrees(2 * np.arctan2(np.linalg.norm(rel[:, 1:], axis=1), np.abs(rel[:, 0])))


def posed_by_idol_core(avatar, body, pose: np.ndarray, transl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """idol_core's posing, converted to the Blender frame: (positions [N, 3], orientations wxyz [N, 4])."""
    d = AvatarDeformer(avatar, BodyModel(body, torch.float64), torch.float64)
    with torch.no_grad():
        out = d(torch.as_tensor(pose)[None], transl=torch.as_tensor(transl)[None])
    return C.points_smplx_to_blender(out.means[0].numpy()), C.orientation_quat_smplx_to_blender(out.quats[0].numpy())


TEST_POSE = {"pelvis": (0.1, 0.3, -0.2), "spine2": (0.3, 0.0, 0.2), "left_shoulder": (0.2, 0.1, -0.9),
             "left_elbow": (0.0, -1.2, 0.0), "right_knee": (1.0, 0.0, 0.0), "head": (0.0, 0.5, 0.2), "left_index1": (0.0, 0.0, 0.8)}
TEST_TRANSL = np.array([0.1, 0.2, -0.3])


def test_pose() -> np.ndarray:
    pose = np.zeros((J.NUM_JOINTS, 3))
    for name, aa in TEST_POSE.items():
        pose[J.JOINT_INDEX[name]] = aa
    return pose


test_pose.__test__ = False  # a helper, not a test


@pytest.fixture(scope="module")
def body():
    return synthetic_body()


@pytest.fixture(scope="module")
def avatar(body):
    return synthetic_avatar(body, 3000)


@pytest.fixture
def built(factory_scene, avatar, body):
    return build_avatar_objects(avatar, "test", body=body, points_mode=False)


# ---------------------------------------------------------------------------- tests

def test_objects_bones_and_groups(built, avatar, body):
    rig, sp = built
    assert (rig.name, sp.name, rig.type, sp.type) == ("test_rig", "test_splats", 'ARMATURE', 'MESH')
    bones = rig.data.bones
    assert len(bones) == J.NUM_JOINTS and {b.name for b in bones} == set(J.JOINT_NAMES)
    for j, name in enumerate(J.JOINT_NAMES):
        parent = bones[name].parent
        assert (parent.name if parent else None) == (J.JOINT_NAMES[J.PARENTS[j]] if J.PARENTS[j] >= 0 else None)
    # Rest pose = the shaped T-pose: heads at the shaped rest joints.
    rest = shaped_rest(avatar, body)
    heads = np.array([bones[n].head_local for n in J.JOINT_NAMES])
    np.testing.assert_allclose(heads, C.points_smplx_to_blender(rest.joints), atol=1e-6)
    assert np.abs(rest.joints - avatar.rest_joints).max() > 1e-3, "the shape must move the joints"
    # Vertex groups: the 55 joints, in order, holding the avatar's weights.
    assert [g.name for g in sp.vertex_groups] == list(J.JOINT_NAMES)
    n = avatar.num_gaussians
    r = S.num_records(sp.data)
    assert 0 < r < n and len(sp.data.vertices) == n + r + L.num_probe_verts() and S.num_gaussians(sp) == n
    dense = avatar.dense_weights()
    for i in (0, 1, n // 2, n - 1):
        got = np.zeros(J.NUM_JOINTS)
        for g in sp.data.vertices[i].groups:
            got[g.group] = g.weight
        np.testing.assert_allclose(got, dense[i], atol=1e-6)
    record = sp.data.vertices[n]
    assert len(record.groups) == 0 and record.hide  # rotation records: no weights, hidden
    probe = sp.data.vertices[n + r + 3 * 20 + 1]
    assert [(g.group, g.weight) for g in probe.groups] == [(20, 1.0)]
    assert [m.type for m in sp.modifiers] == ['ARMATURE', 'NODES']
    assert sp.modifiers[0].object == rig and sp.parent == rig
    assert sp.modifiers[1].node_group.name == nodes.GROUP_NAME
    assert not nodes.get_modifier_input(sp.modifiers[1], "Points Mode")  # built with points_mode=False
    assert nodes.get_modifier_input(sp.modifiers[1], "Splat Size") == 1.0


def test_attributes_and_rest_display(built, avatar, body):
    _, sp = built
    mesh = sp.data
    kinds = {a.name: (a.data_type, a.domain) for a in mesh.attributes}
    assert kinds[L.ATTR_COLOR] == ('FLOAT_COLOR', 'POINT')
    assert kinds[L.ATTR_SCALE] == ('FLOAT_VECTOR', 'POINT')
    assert kinds[L.ATTR_ROTATION] == ('QUATERNION', 'POINT')
    assert kinds[L.ATTR_OPACITY] == ('FLOAT', 'POINT')
    assert mesh.color_attributes.active_color_name == L.ATTR_COLOR
    n = avatar.num_gaussians
    np.testing.assert_allclose(S.read_attribute(mesh, L.ATTR_OPACITY, 1, n), avatar.opacities, atol=1e-6)
    np.testing.assert_allclose(S.read_attribute(mesh, L.ATTR_SCALE, 3, n), avatar.scales, rtol=1e-6)
    from idol_core.io.images import srgb_to_linear
    np.testing.assert_allclose(S.read_attribute(mesh, L.ATTR_COLOR, 4, n)[:, :3], srgb_to_linear(avatar.colors), atol=1e-6)
    # At rest the display shows the shaped canonical Gaussians, converted to Blender.
    got = evaluated_instances(sp)
    rest = shaped_rest(avatar, body)
    assert len(got["positions"]) == n
    np.testing.assert_allclose(got["positions"], C.points_smplx_to_blender(rest.means), atol=1e-6)
    assert quat_angle_deg(got["rotations"], C.orientation_quat_smplx_to_blender(avatar.quats)).max() < 0.01
    np.testing.assert_allclose(got["scales"], avatar.scales, rtol=1e-5)


def _check_pose_against_idol_core(rig, sp, avatar, body, label: str) -> None:
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    want_p, want_q = posed_by_idol_core(avatar, body, pose, TEST_TRANSL)
    got = evaluated_instances(sp)
    moved = np.linalg.norm(want_p - C.points_smplx_to_blender(shaped_rest(avatar, body).means), axis=1)
    assert np.median(moved) > 0.1  # the pose really moves things
    pos_err = np.linalg.norm(got["positions"] - want_p, axis=1) * 1000  # mm
    rot_err = quat_angle_deg(got["rotations"], want_q)
    single = avatar.weight_val.max(1) >= 0.99
    print(f"\nBlender vs idol_core, {label} ({avatar.num_gaussians} Gaussians): position max {pos_err.max():.4f} mm; "
          f"rotation max {rot_err[single].max():.4f} deg (single dominant weight >= 0.99, {single.sum()}), "
          f"all: max {rot_err.max():.3f} mean {rot_err.mean():.3f} p99 {np.percentile(rot_err, 99):.3f} deg")
    assert pos_err.max() < 1.0
    assert rot_err[single].max() < 1.0
    # blended: Gram-Schmidt vs idol_core's Shepperd. Measured (bpy 5.0.1): max 3.1 / 3.3 deg, p99 1.8 / 2.5 deg,
    # mean 0.08 / 0.22 deg (synthetic / free body)
    assert rot_err.max() < 4.0 and np.percentile(rot_err, 99) < 3.0 and rot_err.mean() < 0.5
    np.testing.assert_allclose(got["scales"], avatar.scales, rtol=1e-5)
    # The fast points mode shows the same positions, radius = mean scale.
    nodes.set_points_mode(sp, True)
    assert nodes.get_modifier_input(sp.modifiers["IDOL Splats"], "Points Mode")
    pts = evaluated_points(sp)
    assert np.linalg.norm(pts["positions"] - want_p, axis=1).max() < 1e-3
    np.testing.assert_allclose(pts["radius"], avatar.scales.mean(1), rtol=1e-5)


def test_pose_matches_avatar_deformer(built, avatar, body):
    _check_pose_against_idol_core(*built, avatar, body, "synthetic body")


def test_pose_matches_avatar_deformer_free_body(factory_scene):
    from idol_core.body import load_body

    free = load_body("free")
    av = synthetic_avatar(free, 4000, seed=1)
    rig, sp = build_avatar_objects(av, "free", body=free, points_mode=False)
    _check_pose_against_idol_core(rig, sp, av, free, "free body")


def test_pose_roundtrip(built):
    rig, _ = built
    rng = np.random.default_rng(3)
    pose = rng.normal(0, 0.6, (J.NUM_JOINTS, 3))
    transl = rng.normal(size=3)
    smplx_pose_to_pose_bones(rig, pose, transl)
    back, back_t = pose_bones_to_smplx(rig)
    from idol_core.rotations import axis_angle_to_matrix
    np.testing.assert_allclose(axis_angle_to_matrix(torch.as_tensor(back)).numpy(),
                               axis_angle_to_matrix(torch.as_tensor(pose)).numpy(), atol=1e-5)
    np.testing.assert_allclose(back_t, transl, atol=1e-5)
    smplx_pose_to_pose_bones(rig, np.zeros((J.NUM_JOINTS, 3)), keyframe=1)
    assert rig.animation_data and rig.animation_data.action is not None


_REOPEN_SCRIPT = """
import importlib.abc, json, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("idol_core", "idol_blender", "torch"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
sys.path = [p for p in sys.path if p not in ("", {root!r})]
import bpy, numpy as np
bpy.ops.wm.open_mainfile(filepath={blend!r})
sp, rig = bpy.data.objects["test_splats"], bpy.data.objects["test_rig"]
sys.path.append({helpers!r})
from evaluated import evaluated_geometry  # (bpy and numpy only)
def instances():
    return evaluated_geometry(sp).transforms.tolist()
posed = instances()
for pb in rig.pose.bones:
    pb.rotation_quaternion = (1, 0, 0, 0); pb.location = (0, 0, 0)
rest = instances()
mods = [m.name for m in sys.modules if m.split(".")[0] in ("idol_core", "idol_blender")]
json.dump({{"posed": posed, "rest": rest, "modules": mods, "drivers": [o.name for o in bpy.data.objects if o.animation_data and o.animation_data.drivers]}}, open({out!r}, "w"))
"""


def test_save_reopen_without_idol_core(built, avatar, body, tmp_path):
    """A fresh Blender (no add-on, idol_core/idol_blender/torch not importable) opens the file,
    shows the saved pose, and re-poses the splats live."""
    rig, sp = built
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    want = evaluated_instances(sp)
    blend, out = tmp_path / "avatar.blend", tmp_path / "out.json"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    script = _REOPEN_SCRIPT.format(root=str(ROOT), blend=str(blend), out=str(out), helpers=str(ROOT / "addon_tests"))
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], cwd=tmp_path, env=blender_env(tmp_path / "user"),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text())
    assert res["modules"] == [] and res["drivers"] == []
    posed, rest = np.array(res["posed"]), np.array(res["rest"])
    np.testing.assert_allclose(posed[:, :3, 3], want["positions"], atol=1e-6)
    scale = np.linalg.norm(posed[:, :3, :3], axis=1)
    rot = matrix_to_quat(torch.as_tensor(posed[:, :3, :3] / scale[:, None, :])).numpy()
    assert quat_angle_deg(rot, want["rotations"]).max() < 0.01
    np.testing.assert_allclose(rest[:, :3, 3], C.points_smplx_to_blender(shaped_rest(avatar, body).means), atol=1e-6)


def test_failed_build_leaves_scene_untouched(factory_scene, avatar, body, monkeypatch):
    from idol_blender.scene import build as B

    before = {k: set(getattr(bpy.data, k).keys()) for k in ("objects", "meshes", "armatures")}

    def boom(*a, **k):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(B, "add_display_modifier", boom)
    with pytest.raises(RuntimeError, match="simulated"):
        build_avatar_objects(avatar, "broken", body=body)
    assert {k: set(getattr(bpy.data, k).keys()) for k in before} == before


def test_second_avatar_gets_unique_names_and_shares_display(built, avatar, body):
    rig2, sp2 = build_avatar_objects(avatar, "test", body=body)
    assert (rig2.name, sp2.name) == ("test_rig.001", "test_splats.001")
    assert sp2.modifiers[0].object == rig2
    assert [g.name for g in bpy.data.node_groups].count(nodes.GROUP_NAME) == 1
    assert [m.name for m in bpy.data.materials].count(nodes.MATERIAL_NAME) == 1


def test_file_with_an_older_display_gets_one_new_copy(built, avatar, body):
    """A file from an older add-on holds version-1 'IDOL Splats': new avatars share ONE current
    copy (not one each), the old avatar keeps its own group, the material stays shared."""
    _, sp = built
    old = sp.modifiers["IDOL Splats"].node_group
    old["idol_version"] = 1
    _, a = build_avatar_objects(avatar, "second", body=body)
    _, b = build_avatar_objects(avatar, "third", body=body)
    new = a.modifiers["IDOL Splats"].node_group
    assert new is not old and new.get("idol_version") == nodes.VERSION
    assert b.modifiers["IDOL Splats"].node_group is new and sp.modifiers["IDOL Splats"].node_group is old
    assert len(bpy.data.node_groups) == 2 and [m.name for m in bpy.data.materials].count(nodes.MATERIAL_NAME) == 1


def test_sync_rotation_weights_from_groups(built, avatar):
    _, sp = built
    n = avatar.num_gaussians
    for name in L.ATTR_WEIGHT_VALUE:
        S._set_attribute(sp.data, name, 'FLOAT', np.zeros(len(sp.data.vertices)))
    S.sync_rotation_weights(sp)
    idx, val = S.top_k(avatar.weight_idx, avatar.weight_val)
    got_v = np.stack([S.read_attribute(sp.data, a, 1, n) for a in L.ATTR_WEIGHT_VALUE], 1)
    got_j = np.stack([S.read_attribute(sp.data, a, 1, n) for a in L.ATTR_WEIGHT_JOINT], 1)
    dense_want, dense_got = np.zeros((n, J.NUM_JOINTS)), np.zeros((n, J.NUM_JOINTS))
    rows = np.repeat(np.arange(n), L.ROTATION_WEIGHTS)
    np.add.at(dense_want, (rows, idx.ravel()), val.ravel())
    np.add.at(dense_got, (rows, got_j.astype(int).ravel()), got_v.ravel())
    np.testing.assert_allclose(dense_got, dense_want, atol=1e-6)


def test_painted_weights_move_and_turn_after_sync(built, avatar, body):
    """Weights painted onto the vertex groups: positions follow at once; after
    sync_rotation_weights the rotation records are rebuilt (their count changes) and the
    display turns the repainted Gaussians with their new joint, as idol_core does."""
    import dataclasses

    rig, sp = built
    n, r0 = avatar.num_gaussians, S.num_records(sp.data)
    elbow = J.JOINT_INDEX["left_elbow"]
    painted = np.arange(0, n, 7)  # every 7th Gaussian: all weight to the left elbow
    groups = sp.vertex_groups
    for i in painted.tolist():
        for gid in [g.group for g in sp.data.vertices[i].groups]:  # indices first: removing invalidates the elements
            groups[gid].remove([i])
        groups[elbow].add([i], 1.0, 'REPLACE')
    S.sync_rotation_weights(sp)
    assert S.num_gaussians(sp) == n and S.num_records(sp.data) != r0
    assert len(sp.data.vertices) == n + S.num_records(sp.data) + L.num_probe_verts()
    probe = sp.data.vertices[n + S.num_records(sp.data) + 3 * 20 + 1]
    assert [(g.group, g.weight) for g in probe.groups] == [(20, 1.0)]
    np.testing.assert_allclose(S.read_attribute(sp.data, L.ATTR_SCALE, 3, n), avatar.scales, rtol=1e-6)
    widx, wval = avatar.weight_idx.copy(), avatar.weight_val.copy()
    others = [j for j in range(J.NUM_JOINTS) if j != elbow][: widx.shape[1] - 1]
    widx[painted], wval[painted] = [elbow, *others], 0.0  # distinct joints: dense_weights() scatters
    wval[painted, 0] = 1.0
    repainted = dataclasses.replace(avatar, weight_idx=widx, weight_val=wval)
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    want_p, want_q = posed_by_idol_core(repainted, body, pose, TEST_TRANSL)
    got = evaluated_instances(sp)
    assert np.linalg.norm(got["positions"] - want_p, axis=1).max() * 1000 < 1.0
    assert quat_angle_deg(got["rotations"][painted], want_q[painted]).max() < 1.0
    assert quat_angle_deg(got["rotations"], want_q).mean() < 0.5


def test_cycles_render_shows_the_avatar_colour(factory_scene, body, tmp_path):
    """The materials read the colour attribute (instancer / point cloud): an avatar of one sRGB
    colour renders that colour, scene-linear in the EXR, in all three display modes (Gaussian:
    where the overlapping quads' falloffs add up to opaque)."""
    av = synthetic_avatar(body, 1500, colors=(0.8, 0.4, 0.2))
    av.opacities[:] = 1.0
    rig, sp = build_avatar_objects(av, "render", body=body)
    nodes.set_display_input(sp, "Splat Size", 2.0)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0.0, -1.2, 1.3), (np.radians(90), 0.0, 0.0)
    scene.camera = cam
    scene.render.engine = 'CYCLES'
    scene.cycles.samples, scene.cycles.device = 4, 'CPU'
    scene.render.resolution_x = scene.render.resolution_y = 40
    scene.render.film_transparent = True
    scene.view_settings.view_transform = 'Standard'
    scene.render.image_settings.file_format = 'OPEN_EXR'  # linear: no display encoding in the way
    from idol_core.io.images import srgb_to_linear
    want = srgb_to_linear(np.array([0.8, 0.4, 0.2]))
    scene.cycles.transparent_max_bounces = 128  # Gaussian mode: many overlapping quads (docs/BLENDER_SCENE.md)
    for mode in ('SPLATS', 'POINTS', 'GAUSSIAN'):
        nodes.set_display_mode(sp, mode)
        scene.render.filepath = str(tmp_path / f"render_{mode}.exr")
        bpy.ops.render.render(write_still=True)
        img = bpy.data.images.load(scene.render.filepath)
        px = np.array(img.pixels[:]).reshape(40, 40, 4)
        bpy.data.images.remove(img)
        solid = px[..., 3] > 0.999
        assert solid.sum() > 20, f"{mode}: nothing rendered"
        np.testing.assert_allclose(np.median(px[solid][:, :3], axis=0), want, rtol=0.05, atol=0.005)


def test_addon_enable_disable_with_avatar_in_scene(addon, avatar, body):
    """The scene package registers nothing: the add-on still enables/disables cleanly around a
    built avatar, and the avatar keeps evaluating after the add-on is gone."""
    import addon_utils

    from conftest import ADDON, _raise
    rig, sp = build_avatar_objects(avatar, "reg", body=body)
    addon_utils.disable(ADDON, default_set=True, handle_error=_raise)
    addon_utils.enable(ADDON, default_set=True, handle_error=_raise)
    addon_utils.disable(ADDON, default_set=True, handle_error=_raise)
    assert len(evaluated_instances(sp)["positions"]) == avatar.num_gaussians
    addon_utils.enable(ADDON, default_set=True, handle_error=_raise)  # the fixture disables it again


def test_bones_point_at_their_children_and_build_into_unlinked_collection(factory_scene, avatar, body):
    """Display layout (bones towards the child, Z to the front) and a target collection that is
    not in the view layer (the rig is linked to the scene only while its bones are made)."""
    coll = bpy.data.collections.new("elsewhere")  # not linked to the scene
    rig, sp = build_avatar_objects(avatar, "away", collection=coll, body=body)
    assert set(coll.objects) == {rig, sp} and rig.name not in bpy.context.scene.collection.objects
    bones = rig.data.bones
    for bone, child in (("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("spine1", "spine2"), ("right_knee", "right_ankle")):
        y = np.array(bones[bone].matrix_local.col[1][:3])
        d = np.array(bones[child].head_local) - np.array(bones[bone].head_local)
        assert y @ d / np.linalg.norm(d) > 0.999
        z = np.array(bones[bone].matrix_local.col[2][:3])
        assert z @ np.array([0.0, -1.0, 0.0]) > 0.9  # faces the character's front


# ---------------------------------------------------------------------------- Gaussian mode

def _camera(scene, location=(0.3, -2.5, 1.4), rotation=(np.radians(85), 0.0, np.radians(6))):
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = location, rotation
    scene.camera = cam
    return cam


def evaluated_transforms(obj) -> np.ndarray:
    """[N, 4, 4] instance transforms of the evaluated display (object space)."""
    return evaluated_geometry(obj).transforms


def test_display_mode_switch_builds_the_node_setup(built):
    """One call per mode; the Gaussian mode instances one icosahedron proxy per Gaussian (its
    inscribed sphere at PROXY_SIGMA standard deviations, the IDOL Gaussian material); points
    and splats modes unchanged."""
    _, sp = built
    mod = sp.modifiers["IDOL Splats"]
    tree = mod.node_group
    assert tree.get("idol_version") == nodes.VERSION == 4
    kinds = {n.bl_idname for n in tree.nodes}
    assert {'GeometryNodeInputActiveCamera', 'GeometryNodeMeshIcoSphere'} <= kinds
    n = S.num_gaussians(sp)
    assert nodes.get_display_mode(sp) == 'SPLATS'
    for mode in ('GAUSSIAN', 'POINTS', 'SPLATS', 'GAUSSIAN'):
        nodes.set_display_mode(sp, mode)
        assert nodes.get_display_mode(sp) == mode
        geom = evaluated_geometry(sp)
        if mode == 'POINTS':
            assert geom.num_instances == 0
            assert len(geom.point_positions) == n
            continue
        assert geom.num_instances == n
        assert len(geom.references) == 1
        mesh = geom.references[0]
        assert mesh.polygons == 20  # ico sphere, subdivisions 1 (splats: Sphere Detail 1)
        co = mesh.attributes["position"].astype(np.float64)
        radius = np.linalg.norm(co, axis=1)
        np.testing.assert_allclose(radius, nodes.PROXY_RADIUS if mode == 'GAUSSIAN' else 1.0, rtol=1e-4)
        if mode == 'GAUSSIAN':  # the faces' distance from the centre: the proxy contains the PROXY_SIGMA ball
            tri = co[np.array(mesh.faces)]
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            inner = np.abs(np.einsum("ni,ni->n", normal / np.linalg.norm(normal, axis=1, keepdims=True), tri[:, 0]))
            np.testing.assert_allclose(inner, nodes.PROXY_SIGMA, rtol=1e-4)
    # the proxies get the Gaussian material (evaluated instance meshes do not expose their material
    # slots to Python: follow the links from the Set Material node)
    setmat = [n for n in tree.nodes if n.bl_idname == 'GeometryNodeSetMaterial'
              and n.inputs["Material"].default_value is not None and n.inputs["Material"].default_value.name == nodes.GAUSSIAN_MATERIAL_NAME]
    assert len(setmat) == 1
    ico = setmat[0].inputs["Geometry"].links[0].from_node
    assert ico.bl_idname == 'GeometryNodeMeshIcoSphere' and ico.inputs["Radius"].default_value == pytest.approx(nodes.PROXY_RADIUS)
    assert setmat[0].outputs[0].links[0].to_node.bl_idname == 'GeometryNodeInstanceOnPoints'
    with pytest.raises(ValueError):
        nodes.set_display_mode(sp, 'BOGUS')


def test_gaussian_material_reads_existing_attributes(built):
    """Every attribute the Gaussian material reads exists on the evaluated display where the
    material looks for it (instancer: colour + opacity per Gaussian), and the blend and culling
    settings are the ones this Blender has."""
    _, sp = built
    nodes.set_display_mode(sp, 'GAUSSIAN')
    mat = bpy.data.materials[nodes.GAUSSIAN_MATERIAL_NAME]
    reads = {(n.attribute_type, n.attribute_name) for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeAttribute'}
    assert reads == {('INSTANCER', L.DISPLAY_COLOR), ('INSTANCER', L.DISPLAY_OPACITY)}
    geom = evaluated_geometry(sp)
    n = S.num_gaussians(sp)
    assert geom.num_instances == n
    if HAS_EVALUATED_GEOMETRY:  # (4.2's Python has no access to instance attributes)
        col, op = geom.instance_attributes[L.DISPLAY_COLOR], geom.instance_attributes[L.DISPLAY_OPACITY]
        np.testing.assert_allclose(col, S.read_attribute(sp.data, L.ATTR_COLOR, 4, n), atol=1e-6)
        np.testing.assert_allclose(op[:, 0], S.read_attribute(sp.data, L.ATTR_OPACITY, 1, n), atol=1e-6)
    assert mat.use_backface_culling
    if hasattr(mat, "surface_render_method"):
        assert mat.surface_render_method == nodes.GAUSSIAN_RENDER_METHOD
    else:
        assert mat.blend_method in ('HASHED', 'BLEND')


def test_gaussian_proxies_follow_the_pose_and_the_low_pass(built, avatar, body):
    """Posed: the proxies sit at idol_core's posed centres with idol_core's posed orientations
    (the splats mode's tolerances) and the Gaussian's scales, plus 3DGS's 0.3 px^2 low-pass at
    the scene camera's pixel size added isotropically: S'^2 = S^2 + 0.3 (distance x pixel)^2,
    distance from the camera to the posed pelvis; moving the camera changes only that."""
    rig, sp = built
    cam = _camera(bpy.context.scene)
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    want_p, want_q = posed_by_idol_core(avatar, body, pose, TEST_TRANSL)
    nodes.set_display_mode(sp, 'GAUSSIAN')
    got = evaluated_instances(sp)
    pos_err = np.linalg.norm(got["positions"] - want_p, axis=1) * 1000  # mm
    rot_err = quat_angle_deg(got["rotations"], want_q)
    single = avatar.weight_val.max(1) >= 0.99
    print(f"\nGaussian mode vs idol_core: position max {pos_err.max():.4f} mm; rotation max {rot_err[single].max():.4f} deg "
          f"(single weight), all: max {rot_err.max():.3f} mean {rot_err.mean():.3f} deg")
    assert pos_err.max() < 1.0 and rot_err[single].max() < 1.0
    assert rot_err.max() < 4.0 and np.percentile(rot_err, 99) < 3.0 and rot_err.mean() < 0.5
    pixel = nodes.camera_pixel_angle(bpy.context.scene)
    assert nodes.get_modifier_input(sp.modifiers["IDOL Splats"], "Pixel Angle") == pytest.approx(pixel, rel=1e-6)
    r = bpy.context.scene.render
    f_px = bpy.context.scene.camera.data.lens / 36.0 * max(r.resolution_x, r.resolution_y) * r.resolution_percentage / 100
    assert pixel == pytest.approx(1 / f_px, rel=1e-6)  # sensor fit AUTO, 36 mm across the longer side

    def want_scales(camera):  # one distance for the avatar: camera to the posed pelvis
        c = np.array(sp.matrix_world.inverted() @ camera.matrix_world.translation)
        pelvis = np.array(sp.matrix_world.inverted() @ rig.matrix_world @ rig.pose.bones["pelvis"].head)
        dist = np.linalg.norm(pelvis - c)
        each = np.linalg.norm(got["positions"] - c, axis=1)
        assert np.abs(each / dist - 1).max() < 0.3  # within a body of the Gaussians' own distances
        return np.sqrt(avatar.scales ** 2 + nodes.DILATION_PX2 * (dist * pixel) ** 2)

    np.testing.assert_allclose(got["scales"], want_scales(cam), rtol=1e-5)
    assert np.all(got["scales"] > avatar.scales)
    cam.location = (-2.5, 0.0, 1.0)  # the camera moves: the low-pass follows its distance, nothing else changes
    cam.rotation_euler = (np.radians(90), 0.0, np.radians(-90))
    moved = evaluated_instances(sp)
    np.testing.assert_allclose(moved["scales"], want_scales(cam), rtol=1e-5)
    np.testing.assert_allclose(moved["positions"], got["positions"], atol=1e-7)
    assert quat_angle_deg(moved["rotations"], got["rotations"]).max() < 1e-3
    nodes.set_display_input(sp, "Pixel Angle", 0.0)  # no low-pass: the Gaussian's own scales
    np.testing.assert_allclose(evaluated_instances(sp)["scales"], avatar.scales, rtol=1e-5)


def _projected_alpha(m: np.ndarray, opacity: np.ndarray, pix: np.ndarray, axis_u: np.ndarray, axis_v: np.ndarray) -> np.ndarray:
    """Reference for an orthographic view: each proxy's Gaussian (instance matrix m [N, 4, 4],
    local unit = 1 sigma) projected onto the image plane spanned by axis_u, axis_v (world),
    2D covariance A A^T with A = [u v]^T M (the local-affine projection), composited
    1 - prod(1 - alpha) at the pixel centres pix [H, W, 2] (plane coordinates). -> [H, W]."""
    uv = np.stack([axis_u, axis_v])  # [2, 3]
    A = uv[None] @ m[:, :3, :3]  # [N, 2, 3]
    cov = A @ np.swapaxes(A, 1, 2)
    centre = m[:, :3, 3] @ uv.T  # [N, 2]
    d = pix[None] - centre[:, None, None, :]  # [N, H, W, 2]
    q = np.einsum("nhwi,nij,nhwj->nhw", d, np.linalg.inv(cov), d)
    alpha = np.minimum(opacity[:, None, None] * np.exp(-0.5 * q), 1.0)
    return 1.0 - np.prod(1.0 - alpha, axis=0)


def test_gaussian_mode_renders_the_projected_gaussians_from_any_side(factory_scene, body, tmp_path):
    """The material's ray evaluation in a real render (Cycles, orthographic cameras from the
    front and from the side, film transparent): the rendered alpha matches the Gaussians'
    projected 2D covariances composited in numpy, from both views (the proxies are not oriented
    towards any camera, so any view, the viewport's included, sees the projected ellipses)."""
    av = synthetic_avatar(body, 40, seed=3)
    rig, sp = build_avatar_objects(av, "ray", body=body)
    scene = bpy.context.scene
    cam = _camera(scene)
    cam.data.type = 'ORTHO'
    nodes.set_display_mode(sp, 'GAUSSIAN')  # orthographic: Pixel Angle 0, no low-pass
    m = evaluated_transforms(sp)
    m = np.einsum("ij,njk->nik", np.array(sp.matrix_world), m)
    opacity = S.read_attribute(sp.data, L.ATTR_OPACITY, 1)[: len(m)]
    scene.render.engine = 'CYCLES'
    scene.cycles.samples, scene.cycles.device = 256, 'CPU'  # Cycles samples transparency: noise ~ 0.5 / sqrt(256)
    scene.cycles.use_denoising = False
    scene.cycles.transparent_max_bounces = 128
    scene.cycles.filter_width = 0.01  # point samples at the pixel centres
    size = 96  # the 40 Gaussians' standard deviations: ~1 - 10 px
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.film_transparent = True
    scene.render.image_settings.file_format = 'OPEN_EXR'
    lo, hi = m[:, :3, 3].min(0), m[:, :3, 3].max(0)
    centre = (lo + hi) / 2
    for name, yaw in (("front", 0.0), ("side", 90.0)):
        t = np.radians(yaw)
        forward = np.array([-np.sin(t), np.cos(t), 0.0])  # camera looks along this (front: +y)
        right, up = np.array([np.cos(t), np.sin(t), 0.0]), np.array([0.0, 0.0, 1.0])
        cam.location = centre - 3.0 * forward
        cam.rotation_euler = (np.radians(90), 0.0, t)
        cam.data.ortho_scale = float(max(hi - lo) * 1.2)
        scene.render.filepath = str(tmp_path / f"{name}.exr")
        bpy.ops.render.render(write_still=True)
        img = bpy.data.images.load(scene.render.filepath)
        got = np.array(img.pixels[:]).reshape(size, size, 4)[::-1, :, 3]  # rows bottom-up -> top-down
        bpy.data.images.remove(img)
        step = cam.data.ortho_scale / size
        coords = (np.arange(size) + 0.5) * step - cam.data.ortho_scale / 2
        pix = np.stack(np.meshgrid(coords + right @ centre, -coords + up @ centre), -1)  # [H, W, (u, v)]
        want = _projected_alpha(m, opacity, pix, right, up)
        blocks = (lambda a: a.reshape(size // 4, 4, size // 4, 4).mean((1, 3)))  # 4 x 4 px: less sampling noise
        err = np.abs(blocks(got) - blocks(want))
        print(f"\nGaussian mode, Cycles {name}: alpha covered {(want > 0.1).mean():.2f}, 4x4 px blocks |error| max "
              f"{err.max():.3f} mean {err.mean():.4f}, bias {np.mean(got - want):+.4f}")
        assert (want > 0.1).mean() > 0.3
        assert err.mean() < 0.01 and err.max() < 0.05 and abs(np.mean(got - want)) < 0.005


def test_gaussian_mode_on_an_older_display_gets_the_current_group(built):
    """An avatar from a file with a version-2 display: choosing Gaussian gives it the current
    group (its Splat Size and Points Mode kept); the other modes leave the old group alone."""
    _, sp = built
    mod = sp.modifiers["IDOL Splats"]
    old = mod.node_group
    old["idol_version"] = 2
    nodes.set_display_input(sp, "Splat Size", 1.7)
    nodes.set_display_mode(sp, 'SPLATS')
    assert mod.node_group is old
    nodes.set_display_mode(sp, 'GAUSSIAN')
    assert mod.node_group is not old and mod.node_group.get("idol_version") == nodes.VERSION
    assert nodes.get_modifier_input(mod, "Splat Size") == pytest.approx(1.7)
    assert nodes.get_display_mode(sp) == 'GAUSSIAN'
    assert len(evaluated_transforms(sp)) == S.num_gaussians(sp)
