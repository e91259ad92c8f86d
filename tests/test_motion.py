"""idol_core.motion: readers (BVH, AMASS npz, Motion-X, IDOL JSON), bone maps, retargeting,
resampling and foot clean-up. Synthetic files with known motion; the CMU clip from
examples/motion (or ../shared/assets). Fast: well under a minute on CPU."""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from idol_core import rotations as R
from idol_core.body import joints as J
from idol_core.body.model import BodyModel, BodyModelData, full_pose_from_groups
from idol_core.motion import (PRESETS, BoneMap, MotionError, MotionWarning, Skeleton, detect_bone_map, direction_errors,
                              name_key, parse_bvh, read_bvh, read_motion, read_motion_json, read_motionx_npy,
                              read_smplx_npz, resample, retarget, with_identity_rest, write_bvh)
from idol_core import quat as Q
from idol_core.motion.bvh import convert_bvh
from idol_core.motion.footcontact import sliding
from idol_core.motion.skeleton import Z_UP_TO_Y_UP, Animation, fk
from idol_core.motion.smplx_rig import TEMPLATE_JOINTS, smplx_skeleton

ROOT = Path(__file__).resolve().parents[1]
CMU = ROOT / "examples/motion/cmu_01_01.bvh"  # in the repository (examples/motion/README.md)
LIMBS = [f"{s}_{n}" for s in ("left", "right") for n in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist", "collar")]


# ---------------------------------------------------------------- helpers

def _mirror(name: str) -> str:
    for a, b in (("Left", "Right"), ("left", "right"), (" L ", " R "), ("_L_", "_R_")):
        if a in name:
            return name.replace(a, b, 1)
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name[0] == "l" and name[1:2].isupper():
        return "r" + name[1:]
    raise AssertionError(name)


_SPINES = {"unreal": ("spine_01", "spine_02", "spine_03"), "rokoko": ("Spine1", "Spine2", "Spine3")}


def preset_names(preset: str) -> dict[str, str]:
    """Source bone names of a preset over the SMPL-X joints (spines spread by topology added)."""
    table = PRESETS[preset]
    out = dict(zip(("spine1", "spine2", "spine3"), _SPINES.get(preset, ())))
    for t in J.JOINT_NAMES:
        if t in table:
            out[t] = table[t][0]
        elif t.startswith("right_") and "left_" + t[6:] in table:
            out[t] = _mirror(table["left_" + t[6:]][0])
    return out


def apose(joints: np.ndarray, degrees: float = 45.0) -> np.ndarray:
    """Rotate both arms down about their shoulder joints (A-pose rest)."""
    out = joints.copy()
    for side, sign in (("left", -1.0), ("right", 1.0)):
        sh = J.JOINT_INDEX[f"{side}_shoulder"]
        q = Q.from_axis(2, np.radians(sign * degrees))
        for j in range(J.NUM_JOINTS):
            if j != sh and _descends(j, sh):
                out[j] = joints[sh] + Q.rotate(q, joints[j] - joints[sh])
    return out


def _descends(j: int, a: int) -> bool:
    while j >= 0:
        if j == a:
            return True
        j = J.PARENTS[j]
    return False


def source_skeleton(names: dict[str, str], joints: np.ndarray, ends: bool = True) -> tuple[Skeleton, dict[str, str]]:
    """A source rig over the SMPL-X topology (jaw/eyes left out) named by `names`, rest at
    `joints`, with end sites at head top, toes and finger tips."""
    keep = [j for j in range(J.NUM_JOINTS) if J.JOINT_NAMES[j] in names]
    order, parents, pos, is_end = [], [], [], []
    index = {}
    for j in keep:
        index[j] = len(order)
        order.append(names[J.JOINT_NAMES[j]])
        a = J.PARENTS[j]
        while a >= 0 and a not in index:  # skipped joints: hang on the nearest kept ancestor
            a = J.PARENTS[a]
        parents.append(index[a] if a >= 0 else -1)
        pos.append(joints[j])
        is_end.append(False)
        if ends and not [c for c in J.children(j) if c in names.values() or J.JOINT_NAMES[c] in names]:
            tip = joints[j] + (joints[j] - joints[J.PARENTS[j]]) * 0.6 if J.PARENTS[j] >= 0 else joints[j] + [0, 0.1, 0]
            if J.JOINT_NAMES[j] == "head":
                tip = joints[j] + np.array([0.0, 0.18, 0.0])
            if J.JOINT_NAMES[j].endswith("_foot"):
                tip = joints[j] + np.array([0.0, 0.0, 0.06])
            order.append(names[J.JOINT_NAMES[j]] + "_End")
            parents.append(index[j])
            pos.append(tip)
            is_end.append(True)
    pos = np.array(pos)
    par = np.array(parents)
    offsets = pos - np.where((par >= 0)[:, None], pos[np.maximum(par, 0)], 0.0)
    return Skeleton(order, par, offsets, None, np.array(is_end)), {t: s for t, s in names.items()}


def random_motion(skel: Skeleton, t: int = 40, fps: float = 30.0, seed: int = 0, amp: float = 0.6) -> Animation:
    """Smooth random local rotations (sinusoids of random axes) and a root trajectory."""
    rng = np.random.default_rng(seed)
    n = skel.num_joints
    time = np.arange(t) / fps
    axes = rng.normal(size=(n, 3))
    freq = rng.uniform(0.3, 1.5, (n, 1))
    phase = rng.uniform(0, 2 * np.pi, (n, 1))
    ang = amp * np.sin(2 * np.pi * freq * time[None] + phase)  # [n, t]
    rv = (axes / np.linalg.norm(axes, axis=1, keepdims=True))[:, None] * ang[..., None]
    rot = Q.from_axis_angle(np.swapaxes(rv, 0, 1))
    rot[:, skel.is_end] = Q.identity()
    root = skel.offsets[0] + np.stack([0.5 * time, 0.05 * np.sin(3 * time), 0.2 * time], 1)
    return Animation(skel, rot, root, fps)


def bone_directions(skel: Skeleton, anim_pos: np.ndarray, a: str, b: str) -> np.ndarray:
    return anim_pos[:, skel.index(b)] - anim_pos[:, skel.index(a)]


def cmu_like_skeleton() -> Skeleton:
    return parse_bvh(CMU.read_text(), "cmu").skeleton


def _one_line(e: Exception) -> bool:
    return "\n" not in str(e) and len(str(e)) > 10


# ---------------------------------------------------------------- quaternions

def test_quat_helpers_match_torch_rotations():
    rng = np.random.default_rng(1)
    rv = rng.normal(size=(64, 3)) * 1.2
    q = Q.from_axis_angle(rv)
    qt = R.axis_angle_to_quat(torch.as_tensor(rv)).numpy()
    assert np.allclose(q, qt, atol=1e-12)
    assert np.allclose(Q.to_matrix(q), R.axis_angle_to_matrix(torch.as_tensor(rv)).numpy(), atol=1e-12)
    assert np.allclose(Q.to_axis_angle(q), R.quat_to_axis_angle(torch.as_tensor(q)).numpy(), atol=1e-9)
    b = Q.from_axis_angle(rng.normal(size=(64, 3)))
    assert np.allclose(Q.mul(q, b), R.quat_multiply(torch.as_tensor(q), torch.as_tensor(b)).numpy(), atol=1e-12)
    s = Q.slerp(q, b, 0.3)
    st = R.quat_slerp(torch.as_tensor(q), torch.as_tensor(b), torch.full((64, 1), 0.3, dtype=torch.float64)).numpy()
    assert np.allclose(Q.canonical(s), Q.canonical(st), atol=1e-9)
    for order in ("ZYX", "XYZ", "YXZ", "ZXY", "XZY", "YZX"):
        e = rng.uniform(-1.4, 1.4, (32, 3))
        assert np.allclose(Q.to_euler(Q.from_euler(e, order), order), e, atol=1e-9)


# ---------------------------------------------------------------- BVH

@pytest.mark.parametrize("order", ["ZYX", "XYZ", "YXZ", "ZXY", "XZY", "YZX"])
@pytest.mark.parametrize("position_joints", ["root", "all"])
def test_bvh_roundtrip_exact_any_channel_order(order, position_joints):
    skel = cmu_like_skeleton()
    anim = random_motion(skel, t=25, fps=120.0, seed=3)
    text = write_bvh(anim, order=order, precision=9, position_joints=position_joints)
    back = parse_bvh(text, "rt.bvh")
    assert back.num_frames == 25 and back.fps == 120.0 and back.skeleton.names == skel.names
    assert np.degrees(Q.angle(Q.mul(Q.conj(back.rotations), anim.rotations))).max() < 1e-5
    _, p0 = anim.fk()
    _, p1 = back.fk()
    assert np.abs(p0 - p1).max() < 1e-7


def test_bvh_tolerant_syntax_and_frame_counts(tmp_path):
    text = ("HIERARCHY\r\nROOT My Hips{\r\n\tOFFSET 0 0 0\r\n\tCHANNELS 7 Xposition Yposition Zposition Xrotation Yrotation Zrotation Xscale\r\n"
            "\tJOINT Spine {\r\n\t\tOFFSET 0 10 0\r\n\t\tCHANNELS 2 Zrotation Xrotation\r\n"
            "\t\tEnd Site\r\n\t\t{\r\n\t\t\tOFFSET 0 10 0\r\n\t\t}\r\n\t}\r\n}\r\n"
            "MOTION\r\nFrames:\t3\r\nFrame Time: 0.04\r\n"
            "1 2 3 90 0 0 1 45 0\r\n1 2 3 0 0 0 1 0 0\r\n")
    p = tmp_path / "odd.bvh"
    p.write_bytes(text.encode())
    with pytest.warns(MotionWarning) as rec:
        anim = read_bvh(p, units="cm")
    msgs = " ".join(str(w.message) for w in rec)
    assert "Xscale" in msgs and "fewer than the 3 declared" in msgs
    assert anim.num_frames == 2 and anim.fps == 25.0
    assert anim.skeleton.names == ["My Hips", "Spine", "Spine_End"]
    assert np.allclose(anim.root_positions[0], [0.01, 0.02, 0.03])
    _, pos = anim.fk()
    # frame 0: root rotated 90 deg about x, spine bent 45 deg about z -> end site position
    expect = Q.rotate(Q.from_axis(0, np.pi / 2), np.array([0, 0.1, 0]) + Q.rotate(Q.from_axis(2, np.pi / 4), np.array([0, 0.1, 0])))
    assert np.allclose(pos[0, 2], anim.root_positions[0] + expect, atol=1e-9)
    # more frames than declared, plus an incomplete last line
    more = text.replace("Frames:\t3", "Frames: 1") + "1 2 3 0 0 0 1 0\r\n"
    with pytest.warns(MotionWarning, match="incomplete last frame"):
        assert parse_bvh(more, "more.bvh").num_frames == 2


BROKEN = {
    "empty": "",
    "no_motion": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n",
    "not_bvh": "hello world\nMOTION\n",
    "bad_offset": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 zero 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n",
    "unclosed": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n",
    "nan_value": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 nan 0\n",
    "text_value": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n0 x 0\n",
    "ragged": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 3\nFrame Time: 0.1\n0 0\n0 0 0 0\n0 0 0 0\n",
    "zero_frame_time": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 0\n",
    "no_frames": "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n",
    "two_roots": "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n}\nROOT B\n{\nOFFSET 0 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n",
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_bvh_malformed_raises_one_line_motion_error(tmp_path, case):
    p = tmp_path / f"{case}.bvh"
    p.write_text(BROKEN[case])
    with pytest.raises(MotionError) as e:
        read_bvh(p)
    assert isinstance(e.value, ValueError) and _one_line(e.value) and f"{case}.bvh" in str(e.value)


def test_bvh_units_and_z_up_detected():
    from idol_core.motion.skeleton import change_basis, scale

    anim = scale(random_motion(cmu_like_skeleton(), t=10, seed=5), 0.0254 / 0.45)  # metres
    ref = anim.fk()[1]
    for unit, mpu in (("m", 1.0), ("cm", 0.01), ("inch", 0.0254), ("mm", 0.001), ("cmu", 0.0254 / 0.45)):
        m = convert_bvh(parse_bvh(write_bvh(anim, metres_per_unit=mpu, precision=9), unit))
        assert m.meta["units"] == unit, (unit, m.meta["rest_height_m"])
        assert np.abs(m.fk()[1] - ref).max() < 1e-6
    # a z-up copy (Blender export: z up, facing -y) comes back y up
    zup = change_basis(anim, Z_UP_TO_Y_UP.T)
    back = convert_bvh(parse_bvh(write_bvh(zup, metres_per_unit=0.01, precision=9), "zup"))
    assert back.meta["up_axis"] == "z" and back.meta["units"] == "cm"
    assert np.abs(back.fk()[1] - ref).max() < 1e-6
    assert convert_bvh(parse_bvh(write_bvh(anim), "m"), units=1.0, up_axis="y").meta["metres_per_unit"] == 1.0
    with pytest.raises(MotionError):
        convert_bvh(parse_bvh(write_bvh(anim), "m"), units="furlong")


def test_cmu_clip_reads_and_is_detected():
    anim = read_motion(CMU)
    assert anim.num_frames == 2752 and anim.fps == 120.0 and anim.meta["units"] == "cmu"
    assert 1.3 < anim.meta["rest_height_m"] < 1.9
    bm = detect_bone_map(anim.skeleton)
    assert bm.preset == "cmu" and bm.mapping["spine3"] == "Spine1" and bm.mapping["left_hip"] == "LeftUpLeg"


# ---------------------------------------------------------------- bone maps

def test_name_key_normalisation():
    assert name_key("mixamorig:LeftUpLeg") == ("l", "upleg")
    assert name_key("mixamorig_RightHandIndex1") == ("r", "handindex1")
    assert name_key("thigh_l") == ("l", "thigh") == name_key("DEF-thigh.L") == name_key("lThigh")
    assert name_key("J_Bip_L_UpperArm") == ("l", "upperarm") == name_key("LeftUpperArm")
    assert name_key("J_Bip_C_Hips") == ("", "hips") == name_key("Hips")
    assert name_key("Bip01 R Finger01") == ("r", "finger01")
    assert name_key("LThumb") == ("l", "thumb") and name_key("right_index3") == ("r", "index3")


@pytest.mark.parametrize("preset", ["smplx", "mixamo", "cmu", "daz", "unreal", "rokoko", "unity", "motionbuilder", "biped"])
def test_presets_are_detected(preset):
    names = preset_names(preset)
    skel, _ = source_skeleton(names, TEMPLATE_JOINTS)
    bm = detect_bone_map(skel)
    assert bm.preset == preset
    for t in ("pelvis", "neck", "head", *LIMBS):
        if t in names:
            assert bm.mapping.get(t) == names[t], (t, bm.mapping.get(t))


def build_skeleton(rows: list[tuple[str, str | None, np.ndarray]]) -> Skeleton:
    """(name, parent name, rest world position) rows, parents first -> identity-rest Skeleton."""
    idx = {n: i for i, (n, _, _) in enumerate(rows)}
    par = np.array([idx[p] if p else -1 for _, p, _ in rows])
    pos = np.array([x for _, _, x in rows], dtype=float)
    return Skeleton([n for n, _, _ in rows], par, pos - np.where((par >= 0)[:, None], pos[np.maximum(par, 0)], 0.0),
                    None, np.array([n.endswith("_End") for n, _, _ in rows]))


def test_unreal5_long_spine_spread_over_three():
    skel, _ = source_skeleton(preset_names("unreal"), TEMPLATE_JOINTS)
    _, pos = skel.rest_world()
    rows = []
    s3 = J.JOINT_INDEX["spine3"]
    for j, n in enumerate(skel.names):
        parent = skel.names[skel.parents[j]] if skel.parents[j] >= 0 else None
        if parent == "spine_03":
            parent = "spine_05"
        rows.append((n, parent, pos[j]))
        if n == "spine_03":  # UE5: two more spine bones between spine_03 and neck / clavicles
            top = TEMPLATE_JOINTS[J.JOINT_INDEX["neck"]]
            rows.append(("spine_04", "spine_03", TEMPLATE_JOINTS[s3] + (top - TEMPLATE_JOINTS[s3]) / 3))
            rows.append(("spine_05", "spine_04", TEMPLATE_JOINTS[s3] + 2 * (top - TEMPLATE_JOINTS[s3]) / 3))
    bm = detect_bone_map(build_skeleton(rows))
    assert bm.preset == "unreal"
    assert (bm.mapping["spine1"], bm.mapping["spine2"], bm.mapping["spine3"]) == ("spine_01", "spine_03", "spine_05")


def test_topology_detection_without_names():
    names = preset_names("mixamo")
    skel, _ = source_skeleton(names, apose(TEMPLATE_JOINTS, 40))
    anon = Skeleton([f"bone{j:02d}" for j in range(skel.num_joints)], skel.parents, skel.offsets, None, skel.is_end)
    bm = detect_bone_map(anon)
    back = {skel.names[anon.names.index(s)]: t for t, s in bm.mapping.items()}
    expect = {v: k for k, v in names.items()}
    wrong = {s: (t, expect.get(s)) for s, t in back.items() if expect.get(s) != t}
    assert not wrong, wrong
    assert {"pelvis", "spine1", "spine2", "spine3", "neck", "head", *LIMBS, "left_index1", "right_thumb3"} <= set(bm.mapping)


def test_bone_map_edit_json_and_validation():
    skel, _ = source_skeleton(preset_names("mixamo"), TEMPLATE_JOINTS)
    bm = detect_bone_map(skel)
    e = bm.edited(left_wrist=None, jaw="Head")
    assert "left_wrist" not in e.mapping and e.how["jaw"] == "user" and "left_wrist" in bm.mapping
    assert BoneMap.from_json(json.loads(json.dumps(e.to_json()))).mapping == e.mapping
    with pytest.raises(MotionError):
        BoneMap({"pelvis": "Nope"}).validate(skel)
    with pytest.raises(MotionError):
        BoneMap({"left_knee": "LeftLeg"}).validate(skel)


# ---------------------------------------------------------------- retargeting

def _world_dir_errors(src: Animation, res, mapping: dict[str, str], bones) -> np.ndarray:
    _, ps = src.fk()
    pt = res.joint_positions()
    errs = []
    for a, b in bones:
        sa, sb = src.skeleton.index(mapping[a]), src.skeleton.index(mapping[b])
        errs.append(np.degrees(Q.angle_between(pt[:, J.JOINT_INDEX[b]] - pt[:, J.JOINT_INDEX[a]], ps[:, sb] - ps[:, sa])))
    return np.array(errs)


def _bones(mapping) -> list[tuple[str, str]]:
    return [(J.JOINT_NAMES[p], J.JOINT_NAMES[j]) for j, p in enumerate(J.PARENTS) if p >= 0 and J.JOINT_NAMES[j] in mapping and J.JOINT_NAMES[p] in mapping]


def test_tpose_source_drives_apose_target_with_same_directions():
    names = preset_names("mixamo")
    skel, mapping = source_skeleton(names, TEMPLATE_JOINTS)
    src = random_motion(skel, seed=7)
    target = apose(TEMPLATE_JOINTS, 45)
    res = retarget(src, target)
    err = _world_dir_errors(src, res, mapping, _bones(mapping))
    assert err.max() < 1e-4, err.max()
    # same proportions: every mapped joint lands where the source joint is
    _, ps = src.fk()
    pt = res.joint_positions()
    for t, s in mapping.items():
        assert np.abs(pt[:, J.JOINT_INDEX[t]] - ps[:, skel.index(s)]).max() < 1e-6, t


@pytest.mark.parametrize("rest_frames", ["identity", "random"])
def test_apose_source_retargeted_to_tpose_matches_source_directions(rest_frames):
    names = preset_names("mixamo")
    skel, mapping = source_skeleton(names, apose(TEMPLATE_JOINTS, 50))
    src = random_motion(skel, seed=11)
    if rest_frames == "random":  # the same motion on a rig with arbitrary rest bone frames (FBX-like)
        src = _with_random_rest(src, seed=2)
        assert not src.skeleton.has_identity_rest()
        assert np.allclose(src.fk()[1], random_motion(skel, seed=11).fk()[1], atol=1e-9)
    res = retarget(src, TEMPLATE_JOINTS)
    err = _world_dir_errors(src, res, mapping, _bones(mapping))
    assert err.max() < 1.0 and err.mean() < 1e-3, (err.mean(), err.max())
    per_joint = direction_errors(src, res)
    assert max(m for m, _ in per_joint.values()) < 1e-3


def _with_random_rest(anim: Animation, seed: int) -> Animation:
    rng = np.random.default_rng(seed)
    skel = anim.skeleton
    n = skel.num_joints
    g = Q.from_axis_angle(rng.normal(size=(n, 3)))  # rest world frames
    par = np.maximum(skel.parents, 0)
    gp = np.where((skel.parents >= 0)[:, None], g[par], Q.identity(n))
    rest_local = Q.mul(Q.conj(gp), g)
    offsets = Q.rotate(Q.conj(gp), skel.offsets)
    offsets[0] = skel.offsets[0]
    rot = Q.mul(Q.mul(Q.conj(gp)[None], anim.rotations), g[None])
    new = Skeleton(list(skel.names), skel.parents.copy(), offsets, rest_local, skel.is_end.copy())
    out = anim.copy(skeleton=new, rotations=rot)
    back = with_identity_rest(out)
    assert np.degrees(Q.angle(Q.mul(Q.conj(back.rotations), anim.rotations))).max() < 1e-6
    return out


@pytest.mark.parametrize("target", ["template", "free"])
def test_cmu_clip_retargets_without_nan_and_follows_bone_directions(target):
    anim = read_motion(CMU)
    from idol_core.body import load_body

    body = None if target == "template" else load_body("free")
    res = retarget(anim, body, fps=30)
    assert res.num_frames == 688 and res.fps == 30.0
    for k, v in res.params.items():
        assert np.isfinite(v).all(), k
    assert res.params["body_pose"].shape == (688, 63) and res.hands.shape == (688, 90) and not res.hands.any()
    errs = direction_errors(anim, res)
    print(f"\nCMU 01_01 -> SMPL-X ({target}) bone direction error, degrees (mean / max):")
    for j, (m, x) in errs.items():
        print(f"  {j:16s} {m:7.3f} {x:7.3f}")
    for j in LIMBS + ["neck", "head", "spine1", "spine2", "left_foot", "right_foot"]:
        assert errs[j][1] < 1.0, (j, errs[j])
    for j in ("pelvis", "spine3"):  # left-right axes of hips / shoulders (rig proportions differ)
        assert errs[j][1] < 5.0, (j, errs[j])
    assert 0.8 < res.root_scale < 1.2


def test_resample_120_to_30_matches_source_at_coinciding_times():
    skel, _ = source_skeleton(preset_names("mixamo"), TEMPLATE_JOINTS)
    src = random_motion(skel, t=121, fps=120.0, seed=4)
    out = resample(src, 30.0)
    assert out.num_frames == 31 and out.fps == 30.0
    assert np.degrees(Q.angle(Q.mul(Q.conj(out.rotations), src.rotations[::4]))).max() < 1e-9
    assert np.allclose(out.root_positions, src.root_positions[::4])
    # between frames it is a slerp, not frame skipping: a constant-speed spin is reproduced exactly
    spin = Animation(skel, Q.from_axis(1, np.linspace(0, 2.0, 121))[:, None].repeat(skel.num_joints, 1),
                     np.zeros((121, 3)), 120.0)
    r = resample(spin, 50.0)
    expect = Q.from_axis(1, np.arange(r.num_frames) / 50.0 * 120.0 * (2.0 / 120))
    assert np.degrees(Q.angle(Q.mul(Q.conj(r.rotations[:, 3]), expect))).max() < 1e-6


def test_retarget_resamples_and_bakes_local_quaternions():
    skel, _ = source_skeleton(preset_names("unreal"), apose(TEMPLATE_JOINTS, 30))
    src = random_motion(skel, t=61, fps=60.0, seed=9)
    res = retarget(src, TEMPLATE_JOINTS, fps=24)
    assert res.num_frames == 25 and res.local_rotations.shape == (25, 55, 4)
    assert np.allclose(np.linalg.norm(res.local_rotations, axis=-1), 1.0)
    assert np.allclose(Q.to_axis_angle(res.local_rotations), res.full_pose(), atol=1e-12)


# ---------------------------------------------------------------- SMPL-family readers

def _tiny_body(rest: np.ndarray) -> BodyModelData:
    rng = np.random.default_rng(0)
    v = rest[rng.integers(0, J.NUM_JOINTS, 300)] + rng.normal(0, 0.01, (300, 3))
    jreg = np.zeros((J.NUM_JOINTS, 300))
    for j in range(J.NUM_JOINTS):  # rest joints reproduced exactly: weight the joint itself via 4 vertices
        idx = np.arange(4 * j, 4 * j + 4)
        v[idx] = rest[j] + np.array([[0.01, 0, 0], [-0.01, 0, 0], [0, 0.01, 0], [0, -0.01, 0]])
        jreg[j, idx] = 0.25
    w = np.full((300, J.NUM_JOINTS), 1.0 / J.NUM_JOINTS)
    return BodyModelData("tiny", v, rng.integers(0, 300, (100, 3)), np.zeros((300, 3, 10)), jreg, w,
                         rng.random((300, 2)), rng.integers(0, 300, (100, 3)))


def _random_pose(t: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(0, 0.4, (t, J.NUM_JOINTS, 3)), rng.normal(0, 0.5, (t, 3))


def test_amass_npz_roundtrip_and_body_model(tmp_path):
    pose, trans = _random_pose(12, 1)
    p = tmp_path / "clip_stageii.npz"
    np.savez(p, poses=pose.reshape(12, -1), trans=trans, betas=np.arange(16.0) * 0.01, mocap_frame_rate=np.array(120.0),
             gender=np.array("neutral"), surface_model_type=np.array("smplx"))
    anim = read_motion(p)
    assert anim.fps == 120.0 and anim.meta["up_axis"] == "z" and anim.extras["betas"].shape == (16,)
    res = retarget(anim, TEMPLATE_JOINTS)
    c = Q.from_matrix(Z_UP_TO_Y_UP)
    assert res.report["mode"] == "copy"
    assert np.degrees(Q.angle(Q.mul(Q.conj(Q.from_axis_angle(res.params["global_orient"])), Q.mul(c, Q.from_axis_angle(pose[:, 0]))))).max() < 1e-6
    rel = Q.mul(Q.conj(Q.from_axis_angle(res.full_pose()[:, 1:])), Q.from_axis_angle(pose[:, 1:]))
    assert np.degrees(Q.angle(rel)).max() < 1e-6
    assert np.allclose(res.params["transl"], (TEMPLATE_JOINTS[0] + trans) @ Z_UP_TO_Y_UP.T - TEMPLATE_JOINTS[0])
    assert res.extras["betas"].shape == (16,)
    # the output drives BodyModel directly; its joints equal the retargeter's FK
    data = _tiny_body(TEMPLATE_JOINTS)
    body = BodyModel(data, dtype=torch.float64)
    res = retarget(anim, data)  # a BodyModelData target: rest joints = J_regressor @ template
    assert np.allclose(res.rest_joints, TEMPLATE_JOINTS)
    full = full_pose_from_groups(batch=12, dtype=torch.float64, **{k: torch.as_tensor(v) for k, v in res.groups().items()})
    out = body(full_pose=full, transl=torch.as_tensor(res.params["transl"]))
    assert np.abs(out.joints.numpy() - res.joint_positions()).max() < 1e-9


@pytest.mark.parametrize("layout", ["smplh156", "amass_keys", "smplx_keys", "fps_key", "mocap_framerate"])
def test_smpl_npz_layouts(tmp_path, layout):
    pose, trans = _random_pose(6, 2)
    g = {gr.name: pose[:, gr.joints].reshape(6, -1) for gr in J.POSE_GROUPS}
    if layout == "smplh156":
        arrays = dict(poses=np.concatenate([g["global_orient"], g["body_pose"], g["left_hand_pose"], g["right_hand_pose"]], 1),
                      trans=trans, mocap_framerate=np.array(60.0))
    elif layout == "amass_keys":
        arrays = dict(root_orient=g["global_orient"], pose_body=g["body_pose"], pose_hand=np.concatenate([g["left_hand_pose"], g["right_hand_pose"]], 1),
                      pose_jaw=g["jaw_pose"], pose_eye=np.concatenate([g["leye_pose"], g["reye_pose"]], 1), trans=trans, mocap_frame_rate=60.0)
    elif layout == "smplx_keys":
        arrays = dict(g, transl=trans, fps=60)
    elif layout == "fps_key":
        arrays = dict(poses=pose.reshape(6, -1), trans=trans, fps=60.0)
    else:
        arrays = dict(poses=pose.reshape(6, -1), trans=trans, mocap_framerate=60.0)
    p = tmp_path / f"{layout}.npz"
    np.savez(p, **arrays)
    anim = read_smplx_npz(p, up_axis="y")
    assert anim.fps == 60.0
    res = retarget(anim, TEMPLATE_JOINTS)
    got = res.full_pose()
    want = pose.copy()
    if layout == "smplh156":
        want[:, list(J.FACE_JOINTS)] = 0
    rel = Q.mul(Q.conj(Q.from_axis_angle(got)), Q.from_axis_angle(want))
    assert np.degrees(Q.angle(rel)).max() < 1e-6
    assert np.allclose(res.params["transl"], trans)


def test_smpl_npz_malformed(tmp_path):
    cases = {
        "cols.npz": dict(poses=np.zeros((4, 100)), trans=np.zeros((4, 3))),
        "nan.npz": dict(poses=np.full((4, 165), np.nan), trans=np.zeros((4, 3))),
        "trans.npz": dict(poses=np.zeros((4, 165)), trans=np.zeros((5, 3))),
        "empty.npz": dict(foo=np.zeros(3)),
    }
    for name, arrays in cases.items():
        np.savez(tmp_path / name, **arrays)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    np.savez(tmp_path / "pickled.npz", poses=np.array([{"a": 1}], dtype=object))
    for name in [*cases, "junk.npz", "pickled.npz"]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MotionWarning)
            with pytest.raises(MotionError) as e:
                read_smplx_npz(tmp_path / name)
        assert _one_line(e.value), name


def _motionx_rows(t: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(0, 0.3, (t, 322))
    rows[:, 312:] = rows[0, 312:]  # betas constant
    return rows


def test_motionx_npy_roundtrip_and_root_reset(tmp_path):
    rows = _motionx_rows(9, 3)
    p = tmp_path / "mx.npy"
    np.save(p, rows)
    raw = read_motionx_npy(p, reset_root="none")
    res = retarget(raw, TEMPLATE_JOINTS)
    assert np.allclose(res.params["global_orient"], Q.to_axis_angle(Q.from_axis_angle(rows[:, :3])))
    rel = Q.mul(Q.conj(Q.from_axis_angle(res.params["body_pose"].reshape(9, 21, 3))), Q.from_axis_angle(rows[:, 3:66].reshape(9, 21, 3)))
    assert np.degrees(Q.angle(rel)).max() < 1e-6
    hands = Q.to_axis_angle(Q.from_axis_angle(rows[:, 66:156].reshape(9, 30, 3))).reshape(9, 90)
    assert np.allclose(res.hands, hands) and np.allclose(res.params["jaw_pose"], Q.to_axis_angle(Q.from_axis_angle(rows[:, 156:159])))
    assert np.allclose(res.params["transl"], rows[:, 309:312])
    assert np.allclose(raw.extras["betas"], rows[0, 312:]) and raw.extras["expression"].shape == (9, 50)
    reset = read_motion(p)  # IDOL behaviour: first frame's root rotation reset, on the floor
    assert np.degrees(Q.angle(reset.rotations[0, 0])) < 1e-9
    rel = Q.mul(reset.rotations[:, 0], Q.conj(Q.mul(Q.conj(Q.from_axis_angle(rows[0, :3])), Q.from_axis_angle(rows[:, :3]))))
    assert np.degrees(Q.angle(rel)).max() < 1e-6
    assert np.allclose(reset.root_positions[0, [0, 2]], 0)
    assert np.allclose(reset.rotations[:, 1:], raw.rotations[:, 1:])
    with pytest.raises(MotionError):
        np.save(tmp_path / "bad.npy", rows[:, :300])
        read_motionx_npy(tmp_path / "bad.npy")


def test_motionx_json_and_idol_json(tmp_path):
    rows = _motionx_rows(5, 4)
    named = {k: rows[:, s].tolist() for k, s in
             {"root_orient": slice(0, 3), "pose_body": slice(3, 66), "pose_hand": slice(66, 156), "pose_jaw": slice(156, 159),
              "face_expr": slice(159, 209), "face_shape": slice(209, 309), "trans": slice(309, 312), "betas": slice(312, 322)}.items()}
    (tmp_path / "mx.json").write_text(json.dumps(named))
    (tmp_path / "rows.json").write_text(json.dumps({"fps": 20, "motion": rows.tolist()}))
    a = read_motion_json(tmp_path / "mx.json", reset_root="none")
    b = read_motion_json(tmp_path / "rows.json", reset_root="none")
    assert b.fps == 20.0 and a.fps == 30.0
    assert np.allclose(a.rotations, b.rotations) and np.allclose(a.root_positions, b.root_positions)
    # IDOL per-frame JSON: list of per-image objects, object of lists, and one per-image object
    pose, trans = _random_pose(4, 5)
    frames = [{"root_pose": pose[i, 0].tolist(), "body_pose": pose[i, 1:22].tolist(), "jaw_pose": pose[i, 22].tolist(),
               "leye_pose": pose[i, 23].tolist(), "reye_pose": pose[i, 24].tolist(), "lhand_pose": pose[i, 25:40].reshape(-1).tolist(),
               "rhand_pose": pose[i, 40:55].reshape(-1).tolist(), "trans": trans[i].tolist(), "expr": [0.1] * 10,
               "betas_save": [0.0] * 10, "camera": {"focal": [1120, 1120]}} for i in range(4)]
    (tmp_path / "list.json").write_text(json.dumps(frames))
    (tmp_path / "dict.json").write_text(json.dumps({k: [f[k] for f in frames] for k in frames[0] if k != "camera"} | {"camera": frames[0]["camera"]}))
    (tmp_path / "one.json").write_text(json.dumps(frames[2]))
    for name, t in (("list.json", 4), ("dict.json", 4), ("one.json", 1)):
        anim = read_motion(tmp_path / name, reset_root="none")
        res = retarget(anim, TEMPLATE_JOINTS)
        want = pose if t == 4 else pose[2:3]
        rel = Q.mul(Q.conj(Q.from_axis_angle(res.full_pose())), Q.from_axis_angle(want))
        assert res.num_frames == t and np.degrees(Q.angle(rel)).max() < 1e-6, name
        assert np.allclose(res.params["transl"], trans if t == 4 else trans[2:3])
    bad = tmp_path / "bad.json"
    for text in ("{not json", "[]", json.dumps([{"root_pose": [0, 0]}]), json.dumps({"root_orient": [[0, 0, 0]], "pose_body": [[0] * 60]})):
        bad.write_text(text)
        with pytest.raises(MotionError) as e:
            read_motion(bad)
        assert _one_line(e.value)


def test_read_motion_dispatch_errors(tmp_path):
    with pytest.raises(MotionError):
        read_motion(tmp_path / "missing.bvh")
    (tmp_path / "clip.fbx").write_bytes(b"Kaydara")
    with pytest.raises(MotionError, match="FBX"):
        read_motion(tmp_path / "clip.fbx")


# ---------------------------------------------------------------- feet

def test_foot_cleanup_reduces_sliding():
    anim = read_motion(CMU)
    res = retarget(anim, None, fps=30, foot_cleanup=True)
    feet = res.report["feet"]
    print("\nfoot sliding (m/s) before -> after:", {s: (round(v["sliding_before_m_s"], 4), round(v["sliding_after_m_s"], 4)) for s, v in feet.items()})
    for side in ("left", "right"):
        assert feet[side]["contact_frames"] > 20
        assert feet[side]["sliding_after_m_s"] < 0.2 * feet[side]["sliding_before_m_s"]
    assert np.isfinite(res.full_pose()).all()
    plain = retarget(anim, None, fps=30)
    up = [J.JOINT_INDEX[n] for n in ("pelvis", "spine3", "head", "left_wrist")]
    assert np.allclose(plain.joint_positions()[:, up], res.joint_positions()[:, up])  # only the legs change
    assert sliding(np.zeros((5, 3)), np.ones(5, bool), 30.0) == 0.0


# ---------------------------------------------------------------- Blender-facing helpers (no bpy)

def test_armature_world_matrices_round_trip_and_retarget():
    from idol_core.conventions import SMPLX_TO_BLENDER
    from idol_core.motion.skeleton import from_world_transforms

    skel, mapping = source_skeleton(preset_names("mixamo"), apose(TEMPLATE_JOINTS, 35))
    src = _with_random_rest(random_motion(skel, seed=13), seed=4)
    wr, wp = src.fk()
    rr, rp = src.skeleton.rest_world()

    def mats(r, p):  # SMPL-X world -> Blender world 4x4, with a 2x scale left on the rotation block
        m = np.zeros((*r.shape[:-1], 4, 4))
        m[..., :3, :3] = SMPLX_TO_BLENDER @ Q.to_matrix(r) * 2.0
        m[..., :3, 3] = p @ SMPLX_TO_BLENDER.T
        m[..., 3, 3] = 1
        return m

    arm = from_world_transforms(src.skeleton.names, src.skeleton.parents, mats(rr, rp), mats(wr, wp), src.fps)
    assert np.abs(arm.fk()[1] - wp).max() < 1e-9
    a, b = retarget(src, TEMPLATE_JOINTS), retarget(arm, TEMPLATE_JOINTS)
    assert np.degrees(Q.angle(Q.mul(Q.conj(a.local_rotations), b.local_rotations))).max() < 1e-6


def test_blender_pose_quaternions_reproduce_world_rotations():
    from idol_core.conventions import quat_smplx_to_blender
    from idol_core.motion.smplx_rig import blender_pose_quaternions

    rng = np.random.default_rng(8)
    local = Q.from_axis_angle(rng.normal(0, 0.5, (5, J.NUM_JOINTS, 3)))
    bone_rest = Q.from_axis_angle(rng.normal(0, 1.0, (J.NUM_JOINTS, 3)))  # bone.matrix_local rotations
    basis = blender_pose_quaternions(local, bone_rest)
    world, _ = fk(smplx_skeleton(), local, np.zeros((5, 3)))
    posed = np.empty_like(basis)  # Blender: posed_j = posed_parent @ (rest_parent^-1 @ rest_j) @ basis_j
    for j, p in enumerate(J.PARENTS):
        rel = bone_rest[j] if p < 0 else Q.mul(Q.conj(bone_rest[p]), bone_rest[j])
        posed[:, j] = Q.mul(Q.mul(posed[:, p], rel), basis[:, j]) if p >= 0 else Q.mul(rel, basis[:, j])
    want = Q.mul(quat_smplx_to_blender(world), bone_rest[None])
    assert np.degrees(Q.angle(Q.mul(Q.conj(posed), want))).max() < 1e-6
