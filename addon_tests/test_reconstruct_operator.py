"""The Reconstruct operator in headless Blender: photo -> rig + splats in one undo step,
errors as reports with the scene untouched, cancellation, the background job."""
from __future__ import annotations

import time
from pathlib import Path

import bpy
import numpy as np
import pytest
from recording import Recorder

ROOT = Path(__file__).resolve().parents[1]
PHOTO = ROOT / "examples" / "photos" / "pose2sim_cam01_frame000.jpg"


@pytest.fixture
def photo_scene(addon, prefs, tmp_path):
    prefs.num_gaussians = 3000
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))  # avatar files go next to it
    scene = bpy.context.scene
    scene.idol.image = bpy.data.images.load(str(PHOTO))
    scene.idol.avatar_name = "pose2sim"
    return scene


def _objects():
    return sorted(o.name for o in bpy.data.objects)


def test_reconstruct_builds_rig_and_splats(photo_scene, tmp_path):
    assert bpy.ops.idol.reconstruct() == {'FINISHED'}
    rig, splats = bpy.data.objects["pose2sim_rig"], bpy.data.objects["pose2sim_splats"]
    assert rig.type == 'ARMATURE' and len(rig.data.bones) == 55
    assert len(splats.vertex_groups) == 55 and splats.modifiers[0].type == 'ARMATURE'
    assert {"color", "scale", "rotation", "opacity"} <= set(splats.data.attributes.keys())
    # posed like the photo: some bones rotated away from rest
    angles = [pb.rotation_quaternion.angle for pb in rig.pose.bones]
    assert max(angles) > 0.2
    out = tmp_path / "idol_pose2sim"
    assert (out / "avatar.npz").is_file() and (out / "preview.png").is_file()
    assert rig["idol_avatar_file"] == str(out / "avatar.npz")
    # colour attribute carries the photo's colours (not one flat value)
    n = len(splats.data.vertices)
    col = np.empty(n * 4, dtype=np.float32)
    splats.data.attributes["color"].data.foreach_get("color", col)
    assert col.reshape(n, 4)[:, :3].std(0).mean() > 0.02
    # the Clothing Layer option reaches idol_core: off, the fit has no layer
    import json

    assert "clothing" in json.loads((out / "smplx.json").read_text())
    photo_scene.idol.clothing_layer, photo_scene.idol.avatar_name = False, "bare"
    assert bpy.ops.idol.reconstruct() == {'FINISHED'}
    assert "clothing" not in json.loads((tmp_path / "idol_bare" / "smplx.json").read_text())


def test_reconstruct_with_an_extra_photo_records_both_photos(photo_scene, tmp_path):
    """Issue 16: the sidebar's extra photo goes into Reconstruct; the avatar file records the
    main photo and the extra one (names + sha256) and the panel lists them."""
    from conftest import FakeLayout

    from idol_blender.ui import panels
    from idol_core.avatar.avatar import load_avatar
    from idol_core.avatar.sources import file_sha256, source_photos

    back = ROOT / "examples" / "photos" / "pose2sim_cam03_frame000.jpg"
    assert bpy.ops.idol.extra_photo_add() == {'FINISHED'}
    photo_scene.idol.extra_photos[0].image = bpy.data.images.load(str(back))
    assert bpy.ops.idol.reconstruct() == {'FINISHED'}
    rig = bpy.data.objects["pose2sim_rig"]
    sources = source_photos(load_avatar(rig["idol_avatar_file"]).meta)
    assert [(s.name, s.sha256, s.role) for s in sources] == [
        (PHOTO.name, file_sha256(PHOTO), "front"), (back.name, file_sha256(back), "extra")]
    assert list(rig["idol_source_photos"]) == [PHOTO.name, back.name]
    layout = FakeLayout()
    panels.draw_sources(layout, bpy.context)
    assert "Made from 2 photos:" in layout.texts() and f"main: {PHOTO.name}" in layout.texts()
    assert len(layout.calls("template_icon")) == 2  # both images are in the file: thumbnails


