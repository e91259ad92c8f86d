"""Ctrl+Z in headless Blender: Apply Shape and Apply Texture are one undo step each, and undo
gives back exactly the mesh the user had (memfile undo works in the bpy module). Its own file,
last in order: an undo reloads Blender's data, so objects other modules hold would go stale."""
from __future__ import annotations

import bpy
import numpy as np
import pytest

from idol_core.avatar.avatar import save_avatar
from idol_blender.scene import build_avatar_objects
from idol_blender.scene import layout as L
from idol_blender.scene import splats as S
from test_scene_build import synthetic_avatar


@pytest.fixture
def avatar_scene(addon, tmp_path):
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    from idol_core.body import load_body

    body = load_body("free")  # Apply Shape re-reads the body model named in the avatar
    av = synthetic_avatar(body, 2000, seed=3)
    save_avatar(tmp_path / "avatar.npz", av)
    rig, sp = build_avatar_objects(av, "undo", body=body, points_mode=False)
    rig["idol_avatar_file"] = str(tmp_path / "avatar.npz")
    bpy.context.view_layer.objects.active = rig
    bpy.ops.ed.undo_push(message="avatar built")
    return av


def _coords(name: str) -> np.ndarray:
    mesh = bpy.data.objects[name].data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def test_undo_apply_shape(avatar_scene):
    assert bpy.ops.idol.init_shape('EXEC_DEFAULT', True) == {'FINISHED'}
    rig = bpy.data.objects["undo_rig"]
    before_co, before_heads = _coords("undo_splats"), [tuple(b.head_local) for b in rig.data.bones]
    betas = np.array(rig["idol_betas"])
    betas[:2] = (2.0, -1.5)
    rig["idol_betas"] = betas.tolist()
    bpy.ops.ed.undo_push(message="sliders")
    assert bpy.ops.idol.apply_shape('EXEC_DEFAULT', True) == {'FINISHED'}
    assert np.abs(_coords("undo_splats") - before_co).max() > 0.01  # the shape moved the Gaussians
    assert bpy.ops.ed.undo() == {'FINISHED'}
    rig = bpy.data.objects["undo_rig"]
    np.testing.assert_array_equal(_coords("undo_splats"), before_co)
    assert [tuple(b.head_local) for b in rig.data.bones] == before_heads
    np.testing.assert_allclose(np.array(rig["idol_betas"]), betas)  # one step back: the slider edit stays


def test_undo_apply_texture(avatar_scene, tmp_path):
    n = avatar_scene.num_gaussians
    assert bpy.ops.idol.export_texture('EXEC_DEFAULT', True, filepath=str(tmp_path / "t.png"), size=256) == {'FINISHED'}
    sp = bpy.data.objects["undo_splats"]
    img = sp["idol_texture"]
    px = np.ones(256 * 256 * 4, dtype=np.float32)  # the user paints everything white
    img.pixels.foreach_set(px)
    before = S.read_attribute(sp.data, L.ATTR_COLOR, 4, n).copy()
    bpy.context.scene.frame_current = 7  # an edit just before: it must survive the undo
    bpy.ops.ed.undo_push(message="painted")
    assert bpy.ops.idol.apply_texture('EXEC_DEFAULT', True, image=img.name) == {'FINISHED'}
    assert S.read_attribute(bpy.data.objects["undo_splats"].data, L.ATTR_COLOR, 4, n)[:, :3].min() > 0.99
    assert bpy.ops.ed.undo() == {'FINISHED'}
    sp = bpy.data.objects["undo_splats"]
    np.testing.assert_array_equal(S.read_attribute(sp.data, L.ATTR_COLOR, 4, n), before)
    assert bpy.context.scene.frame_current == 7  # exactly the Apply Texture step was undone
