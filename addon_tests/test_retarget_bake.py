"""Mocap onto the avatar in headless Blender: the bundled CMU clip retargeted and baked onto
an avatar rig (Retarget panel operators, the script API, the runner), read back from the
baked Action and checked against idol_core's RetargetResult; Blender's own BVH importer as
the source gives the same motion as the file; bone-map edits; atomic failure; the 5.0
channelbag path."""
from __future__ import annotations

import json
from pathlib import Path

import addon_utils
import bpy
import numpy as np
import pytest

from conftest import ADDON, FakeLayout, ROOT

BVH = ROOT / "examples" / "motion" / "cmu_01_01.bvh"
CHECK_FRAMES = (0, 137, 300, 512, 687)  # indices into the 30 fps clip


def _raise(ex):
    raise ex


@pytest.fixture(scope="module")
def world():
    """One scene for the module: add-on on, an avatar rig built from the free body, the scene
    at 30 fps, the CMU clip's file result from idol_core for comparison."""
    from idol_core.avatar.build import build_avatar
    from idol_core.body import load_body
    from idol_core.body.sampling import sample_surface_by_uv
    from idol_core.motion import read_motion, retarget

    from idol_blender.anim.source import rig_rest_joints
    from idol_blender.scene import build_avatar_objects

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(ADDON, default_set=True, handle_error=_raise)
    body = load_body("free")
    s = sample_surface_by_uv(body, 1500, seed=0)
    avatar = build_avatar(body, s, colors=np.full((len(s), 3), 0.6), betas=np.linspace(-1.0, 1.0, body.num_betas))
    rig, splats = build_avatar_objects(avatar, "free", body=body)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    anim = read_motion(BVH)
    expected = retarget(anim, rig_rest_joints(rig), fps=30)
    yield {"rig": rig, "splats": splats, "scene": scene, "anim": anim, "expected": expected}
    addon_utils.disable(ADDON, default_set=True, handle_error=_raise)
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    from idol_core import quat as Q

    return np.degrees(Q.angle(Q.mul(Q.conj(a), b)))


def _read_back(rig, scene, frame: int):
    from idol_blender.scene import pose_bones_to_smplx

    scene.frame_set(frame)
    return pose_bones_to_smplx(rig)


def _evaluated_joints(rig, scene, frame: int):
    """Blender's evaluated pose at `frame`, in the SMPL-X frame: heads [55, 3] and world
    rotations [55, 3, 3] (pose matrix x rest^-1: the joint's rotation from the rest pose)."""
    from idol_core import conventions as C
    from idol_core.body import joints as J

    from idol_blender.scene.rig import bone_rest_rotations

    scene.frame_set(frame)
    rest = bone_rest_rotations(rig)
    heads = np.array([rig.pose.bones[n].head for n in J.JOINT_NAMES], dtype=np.float64)
    mats = np.array([np.asarray(rig.pose.bones[n].matrix, dtype=np.float64)[:3, :3] for n in J.JOINT_NAMES])
    u, _, vt = np.linalg.svd(mats @ np.swapaxes(rest, 1, 2))
    return C.points_blender_to_smplx(heads), C.matrix_blender_to_smplx(u @ vt)


def _fcurves(rig):
    from idol_blender.anim import compat

    return compat.action_fcurves(rig.animation_data.action, rig)