def test_an_extra_photo_with_nobody_is_a_report_and_leaves_the_scene(photo_scene):
    blank = bpy.data.images.new("blank", 320, 480)
    blank.pixels.foreach_set(np.ones(320 * 480 * 4, np.float32))
    assert bpy.ops.idol.extra_photo_add() == {'FINISHED'}
    photo_scene.idol.extra_photos[0].image = blank
    before = _objects()
    with pytest.raises(RuntimeError, match="extra photo 1"):
        bpy.ops.idol.reconstruct()
    assert _objects() == before


def test_the_photo_camera_sees_the_posed_rig_as_the_photo_did(photo_scene, tmp_path):
    """Reconstruct adds '<rig>_photo_camera' (the fit's focal, pitch, roll): through it the rig's
    pelvis lands where the fitted body's pelvis projects in the photo."""
    from bpy_extras.object_utils import world_to_camera_view

    from idol_core.body import load_body
    from idol_core.body.params import BodyParams, body_vertices
    from idol_core.fit.api import load_fit_json

    assert bpy.ops.idol.reconstruct() == {'FINISHED'}
    rig, cam = bpy.data.objects["pose2sim_rig"], bpy.data.objects["pose2sim_rig_photo_camera"]
    assert cam.type == 'CAMERA' and bpy.context.scene.camera is not cam  # added, not made the scene camera
    w, h = cam["idol_photo_size"]
    photo_scene.render.resolution_x, photo_scene.render.resolution_y = w, h
    fit = load_fit_json(tmp_path / "idol_pose2sim" / "smplx.json")
    _, joints = body_vertices(load_body("free"), BodyParams.from_idol_json(fit))
    c = fit["camera"]
    p = c["R"] @ joints[0] + c["t"]
    expect = np.array([c["focal"][0] * p[0] / p[2] + c["princpt"][0], c["focal"][1] * p[1] / p[2] + c["princpt"][1]])
    bpy.context.view_layer.update()
    ndc = world_to_camera_view(photo_scene, cam, rig.matrix_world @ rig.pose.bones["pelvis"].head)
    got = np.array([ndc.x * w, (1.0 - ndc.y) * h])
    assert np.linalg.norm(got - expect) < 3.0, (got, expect)
    assert abs(fit["camera_info"]["pitch_deg"]) > 3.0  # this photo is taken from above


