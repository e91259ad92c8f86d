"""The Retarget panel's Video source in headless Blender: a tiny synthetic video (6 frames of
the CMU walk on the free body, 192 px) -> the motion extracted in a worker thread -> an
Action on the avatar rig; cancelling mid-way and a bad video leave the rig as it was."""
from __future__ import annotations

import addon_utils
import bpy
import numpy as np
import pytest

from conftest import ADDON, FakeLayout, ROOT


def _raise(ex):
    raise ex


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    from idol_core.avatar.build import build_avatar
    from idol_core.body import load_body
    from idol_core.body.sampling import sample_surface_by_uv
    from idol_core.motion import read_motion, retarget
    from idol_core.motion.smplx_rig import rest_joints_of
    from idol_core.video import write_video
    from idol_core.video.synthetic import place_motion, render_clip

    from idol_blender.scene import build_avatar_objects

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(ADDON, default_set=True, handle_error=_raise)
    body = load_body("free")
    s = sample_surface_by_uv(body, 800, seed=0)
    avatar = build_avatar(body, s, colors=np.full((len(s), 3), 0.6), betas=np.zeros(body.num_betas))
    rig, _ = build_avatar_objects(avatar, "free", body=body)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 10, 1.0
    betas = np.zeros(10)
    res = retarget(read_motion(ROOT / "examples/motion/cmu_01_01.bvh"), body, fps=10, betas=betas)
    fp, tr = place_motion(res.full_pose()[60:66], res.params["transl"][60:66], rest_joints_of(body, betas), 80.0, 3.5, 1.3)
    clip = render_clip(body, fp, tr, betas, 10.0, (192, 192))
    tmp = tmp_path_factory.mktemp("video")
    video = write_video(tmp / "walk_clip.mp4", clip.frames, 10.0)
    bad = tmp / "broken.mp4"
    bad.write_bytes(b"\x00" * 64)
    yield {"rig": rig, "scene": scene, "video": video, "bad": bad}
    addon_utils.disable(ADDON, default_set=True, handle_error=_raise)
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_bake_from_a_video(world):
    from idol_blender.anim import compat
    from idol_blender.anim.video import cache_path

    rig, scene, video = world["rig"], world["scene"], world["video"]
    rs = scene.idol.retarget
    rs.source_type, rs.video_path, rs.target = 'VIDEO', str(video), rig
    rs.video_start, rs.video_end = 0.0, 0.0
    cached = cache_path(str(video), 0, 0.0, None)
    cached.unlink(missing_ok=True)
    assert bpy.ops.idol.retarget_detect() == {'FINISHED'}  # the SMPL-X map, joint for joint
    assert rs.map_preset == "smplx" and rs.bone_map["left_knee"].source == "left_knee"
    assert bpy.ops.idol.retarget_bake() == {'FINISHED'}
    action = rig.animation_data.action
    assert action.name == f"{rig.name}_walk_clip"
    fcs = compat.action_fcurves(action, rig)
    assert len(fcs) == 55 * 4 + 3
    co = np.empty(2 * len(fcs[0].keyframe_points), dtype=np.float32)
    fcs[0].keyframe_points.foreach_get("co", co)
    assert len(co) // 2 == 6 and np.isfinite(co).all()
    assert cached.is_file()  # a second bake reuses the extracted motion
    names = set(bpy.data.actions.keys())
    assert bpy.ops.idol.retarget_bake() == {'FINISHED'}
    assert len(set(bpy.data.actions.keys()) - names) == 1


def test_cancel_and_bad_video_leave_the_rig_unchanged(world):
    from idol_blender.anim.retarget import RetargetRequest, iter_retarget
    from idol_blender.anim.video import cache_path

    rig, scene, video = world["rig"], world["scene"], world["video"]
    before, actions = rig.animation_data.action if rig.animation_data else None, set(bpy.data.actions.keys())
    req = RetargetRequest(rig.name, video_path=str(video), video_start=0.1, fps=10)  # not cached yet
    cached = cache_path(str(video), 0, 0.1, None)
    cached.unlink(missing_ok=True)
    gen = iter_retarget(scene, req)
    seen = []
    for stage, f in gen:
        seen.append((stage, f))
        if stage.startswith("video: detect"):
            break
    gen.close()  # Esc: the worker stops at its next progress report
    assert seen and seen[-1][0].startswith("video:") and seen[-1][1] < 0.8
    assert not cached.exists()
    assert (rig.animation_data.action if rig.animation_data else None) == before
    assert set(bpy.data.actions.keys()) == actions
    rs = scene.idol.retarget
    rs.source_type, rs.video_path, rs.target = 'VIDEO', str(world["bad"]), rig
    with pytest.raises(RuntimeError) as e:
        bpy.ops.idol.retarget_bake()
    assert "not a readable video" in str(e.value) and "Traceback" not in str(e.value)
    assert set(bpy.data.actions.keys()) == actions


def test_panel_draws_the_video_source(world):
    from idol_blender.ui import retarget_panel

    rs = bpy.context.scene.idol.retarget
    rs.source_type = 'VIDEO'
    layout = FakeLayout()
    retarget_panel.draw_retarget(layout, bpy.context)
    props = {a[1] for a, _ in layout.calls("prop")}
    assert {"source_type", "video_path", "video_person", "video_start", "video_end", "target"} <= props