def test_bake_from_file_with_the_panel_operators(world):
    rig, scene, expected = world["rig"], world["scene"], world["expected"]
    rs = scene.idol.retarget
    rs.source_type, rs.filepath, rs.target = 'FILE', str(BVH), rig
    assert bpy.ops.idol.retarget_detect() == {'FINISHED'}
    assert len(rs.bone_map) == 55 and rs.map_preset == "cmu"
    rows = {item.name: item.source for item in rs.bone_map}
    assert rows["pelvis"] == "Hips" and rows["left_elbow"] == "LeftForeArm" and rows["left_index1"] == ""
    assert "LeftHand" in {b.name for b in rs.source_bones}
    assert bpy.ops.idol.retarget_bake() == {'FINISHED'}

    action = rig.animation_data.action
    assert action.name == "free_rig_cmu_01_01"
    n = round(2752 / 120 * 30)
    assert expected.num_frames == n == 688
    fcs = _fcurves(rig)
    assert len(fcs) == 55 * 4 + 3
    for fc in fcs:
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        co = co.reshape(-1, 2)
        assert len(co) == n and np.isfinite(co).all()
        np.testing.assert_array_equal(co[:, 0], np.arange(1, n + 1))
    assert (scene.frame_start, scene.frame_end) == (1, n)
    meta = json.loads(action["idol_retarget"])
    assert meta["frames"] == n and meta["bone_map"]["mapping"]["pelvis"] == "Hips"

    # the baked pose, read back through the rig, is the retargeted pose
    worst_rot, worst_t = 0.0, 0.0
    for k in CHECK_FRAMES:
        pose, transl = _read_back(rig, scene, 1 + k)
        from idol_core import quat as Q

        err = np.radians(_angle_deg(Q.from_axis_angle(pose), expected.local_rotations[k]))
        worst_rot = max(worst_rot, float(err.max()))
        worst_t = max(worst_t, float(np.abs(transl - expected.params["transl"][k]).max()))
    print(f"\nbaked vs RetargetResult over frames {CHECK_FRAMES}: rotation max {worst_rot:.2e} rad, transl max {worst_t:.2e} m")
    assert worst_rot < 0.01 and worst_t < 1e-4


def test_channelbag_path_on_blender_5(world):
    from idol_blender.anim import compat

    action = world["rig"].animation_data.action
    if bpy.app.version >= (5, 0, 0):
        assert compat.uses_channelbags()
        assert not hasattr(action, "fcurves")
        slot = world["rig"].animation_data.action_slot
        assert slot is not None and slot.target_id_type == 'OBJECT'
        bag = action.layers[0].strips[0].channelbag(slot)
        assert len(bag.fcurves) == 223 and len(bag.groups) == 55
        assert bag.fcurves[0].group.name == "pelvis"
    else:
        assert compat.uses_channelbags() == hasattr(action, "slots")


def test_evaluated_bone_directions(world):
    """Blender's evaluated bones point where the retargeting's target bones point (FK of the
    result) and where the SOURCE bones point (per-joint table printed)."""
    from idol_core.body import joints as J
    from idol_core import quat as Q
    from idol_core.motion.skeleton import resample, with_identity_rest

    rig, scene, res = world["rig"], world["scene"], world["expected"]
    assert rig.animation_data.action.name == "free_rig_cmu_01_01"
    fk = res.joint_positions()
    src = resample(with_identity_rest(world["anim"]), res.fps)
    _, psf = src.fk()
    plan = res.plan
    vs_target: dict[str, list] = {}
    vs_source: dict[str, list] = {}
    pos_err = 0.0
    for k in CHECK_FRAMES:
        heads, wrot = _evaluated_joints(rig, scene, 1 + k)
        pos_err = max(pos_err, float(np.linalg.norm(heads - fk[k], axis=1).max()))
        for j in range(J.NUM_JOINTS):
            name = J.JOINT_NAMES[j]
            for c in J.children(j):
                e = np.degrees(Q.angle_between(heads[c] - heads[j], fk[k, c] - fk[k, j]))
                vs_target.setdefault(name, []).append(float(e))
            s = plan.src[j]
            if s < 0 or not plan.pairs[j]:
                continue
            errs = []
            for ta, tb, sa, sb in plan.axes[j]:  # branching joints: their left-right axis
                errs.append(np.degrees(Q.angle_between(heads[ta] - heads[tb], psf[k, sa] - psf[k, sb])))
            for p in plan.pairs[j] if not plan.axes[j] else []:
                d = heads[p.t_node] - heads[j] if p.t_node >= 0 else wrot[j] @ p.t_vec
                errs.append(np.degrees(Q.angle_between(d, psf[k, p.s_node] - psf[k, s])))
            vs_source.setdefault(name, []).extend(float(e) for e in errs)
    print(f"\nevaluated joint positions vs RetargetResult FK: max {1000 * pos_err:.4f} mm")
    print(f"{'joint':<16} {'vs target mean/max':>20} {'vs source mean/max':>20}  (degrees, frames {CHECK_FRAMES})")
    for name in J.JOINT_NAMES:
        if name in vs_source:
            t = vs_target.get(name, [0.0])
            print(f"{name:<16} {np.mean(t):>9.4f} / {np.max(t):<8.4f} {np.mean(vs_source[name]):>9.4f} / {np.max(vs_source[name]):<8.4f}")
    worst_target = max(max(v) for v in vs_target.values())
    print(f"all bones vs target: max {worst_target:.4f} deg")
    assert pos_err < 1e-4
    assert worst_target < 0.05
    assert max(max(v) for v in vs_source.values()) < 1.0  # chest's shoulder axis ~0.4 deg, the rest ~0


