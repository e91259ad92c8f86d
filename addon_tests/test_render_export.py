"""Render Splats, .ply export, Shape and Texture in headless Blender, checked in numbers against
idol_core: the operator's render of a posed avatar vs idol_core's own render (PSNR), the
exported .ply vs AvatarDeformer, the re-bound shape vs AvatarDeformer with the new betas, the
texture round trip and a painted patch."""
from __future__ import annotations

import math

import bpy
import numpy as np
import pytest
import torch

from conftest import FakeLayout
from idol_core import conventions as C
from idol_core.avatar.avatar import save_avatar
from idol_core.avatar.deform import AvatarDeformer, shaped_rest
from idol_core.body import BodyModel, joints as J
from idol_core.io.images import linear_to_srgb, read_image
from idol_core.io.ply import read_ply
from idol_core.render import Camera, render
from idol_blender.scene import build_avatar_objects, pose_bones_to_smplx, smplx_pose_to_pose_bones
from idol_blender.scene import layout as L
from idol_blender.scene import splats as S
from test_scene_build import TEST_TRANSL, evaluated_instances, quat_angle_deg, synthetic_avatar, synthetic_body, test_pose

W, H = 160, 224


@pytest.fixture(scope="module")
def body():
    return synthetic_body()


@pytest.fixture(scope="module")
def avatar(body):
    av = synthetic_avatar(body, 3000)
    av.opacities[:] = np.clip(av.opacities + 0.3, 0, 1)
    return av


@pytest.fixture
def built(addon, avatar, body, tmp_path):
    path = tmp_path / "avatar.npz"
    save_avatar(path, avatar)
    rig, sp = build_avatar_objects(avatar, "test", body=body, points_mode=False)
    rig["idol_avatar_file"] = str(path)
    bpy.context.view_layer.objects.active = rig
    return rig, sp


def posed(avatar, body, pose, transl, betas=None):
    d = AvatarDeformer(avatar, BodyModel(body, torch.float64), torch.float64)
    with torch.no_grad():
        return d(torch.as_tensor(pose)[None], transl=torch.as_tensor(transl)[None],
                 betas=None if betas is None else torch.as_tensor(betas)[None])


def idol_core_render(avatar, body, pose, transl, cam: Camera, background=(1.0, 1.0, 1.0)):
    out = posed(avatar, body, pose, transl)
    g = out.frame(0).to(dtype=torch.float32)
    with torch.no_grad():
        r = render(g, cam.to(dtype=torch.float32), background=background)
    return r.image.clamp(0, 1).numpy(), r.alpha.numpy()


def opencv_camera(eye=(0.4, 1.1, 2.6), target=(0.1, 0.9, -0.2)) -> Camera:
    return Camera.look_at(list(eye), list(target), W, H, fx=260.0, cx=W / 2 + 6.0, cy=H / 2 - 9.0)


def place_blender_camera(cam: Camera, name: str = "cam"):
    """A Blender camera equal to the OpenCV one, placed with idol_core.conventions."""
    scene = bpy.context.scene
    obj = bpy.data.objects.new(name, bpy.data.cameras.new(name))
    scene.collection.objects.link(obj)
    k = cam.K.double().numpy()
    from mathutils import Matrix

    obj.matrix_world = Matrix(C.opencv_to_blender_camera_world(cam.world_to_camera.double().numpy()).tolist())
    for key, value in C.blender_intrinsics(k, cam.width, cam.height).items():
        setattr(obj.data, key, value)
    obj.data.sensor_fit = 'AUTO'
    obj.data.clip_start, obj.data.clip_end = cam.near, cam.far
    scene.camera = obj
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = cam.width, cam.height, 100
    return obj


def image_pixels(img) -> np.ndarray:
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[::-1]  # top row first


def psnr(a, b) -> float:
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return 10 * math.log10(1.0 / max(mse, 1e-12))


# ---------------------------------------------------------------------------- Render Splats