def test_bad_photo_reports_one_line_and_leaves_scene(photo_scene, tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    img = bpy.data.images.new("blank", 64, 64)  # a blank image: no person in it
    img.generated_color = (1, 1, 1, 1)
    photo_scene.idol.image = img
    before = _objects()
    with pytest.raises(RuntimeError) as e:  # bpy.ops turns a CANCELLED + ERROR report into RuntimeError
        bpy.ops.idol.reconstruct()
    assert "\n" not in str(e.value).strip().split("Error: ", 1)[-1].strip()
    assert "Traceback" not in str(e.value)
    assert _objects() == before


def test_background_job_progress_and_cancel():
    from idol_blender.background import BackgroundJob

    seen = []

    def work(progress):
        for i in range(1000):
            progress(f"step {i}", i / 1000)
            seen.append(i)
            time.sleep(0.002)
        return "done"

    job = BackgroundJob(work).start()
    time.sleep(0.05)
    job.cancel()
    job.join(5)
    st = job.state()
    assert st.done and st.cancelled and st.error is None and st.result is None and len(seen) < 1000
    ok = BackgroundJob(lambda p: (p("a", 0.5), 42)[1]).start()
    ok.join(5)
    assert ok.state().result == 42 and ok.state().fraction == 0.5
    bad = BackgroundJob(lambda p: 1 / 0).start()
    bad.join(5)
    assert isinstance(bad.state().error, ZeroDivisionError)


def test_ctrl_z_undoes_a_reconstruction_and_redo_restores_it(photo_scene):
    """Reconstruct is ONE undo step (bl_options UNDO; called with undo=True as the UI calls it):
    undo removes rig + splats and nothing before them, redo brings them back whole."""
    photo_scene.frame_current = 7  # an edit just before: it must survive the undo
    bpy.ops.ed.undo_push(message="before reconstruct")
    before = _objects()
    assert bpy.ops.idol.reconstruct('EXEC_DEFAULT', True) == {'FINISHED'}  # undo=True: as from the UI
    assert {"pose2sim_rig", "pose2sim_splats"} <= set(_objects())
    assert bpy.ops.ed.undo() == {'FINISHED'}
    assert _objects() == before and bpy.context.scene.frame_current == 7
    assert bpy.ops.ed.redo() == {'FINISHED'}
    assert {"pose2sim_rig", "pose2sim_splats"} <= set(_objects())
    splats = bpy.data.objects["pose2sim_splats"]
    assert splats.modifiers[0].object == bpy.data.objects["pose2sim_rig"]  # the restored objects are whole


class _Context:
    """bpy.context with a recording window manager and workspace (the modal path's UI)."""

    def __init__(self, **over):
        self.__dict__.update(over)

    def __getattr__(self, name):
        return getattr(bpy.context, name)


def test_the_done_line_stays_in_the_status_bar(photo_scene, monkeypatch):
    """The modal path as a button click runs it (timer events until the job ends): the outcome
    line is reported AND left in the status bar (status_text_set), then cleared by a one-shot
    app timer, which leaves a newer status line of ours alone."""
    from idol_blender.operators.base import IDOLOperator
    from idol_blender.operators.modal import OUTCOME_SECONDS, ModalProgress
    from idol_blender.operators.reconstruct import IDOL_OT_reconstruct as Op

    timers = []
    monkeypatch.setattr(bpy.app.timers, "register", lambda fn, first_interval=0.0: timers.append((fn, first_interval)))

    class Harness(ModalProgress):
        guarded, expected_errors = IDOLOperator.guarded, ()
        modal, _finish, _cleanup, _start, to_settings = Op.modal, Op._finish, Op._cleanup, Op._start, Op.to_settings

        def __init__(self):
            self.reports = []

        def report(self, kind, message):
            self.reports.append((set(kind), message))

    wm, ws = Recorder(), Recorder()
    ctx = _Context(window_manager=wm, workspace=ws, window="win", screen=None)
    op = Harness()
    op._settings = op.to_settings(ctx)
    op._job = op._start(op._settings, ctx.scene)
    op._modal_begin(ctx, 0.2)
    event = type("Event", (), {"type": 'TIMER', "value": 'NOTHING'})()
    result, deadline = {'RUNNING_MODAL'}, time.monotonic() + 600
    while result == {'RUNNING_MODAL'} and time.monotonic() < deadline:
        time.sleep(0.05)
        result = op.modal(ctx, event)
    assert result == {'FINISHED'}
    info = [m for k, m in op.reports if k == {'INFO'}]
    assert len(info) == 1 and info[0].startswith("pose2sim_rig + pose2sim_splats: 3000 Gaussians")
    status = [c[1][0] for c in ws.calls if c[0] == "status_text_set"]
    assert status[-1] == f"IDOL: {info[0]}" and None in status[:-1]  # progress line cleared, then the outcome
    assert [c[0] for c in wm.calls].count("progress_end") == 1
    (clear, seconds), = timers
    assert seconds == OUTCOME_SECONDS
    assert clear() is None and ws.calls[-1] == ("status_text_set", (None,), {})   # one-shot clear
    # a newer status of ours (another job started meanwhile) is not cleared by an old timer
    op._modal_outcome(ctx, "IDOL: first")
    op._modal_begin(ctx, 0.2)
    n = len(ws.calls)
    timers[-1][0]()
    assert len(ws.calls) == n
    op._modal_end(ctx)