def test_scene_armature_from_blenders_bvh_importer_matches_the_file(world):
    from idol_blender.anim.retarget import retarget_to_rig

    rig, scene, expected = world["rig"], world["scene"], world["expected"]
    before = rig.animation_data.action
    result = bpy.ops.import_anim.bvh(filepath=str(BVH), update_scene_fps=True)
    assert result == {'FINISHED'}
    arm = bpy.context.object
    assert arm.type == 'ARMATURE' and abs(scene.render.fps / scene.render.fps_base - 120) < 0.01
    scene.frame_set(17)
    scenes = set(bpy.data.scenes.keys())
    try:
        action, res = retarget_to_rig(rig, arm, fps=30, action_name="from_importer")
    finally:
        scene.render.fps, scene.render.fps_base = 30, 1.0
    assert scene.frame_current == 17 and set(bpy.data.scenes.keys()) == scenes  # sampled in a scratch scene
    assert res.bone_map.mapping == expected.bone_map.mapping
    assert res.num_frames == expected.num_frames
    rot = _angle_deg(res.local_rotations, expected.local_rotations)
    dpos = np.abs(res.pelvis_positions - expected.pelvis_positions).max()
    print(f"\nBlender-imported armature vs file: rotation mean {rot.mean():.2e} max {rot.max():.2e} deg, "
          f"pelvis max {1000 * dpos:.4f} mm, root scale {res.root_scale:.5f} vs {expected.root_scale:.5f}")
    assert rot.max() < 0.05 and dpos < 1e-3
    # keys spaced for the 120 fps scene (frame step 4), the action on the rig
    assert rig.animation_data.action == action and action.name == "from_importer"
    fc = _fcurves(rig)[0]
    assert fc.keyframe_points[1].co[0] == pytest.approx(5.0, abs=1e-3)
    # through the panel: source = that armature
    rig.animation_data.action = before
    rs = scene.idol.retarget
    rs.source_type, rs.armature = 'ARMATURE', arm
    assert bpy.ops.idol.retarget_detect() == {'FINISHED'}
    assert rs.map_preset == "cmu" and rs.map_source == f"armature:{arm.name}"
    assert "Head_End" in {b.name for b in rs.source_bones}