def test_render_matches_idol_core(built, avatar, body, tmp_path):
    rig, _ = built
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    cam = opencv_camera()
    place_blender_camera(cam)
    assert bpy.ops.idol.render_splats(frames='CURRENT', to_image=True, to_files=True, directory=str(tmp_path / "r"),
                                      file_prefix="f_") == {'FINISHED'}
    want, want_alpha = idol_core_render(avatar, body, pose, TEST_TRANSL, cam)
    img = image_pixels(bpy.data.images["IDOL Render"])
    assert img.shape == (H, W, 4)
    frame = bpy.context.scene.frame_current
    from_file = read_image(tmp_path / "r" / f"f_{frame:04d}.png").rgb
    p_img, p_file = psnr(img[..., :3], want), psnr(from_file, want)
    print(f"\nRender Splats vs idol_core render ({avatar.num_gaussians} Gaussians, {W}x{H}): "
          f"PSNR image {p_img:.1f} dB, file {p_file:.1f} dB")
    assert (want_alpha > 0.5).mean() > 0.05, "the avatar must be in view"
    assert p_img > 35 and p_file > 35


def test_camera_intrinsics_follow_blender(built):
    """K from lens/sensor/shift/pixel aspect projects points where Blender's own camera frame does."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from idol_blender.scene.readback import scene_camera

    scene = bpy.context.scene
    cam = place_blender_camera(opencv_camera())
    rng = np.random.default_rng(0)
    pts_b = np.array(cam.matrix_world)[:3, 3] + rng.normal(0, 0.3, (20, 3)) - 2.5 * np.array(cam.matrix_world)[:3, 2]
    for fit, shift, aspect, res in (('AUTO', (0.0, 0.0), (1, 1), (W, H)), ('VERTICAL', (0.1, -0.07), (1, 1), (300, 200)),
                                    ('HORIZONTAL', (-0.05, 0.12), (2, 1), (200, 260)), ('AUTO', (0.03, 0.02), (1, 1.5), (240, 180))):
        cam.data.sensor_fit, (cam.data.shift_x, cam.data.shift_y) = fit, shift
        scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = aspect
        scene.render.resolution_x, scene.render.resolution_y = res
        cd = scene_camera(scene)
        p_cam = (cd.world_to_camera @ np.c_[C.points_blender_to_smplx(pts_b), np.ones(len(pts_b))].T).T[:, :3]
        uv = (cd.K @ p_cam.T).T
        uv = uv[:, :2] / uv[:, 2:]
        ref = np.array([world_to_camera_view(scene, cam, Vector(p))[:2] for p in pts_b])
        ref = np.c_[ref[:, 0] * res[0], (1 - ref[:, 1]) * res[1]]
        np.testing.assert_allclose(uv, ref, atol=1e-3, err_msg=f"{fit} {shift} {aspect}")


def test_render_range_transparent_and_restores_frame(built, avatar, body, tmp_path):
    rig, _ = built
    scene = bpy.context.scene
    pose2 = test_pose() * 0.5
    smplx_pose_to_pose_bones(rig, test_pose(), TEST_TRANSL, keyframe=1)
    smplx_pose_to_pose_bones(rig, pose2, -TEST_TRANSL, keyframe=2)
    scene.frame_start, scene.frame_end = 1, 2
    scene.frame_set(1)
    cam = opencv_camera()
    place_blender_camera(cam)
    out = tmp_path / "seq"
    assert bpy.ops.idol.render_splats(frames='RANGE', to_image=False, to_files=True, directory=str(out),
                                      file_prefix="s_", background='TRANSPARENT') == {'FINISHED'}
    assert scene.frame_current == 1
    assert sorted(p.name for p in out.iterdir()) == ["s_0001.png", "s_0002.png"]
    assert "IDOL Render" not in bpy.data.images
    got = read_image(out / "s_0002.png")
    want, want_alpha = idol_core_render(avatar, body, pose2, -TEST_TRANSL, cam, background=(0.0, 0.0, 0.0))
    assert got.alpha is not None
    print(f"\nframe 2 (transparent): alpha PSNR {psnr(got.alpha, want_alpha):.1f} dB")
    assert psnr(got.alpha, want_alpha) > 35
    # straight colour where there is coverage: premultiplied equals idol_core's over black
    assert psnr(got.rgb * got.alpha[..., None], want) > 35
    assert np.abs(read_image(out / "s_0001.png").alpha - got.alpha).mean() > 0.01, "the two frames differ"


def test_world_background(built):
    from idol_blender.scene.readback import world_color_srgb

    scene = bpy.context.scene
    assert world_color_srgb(scene) == (0.0, 0.0, 0.0)  # no world: Blender renders black
    world = bpy.data.worlds.new("w")
    scene.world = world
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bg = next(n for n in world.node_tree.nodes if n.type == 'BACKGROUND')
    bg.inputs["Color"].default_value = (0.2, 0.05, 0.5, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    from idol_core.io.images import linear_to_srgb
    want = linear_to_srgb(np.array([0.2, 0.05, 0.5]))
    np.testing.assert_allclose(world_color_srgb(scene), want, atol=1e-6)
    place_blender_camera(opencv_camera())
    assert bpy.ops.idol.render_splats(background='WORLD') == {'FINISHED'}
    corner = image_pixels(bpy.data.images["IDOL Render"])[0, 0]
    np.testing.assert_allclose(corner[:3], want, atol=1 / 255 + 1e-6)


def test_render_without_camera_fails_cleanly(built):
    bpy.context.scene.camera = None
    before = set(bpy.data.images.keys())
    with pytest.raises(RuntimeError) as e:
        bpy.ops.idol.render_splats()
    msg = str(e.value)
    assert "camera" in msg and "Traceback" not in msg
    assert set(bpy.data.images.keys()) == before


# ---------------------------------------------------------------------------- export

def _check_against_idol_core(g, out, label):
    pos_mm = np.linalg.norm(g.means - out.means[0].numpy(), axis=1) * 1000
    want_q = out.quats[0].numpy()
    q = g.quats * np.sign(np.sum(g.quats * want_q, axis=1, keepdims=True))
    print(f"\nexport {label} vs idol_core: positions max {pos_mm.max():.4f} mm, quaternion max |d| {np.abs(q - want_q).max():.2e}")
    assert pos_mm.max() < 1.0
    assert np.abs(q - want_q).max() < 1e-3


def test_export_ply_posed_range_canonical(built, avatar, body, tmp_path):
    rig, sp = built
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    path = tmp_path / "out" / "avatar.ply"
    assert bpy.ops.idol.export_ply(filepath=str(path), what='CURRENT') == {'FINISHED'}
    g = read_ply(path)
    out = posed(avatar, body, pose, TEST_TRANSL)
    _check_against_idol_core(g, out, "current frame (SMPL-X)")
    np.testing.assert_allclose(g.scales, avatar.scales, rtol=1e-5)
    np.testing.assert_allclose(g.opacities, avatar.opacities, atol=1e-5)
    np.testing.assert_allclose(g.colors, avatar.colors, atol=1e-4)
    # Blender axes
    assert bpy.ops.idol.export_ply(filepath=str(tmp_path / "b.ply"), what='CURRENT', frame_space='BLENDER') == {'FINISHED'}
    gb = read_ply(tmp_path / "b.ply")
    np.testing.assert_allclose(gb.means, C.points_smplx_to_blender(g.means), atol=1e-5)
    assert quat_angle_deg(gb.quats, C.orientation_quat_smplx_to_blender(g.quats)).max() < 0.01
    # canonical: the shaped rest pose
    assert bpy.ops.idol.export_ply(filepath=str(tmp_path / "c.ply"), what='CANONICAL') == {'FINISHED'}
    gc = read_ply(tmp_path / "c.ply")
    assert np.abs(gc.means - shaped_rest(avatar, body).means).max() < 1e-5
    assert quat_angle_deg(gc.quats, avatar.quats / np.linalg.norm(avatar.quats, axis=1, keepdims=True)).max() < 0.01
    # a frame range: one file per frame, current frame restored
    scene = bpy.context.scene
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL, keyframe=3)
    smplx_pose_to_pose_bones(rig, np.zeros_like(pose), None, keyframe=4)
    scene.frame_start, scene.frame_end = 3, 4
    scene.frame_set(1)
    assert bpy.ops.idol.export_ply(filepath=str(tmp_path / "seq" / "walk.ply"), what='RANGE') == {'FINISHED'}
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == ["walk_0003.ply", "walk_0004.ply"]
    assert scene.frame_current == 1
    _check_against_idol_core(read_ply(tmp_path / "seq" / "walk_0003.ply"), out, "range frame 3")
    rest = read_ply(tmp_path / "seq" / "walk_0004.ply")
    assert np.abs(rest.means - shaped_rest(avatar, body).means).max() < 1e-5


def test_export_menu_entry(addon):
    from idol_blender.operators import export

    assert export.menu_export in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()
    layout = FakeLayout()
    export.menu_export(type("M", (), {"layout": layout})(), bpy.context)
    assert layout.calls("operator")[0][0][0] == "idol.export_ply"
    assert layout.calls("operator")[0][1]["text"] == "IDOL Gaussians (.ply)"


# ---------------------------------------------------------------------------- shape

@pytest.fixture
def free_built(addon, tmp_path):
    from idol_core.body import load_body

    free = load_body("free")
    av = synthetic_avatar(free, 3000, seed=2)
    path = tmp_path / "free_avatar.npz"
    save_avatar(path, av)
    rig, sp = build_avatar_objects(av, "free", body=free, points_mode=False)
    rig["idol_avatar_file"] = str(path)
    bpy.context.view_layer.objects.active = rig
    return rig, sp, av, free


def test_apply_shape_rebinds_and_keeps_pose(free_built):
    rig, sp, av, free = free_built
    pose = test_pose()
    smplx_pose_to_pose_bones(rig, pose, TEST_TRANSL)
    assert bpy.ops.idol.init_shape() == {'FINISHED'}
    np.testing.assert_allclose(np.array(rig["idol_betas"]), av.betas, atol=1e-6)
    new = np.array(rig["idol_betas"])
    new[:3] = (2.0, -1.5, 1.0)
    new[12] = 0.8
    rig["idol_betas"] = new.tolist()
    before = pose_bones_to_smplx(rig)
    bpy.ops.object.mode_set(mode='POSE')  # where a user poses
    assert bpy.ops.idol.apply_shape() == {'FINISHED'}
    assert rig.mode == 'POSE' and bpy.context.view_layer.objects.active == rig
    bpy.ops.object.mode_set(mode='OBJECT')
    after = pose_bones_to_smplx(rig)
    np.testing.assert_allclose(after[0], before[0], atol=1e-5)
    np.testing.assert_allclose(after[1], before[1], atol=1e-5)
    np.testing.assert_allclose(np.array(rig["idol_betas_applied"]), new)
    out = posed(av, free, pose, TEST_TRANSL, betas=new)
    want = C.points_smplx_to_blender(out.means[0].numpy())
    old = C.points_smplx_to_blender(posed(av, free, pose, TEST_TRANSL).means[0].numpy())
    got = evaluated_instances(sp)["positions"]
    err = np.linalg.norm(got - want, axis=1) * 1000
    print(f"\napply shape (free body, {av.num_gaussians} Gaussians): posed positions vs AvatarDeformer(new betas) "
          f"max {err.max():.4f} mm; the shape moved them up to {1000 * np.linalg.norm(want - old, axis=1).max():.0f} mm")
    assert np.linalg.norm(want - old, axis=1).max() > 0.02, "the new shape must matter"
    assert err.max() < 1.0
    heads = np.array([rig.data.bones[n].head_local for n in J.JOINT_NAMES])
    _, rest_j = BodyModel(free, torch.float64).rest_shape(torch.as_tensor(new)[None])
    np.testing.assert_allclose(heads, C.points_smplx_to_blender(rest_j[0].numpy()), atol=1e-5)
    # probes moved with the joints
    co = np.empty(len(sp.data.vertices) * 3, dtype=np.float32)
    sp.data.vertices.foreach_get("co", co)
    np.testing.assert_allclose(co.reshape(-1, 3)[-L.num_probe_verts():], L.probe_vertices(heads), atol=1e-5)


def test_apply_shape_refuses_without_avatar_file(free_built):
    rig, sp, av, _ = free_built
    assert bpy.ops.idol.init_shape() == {'FINISHED'}
    rig["idol_avatar_file"] = "/nonexistent/avatar.npz"
    co = S.read_attribute(sp.data, L.ATTR_OPACITY, 1)
    with pytest.raises(RuntimeError, match="avatar file not found"):
        bpy.ops.idol.apply_shape()
    np.testing.assert_array_equal(S.read_attribute(sp.data, L.ATTR_OPACITY, 1), co)


# ---------------------------------------------------------------------------- texture

def test_texture_roundtrip_and_painted_patch(built, avatar, tmp_path):
    from idol_core.avatar.texture import texel_index

    _, sp = built
    size = 512
    path = tmp_path / "tex.png"
    assert bpy.ops.idol.export_texture(filepath=str(path), size=size) == {'FINISHED'}
    assert path.is_file() and "idol_uv" in sp.data.attributes
    img = sp["idol_texture"]
    assert tuple(img.size) == (size, size)
    n = avatar.num_gaussians
    before = S.read_attribute(sp.data, L.ATTR_COLOR, 4, n)[:, :3]
    assert bpy.ops.idol.apply_texture() == {'FINISHED'}
    after = S.read_attribute(sp.data, L.ATTR_COLOR, 4, n)[:, :3]
    err = np.abs(linear_to_srgb(after) - avatar.colors)
    print(f"\ntexture round trip ({size}^2, {n} Gaussians): mean abs error {err.mean():.4f}, max {err.max():.4f} (sRGB)")
    assert err.mean() < 0.005
    # paint a red patch in the image: the Gaussians whose texel is inside turn red, the rest stay
    px = np.empty(size * size * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(size, size, 4)
    r0, r1, c0, c1 = 200, 300, 100, 220  # rows from the bottom, columns
    px[r0:r1, c0:c1] = (1.0, 0.0, 0.0, 1.0)
    img.pixels.foreach_set(px.ravel())
    assert bpy.ops.idol.apply_texture(image=img.name) == {'FINISHED'}
    painted = S.read_attribute(sp.data, L.ATTR_COLOR, 4, n)[:, :3]
    row, col = texel_index(avatar.uv, size, size)
    row = size - 1 - row  # Blender's pixel rows count from the bottom
    inside = (row >= r0) & (row < r1) & (col >= c0) & (col < c1)
    assert inside.sum() > 10
    np.testing.assert_allclose(painted[inside], np.tile([1.0, 0.0, 0.0], (inside.sum(), 1)), atol=1e-6)
    np.testing.assert_allclose(painted[~inside], after[~inside], atol=1e-6)
    probes = S.read_attribute(sp.data, L.ATTR_COLOR, 4)[n:]
    np.testing.assert_allclose(probes, np.tile([0.0, 0.0, 0.0, 1.0], (len(probes), 1)))


# ---------------------------------------------------------------------------- panels

class _Layout(FakeLayout):
    """FakeLayout that also accepts custom-property paths ('["idol_betas"]')."""

    def __getattr__(self, name):
        if name == "prop":
            def prop(data, path, **kw):
                self.log.append(("prop", (data, path), kw))
                if not path.startswith('["'):
                    assert path in data.bl_rna.properties
                else:
                    assert path[2:-2] in data
            return prop
        inner = super().__getattr__(name)

        def call(*a, **kw):
            r = inner(*a, **kw)
            return _Layout(self.log) if isinstance(r, FakeLayout) else r
        return call


def test_panels_draw(built):
    from idol_blender.ui import render_panel, shape_panel

    rig, _ = built
    lay = _Layout()
    render_panel.draw_render(lay, bpy.context)
    ops = [a[0] for a, _ in lay.calls("operator")]
    assert ops == ["idol.render_splats", "idol.render_splats", "idol.export_ply"]
    lay = _Layout()
    shape_panel.draw_shape(lay, bpy.context)
    assert [a[0] for a, _ in lay.calls("operator")] == ["idol.init_shape"]
    rig["idol_betas"] = [0.0] * 20
    rig["idol_betas_applied"] = [0.0] * 20
    lay = _Layout()
    shape_panel.draw_shape(lay, bpy.context)
    assert len(lay.calls("prop")) == 10 and [a[0] for a, _ in lay.calls("operator")] == ["idol.apply_shape"]
    assert shape_panel.IDOL_PT_shape_more.poll(bpy.context)
    lay = _Layout()
    render_panel.draw_texture(lay, bpy.context)
    assert [a[0] for a, _ in lay.calls("operator")] == ["idol.export_texture"]
    for cls in ("IDOL_OT_apply_shape", "IDOL_OT_apply_texture", "IDOL_OT_export_texture", "IDOL_OT_init_shape"):
        assert 'UNDO' in getattr(bpy.types, cls).bl_options


def test_render_loop_worker_thread_progress_and_cancel(built, tmp_path):
    """The modal operator's frame loop (what modal() drives on a timer), run here by hand:
    rasterisation in the worker thread, progress, Esc after the first frame, frame restored."""
    import time

    from idol_blender.operators.render import RenderLoop, RenderSettings

    rig, _ = built
    scene = bpy.context.scene
    smplx_pose_to_pose_bones(rig, test_pose(), TEST_TRANSL, keyframe=1)
    smplx_pose_to_pose_bones(rig, np.zeros((J.NUM_JOINTS, 3)), None, keyframe=3)
    place_blender_camera(opencv_camera())
    scene.frame_set(2)

    def drive(loop, cancel_after=None):
        seen = set()
        for _ in range(2000):
            state = loop.step(bpy.context)
            seen.add(round(loop.total_fraction, 3))
            if cancel_after is not None and len(loop.results) >= cancel_after:
                loop.cancel()
            if state != 'RUNNING':
                return state, seen
            time.sleep(0.01)
        raise AssertionError("render loop did not finish")

    settings = RenderSettings((1, 2, 3), 2, True, True, str(tmp_path / "loop"), "l_", 'WHITE', False)
    loop = RenderLoop(settings)
    state, seen = drive(loop)
    assert state == 'DONE' and [r.frame for r in loop.results] == [1, 2, 3] and scene.frame_current == 2
    assert len(seen) >= 3 and max(seen) == 1.0
    assert "3 frame(s)" in loop.deliver(bpy.context) and "IDOL Render" in bpy.data.images
    assert sorted(p.name for p in (tmp_path / "loop").iterdir()) == ["l_0001.png", "l_0002.png", "l_0003.png"]
    loop = RenderLoop(RenderSettings((1, 2, 3), 2, False, True, str(tmp_path / "cancel"), "c_", 'WHITE', False))
    state, _ = drive(loop, cancel_after=1)
    assert state == 'CANCELLED' and len(loop.results) == 1 and scene.frame_current == 2
    assert [p.name for p in (tmp_path / "cancel").iterdir()] == ["c_0001.png"]


def test_numpy_matrix_to_quat_is_idol_cores():  # the read-back (scene/readback.py) uses idol_core.quat's
    from idol_core.quat import from_matrix as matrix_to_quat
    from idol_core.rotations import axis_angle_to_matrix, matrix_to_quat as core

    rng = np.random.default_rng(5)
    m = axis_angle_to_matrix(torch.as_tensor(rng.normal(0, 1.5, (4000, 3)))).numpy()
    m = 0.6 * m + 0.4 * m[rng.permutation(len(m))]  # blended, non-orthogonal like LBS
    np.testing.assert_allclose(matrix_to_quat(m), core(torch.as_tensor(m)).numpy(), atol=1e-12)
