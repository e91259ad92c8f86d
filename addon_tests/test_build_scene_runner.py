"""`python -m idol_blender.runner build-scene`: avatar.npz (+ motion) -> a .blend (the main job's scene.blend)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_build_scene_with_baked_motion(tmp_path):
    from idol_core.avatar.avatar import save_avatar
    from idol_core.avatar.build import build_avatar
    from idol_core.body import load_body
    from idol_core.body.sampling import sample_surface_by_uv

    body = load_body("free")
    s = sample_surface_by_uv(body, 2000, seed=0)
    save_avatar(tmp_path / "avatar.npz", build_avatar(body, s, colors=np.full((2000, 3), 0.5), betas=np.zeros(body.num_betas)))
    out = tmp_path / "scene.blend"
    r = subprocess.run([sys.executable, "-m", "idol_blender.runner", "build-scene", "--avatar", str(tmp_path / "avatar.npz"),
                        "--name", "me", "--motion", str(ROOT / "examples/motion/cmu_01_01.bvh"), "--fps", "30",
                        "-o", str(out), "--json"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-1500:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["frames"] == round(2752 / 120 * 30) and summary["gaussians"] == 2000
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert {"me_rig", "me_splats", "me_camera"} <= set(bpy.data.objects.keys()) and scene.camera.name == "me_camera"
    rig = bpy.data.objects["me_rig"]
    assert rig.animation_data and rig.animation_data.action.name == summary["action"]
    # Edit Shape / Texture find the avatar file through the rig, relative to the .blend
    from idol_blender.operators.shape import avatar_file

    assert rig["idol_avatar_file"] == "//avatar.npz" and avatar_file(rig) == str(tmp_path / "avatar.npz")
    # the camera sees the avatar: the pelvis projects inside the frame at several frames
    from bpy_extras.object_utils import world_to_camera_view

    for f in (1, scene.frame_end // 2, scene.frame_end):
        scene.frame_set(f)
        p = world_to_camera_view(scene, scene.camera, rig.matrix_world @ rig.pose.bones["pelvis"].head)
        assert 0.05 < p.x < 0.95 and 0.05 < p.y < 0.95 and p.z > 0


def test_build_scene_bad_avatar_is_one_line(tmp_path):
    (tmp_path / "a.npz").write_bytes(b"junk")
    r = subprocess.run([sys.executable, "-m", "idol_blender.runner", "build-scene", "--avatar", str(tmp_path / "a.npz"),
                        "-o", str(tmp_path / "s.blend")], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "s.blend").exists()