def test_fbx_round_trip_armature_matches_the_file(world, tmp_path):
    """Blender's FBX exporter + importer (automatic bone orientation: other bone rolls and rest
    frames, object scale 0.0564, keys shifted by a frame) as the source. The round trip makes
    the pose at the current frame the FBX rest, so the clip is moved 4 frames later behind a
    rest-pose key and exported from there; the imported armature then retargets like the file."""
    from idol_blender.anim.retarget import retarget_to_rig

    rig, scene, expected = world["rig"], world["scene"], world["expected"]
    from idol_blender.anim import compat

    bvh_arm = bpy.data.objects["cmu_01_01"]
    for fc in compat.action_fcurves(bvh_arm.animation_data.action, bvh_arm):  # the clip from frame 5 on
        for prop in ("co", "handle_left", "handle_right"):
            v = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
            fc.keyframe_points.foreach_get(prop, v)
            v[0::2] += 4
            fc.keyframe_points.foreach_set(prop, v)
        fc.update()
    for pb in bvh_arm.pose.bones:  # and a rest-pose key at frame 1
        pb.location, pb.rotation_euler = (0, 0, 0), (0, 0, 0)
        pb.keyframe_insert("location", frame=1)
        pb.keyframe_insert("rotation_euler", frame=1)
    for o in scene.objects:
        o.select_set(o == bvh_arm)
    scene.render.fps, scene.render.fps_base = 120, 1.0
    scene.frame_start, scene.frame_end = 1, 245
    scene.frame_set(1)
    path = str(tmp_path / "cmu.fbx")
    try:
        assert bpy.ops.export_scene.fbx(filepath=path, use_selection=True, object_types={'ARMATURE'}, add_leaf_bones=False,
                                        bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                                        bake_anim_simplify_factor=0.0, global_scale=0.0564) == {'FINISHED'}
        before = set(bpy.data.objects.keys())
        assert bpy.ops.import_scene.fbx(filepath=path, automatic_bone_orientation=True) == {'FINISHED'}
        fbx_arm = next(bpy.data.objects[n] for n in set(bpy.data.objects.keys()) - before
                       if bpy.data.objects[n].type == 'ARMATURE')
        assert abs(fbx_arm.scale[0] - 0.0564) < 1e-4
        action, res = retarget_to_rig(rig, fbx_arm, fps=30, action_name="from_fbx")
    finally:
        scene.render.fps, scene.render.fps_base = 30, 1.0
    assert res.bone_map.mapping == expected.bone_map.mapping
    n = res.num_frames - 1  # the rest frame, then the clip's frames 0, 4, 8, ... at 120 fps
    assert n >= 59
    d = np.linalg.norm(res.joint_positions()[1:, :22] - expected.joint_positions()[:n, :22], axis=-1)
    rot = _angle_deg(res.local_rotations[1:], expected.local_rotations[:n])
    print(f"\nFBX round trip vs file ({n} frames): body joint positions max {1000 * d.max():.3f} mm, "
          f"local rotations mean {rot.mean():.4f} max {rot.max():.4f} deg (units 0.0564 m: "
          f"root scale {res.root_scale:.5f} vs {expected.root_scale:.5f})")
    assert d.max() < 3e-3 and rot.max() < 0.5


def test_bone_map_edit_changes_the_result(world):
    rig, scene = world["rig"], world["scene"]
    rs = scene.idol.retarget
    rs.source_type, rs.filepath = 'FILE', str(BVH)
    assert bpy.ops.idol.retarget_detect() == {'FINISHED'}
    k = 300
    assert bpy.ops.idol.retarget_bake() == {'FINISHED'}
    from idol_core.body import joints as J

    elbow = J.JOINT_INDEX["left_elbow"]
    pose0, _ = _read_back(rig, scene, 1 + k)
    assert np.linalg.norm(pose0[elbow]) > 0.05  # the walk bends the elbow
    item = rs.bone_map["left_elbow"]
    item.source = ""  # the user unmaps the elbow
    assert item.how == "user"
    rs.bone_map["right_wrist"].source = "RightForeArm"  # and drives the right wrist by the forearm
    assert bpy.ops.idol.retarget_bake() == {'FINISHED'}
    pose1, _ = _read_back(rig, scene, 1 + k)
    assert np.linalg.norm(pose1[elbow]) < 1e-4  # unmapped: at rest relative to its parent
    wrist = J.JOINT_INDEX["right_wrist"]
    assert np.linalg.norm(pose1[wrist] - pose0[wrist]) > 1e-3
    meta = json.loads(rig.animation_data.action["idol_retarget"])
    assert "left_elbow" not in meta["bone_map"]["mapping"] and meta["bone_map"]["mapping"]["right_wrist"] == "RightForeArm"
    # a map detected for another source is not applied to this one
    rs.map_source = "file:/elsewhere.bvh"
    assert bpy.ops.idol.retarget_bake() == {'FINISHED'}
    pose2, _ = _read_back(rig, scene, 1 + k)
    np.testing.assert_allclose(pose2, pose0, atol=1e-5)
    assert rs.bone_map["left_elbow"].source == "LeftForeArm"  # re-detected and shown


def test_failed_bake_leaves_the_rig_unchanged(world, monkeypatch):
    from idol_blender.anim import compat

    rig, scene = world["rig"], world["scene"]
    before_action = rig.animation_data.action
    actions = set(bpy.data.actions.keys())
    calls = {"n": 0}
    real = compat.ActionChannels.new_fcurve

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] > 50:
            raise RuntimeError("disk full")
        return real(self, *a, **k)

    monkeypatch.setattr(compat.ActionChannels, "new_fcurve", flaky)
    with pytest.raises(RuntimeError):
        bpy.ops.idol.retarget_bake()
    assert rig.animation_data.action == before_action
    assert set(bpy.data.actions.keys()) == actions
    monkeypatch.undo()
    # a bad source is one line, nothing changes either
    scene.idol.retarget.filepath = str(ROOT / "no_such_clip.bvh")
    with pytest.raises(RuntimeError) as e:
        bpy.ops.idol.retarget_bake()
    assert "not found" in str(e.value) and "Traceback" not in str(e.value)
    assert rig.animation_data.action == before_action and set(bpy.data.actions.keys()) == actions
    scene.idol.retarget.filepath = str(BVH)


