"""The demo stage (idol_blender.scene.stage) around a posed avatar in the Gaussian mode: floor,
pillar, sun and camera are made and placed, and a real render (Cycles, small) shows the depth
ordering: the pillar hides the avatar behind it, the avatar stands in front of the floor and
casts a shadow on it."""
from __future__ import annotations

import bpy
import numpy as np
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

from idol_blender.scene.readback import gaussian_arrays
from idol_blender.scene import build_avatar_objects, nodes, smplx_pose_to_pose_bones
from idol_blender.scene.stage import build_demo_stage
import pytest
from test_scene_build import TEST_TRANSL, synthetic_avatar, synthetic_body
from test_scene_build import test_pose as a_test_pose

W, H = 48, 64


@pytest.fixture(scope="module")
def body():
    return synthetic_body()


def _pixel(scene, point) -> tuple[int, int]:
    """(row from the top, column) of a world point in the scene camera's render."""
    p = world_to_camera_view(scene, scene.camera, Vector(point))
    return int((1 - p.y) * H), int(p.x * W)


def _depth(scene, point) -> float:
    return float(world_to_camera_view(scene, scene.camera, Vector(point)).z)


def test_demo_stage_places_and_renders_in_depth_order(factory_scene, body, tmp_path):
    av = synthetic_avatar(body, 3000, colors=(0.95, 0.45, 0.15))
    av.opacities[:] = 1.0
    scene = bpy.context.scene
    rig, sp = build_avatar_objects(av, "stage", scene.collection, body=body, points_mode=False)
    smplx_pose_to_pose_bones(rig, a_test_pose(), TEST_TRANSL)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    means = gaussian_arrays(dg, sp, posed=True, frame="BLENDER").means
    lo, hi = means.min(0), means.max(0)
    stage = build_demo_stage(scene, lo, hi, (W, H))
    nodes.set_display_mode(sp, 'GAUSSIAN')
    dg.update()  # the new objects' world matrices

    # Placement: floor top under the lowest Gaussian, pillar between the camera and the avatar.
    assert scene.camera is stage.camera and stage.sun.data.type == 'SUN' and stage.sun.data.use_shadow
    floor_z = max(v.co.z for v in stage.floor.data.vertices)
    assert abs(floor_z - lo[2]) < 1e-6
    pillar = np.array([stage.pillar.matrix_world @ v.co for v in stage.pillar.data.vertices])
    assert _depth(scene, pillar.mean(0)) < min(_depth(scene, m) for m in means[:: 50])
    # the pillar hides a part of the avatar in the picture, not all of it
    cols = [_pixel(scene, m)[1] for m in means]
    pcols = [_pixel(scene, p)[1] for p in pillar]
    hidden = np.mean([(min(pcols) <= c <= max(pcols)) for c in cols])
    assert 0.1 < hidden < 0.8

    scene.render.engine = 'CYCLES'
    scene.cycles.samples, scene.cycles.device, scene.cycles.use_denoising = 32, 'CPU', False
    scene.cycles.transparent_max_bounces = 128
    scene.view_settings.view_transform = 'Standard'
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.render.filepath = str(tmp_path / "stage.exr")
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(scene.render.filepath)
    px = np.array(img.pixels[:]).reshape(H, W, 4)[::-1, :, :3]  # top row first
    bpy.data.images.remove(img)

    def patch(point):
        r, c = _pixel(scene, point)
        return px[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].reshape(-1, 3).mean(0)

    # The pillar's front, where the avatar is right behind it: the pillar's blue, not the avatar's orange.
    front = pillar[np.argsort(pillar[:, 1])[:4]].mean(0)  # the 4 corners nearest the camera (-y)
    behind = means[np.argmin([abs(_pixel(scene, m)[0] - _pixel(scene, front)[0]) + abs(_pixel(scene, m)[1] - _pixel(scene, front)[1])
                              for m in means])]
    assert _depth(scene, behind) > _depth(scene, front)
    blue = patch(front)
    assert blue[2] > 1.5 * blue[0], f"pillar pixel {blue}"
    # The avatar's head, above the pillar: the avatar's colour (in front of the floor and the world).
    head = means[np.argmax(means[:, 2])] - np.array([0.0, 0.0, 0.05])
    orange = patch(head)
    assert orange[0] > 1.5 * orange[2], f"head pixel {orange}"
    print(f"\ndemo stage, Cycles {W}x{H}: pillar pixel {blue.round(3)}, head pixel {orange.round(3)}")