def test_cancel_mid_way_leaves_the_rig_unchanged(world):
    """What Esc / Cancel does in the modal operator: close the step generator part-way."""
    from idol_blender.anim.retarget import RetargetRequest, iter_retarget

    rig, scene = world["rig"], world["scene"]
    before_action, actions, scenes = rig.animation_data.action, set(bpy.data.actions.keys()), set(bpy.data.scenes.keys())
    for req, stop_at in ((RetargetRequest(rig.name, motion_path=str(BVH), fps=30), "baking"),
                         (RetargetRequest(rig.name, armature_name="cmu_01_01", fps=30), "sampling the armature")):
        gen = iter_retarget(scene, req)
        seen = []
        for stage, f in gen:
            seen.append(f)
            if stage == stop_at and 0.0 < f < 0.9 and len(seen) > 3:
                break
        assert seen == sorted(seen) and seen[-1] < 1.0  # progress only goes forward
        gen.close()
        assert rig.animation_data.action == before_action
        assert set(bpy.data.actions.keys()) == actions and set(bpy.data.scenes.keys()) == scenes


def test_operator_is_undoable_and_the_panel_draws(world):
    from idol_blender.ui import retarget_panel

    assert 'UNDO' in bpy.types.IDOL_OT_retarget_bake.bl_options
    assert bpy.types.IDOL_PT_retarget.bl_parent_id == "IDOL_PT_main"
    layout = FakeLayout()
    retarget_panel.draw_retarget(layout, bpy.context)
    props = {a[1] for a, _ in layout.calls("prop")}
    assert {"source_type", "filepath", "target", "use_scene_fps", "fps", "foot_cleanup", "root_scale_mode",
            "frame_start"} <= props
    (args, _), = layout.calls("template_list")
    assert args[0] == "IDOL_UL_bone_map" and args[3] == "bone_map"
    ops = [a[0] for a, _ in layout.calls("operator")]
    assert "idol.retarget_detect" in ops and "idol.retarget_bake" in ops
    row = FakeLayout()
    rs = bpy.context.scene.idol.retarget
    retarget_panel.IDOL_UL_bone_map.draw_item(None, bpy.context, row, rs, rs.bone_map[0], 0, rs, "bone_map_index")
    (a, _), = row.calls("prop_search")
    assert a[1] == "source" and a[3] == "source_bones"


def test_runner_retarget_subcommand(world, tmp_path):
    """Last: it opens and saves .blend files in this process."""
    from idol_blender import runner

    blend, out = tmp_path / "avatar.blend", tmp_path / "elsewhere" / "animated.blend"
    (tmp_path / "avatar.npz").write_bytes(b"")
    bpy.data.objects["free_rig"]["idol_avatar_file"] = "//avatar.npz"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    code = runner.main(["retarget", "--blend", str(blend), "--rig", "free_rig", "--motion", str(BVH), "--fps", "30",
                        "--action", "walk", "-o", str(out)])
    assert code == 0 and out.is_file()
    bpy.ops.wm.open_mainfile(filepath=str(out))
    rig = bpy.data.objects["free_rig"]
    assert rig.animation_data.action.name == "walk"
    # the avatar-file path still finds the file from the new folder
    assert rig["idol_avatar_file"] == "//../avatar.npz"
    assert Path(bpy.path.abspath(rig["idol_avatar_file"])).resolve() == (tmp_path / "avatar.npz").resolve()
    assert len(_fcurves(rig)) == 223 and len(_fcurves(rig)[0].keyframe_points) == 688
    assert runner.main(["retarget", "--blend", str(blend), "--rig", "nobody_rig", "--motion", str(BVH),
                        "-o", str(tmp_path / "x.blend")]) == 1
