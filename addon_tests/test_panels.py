"""The sidebar panel's drawing, headless (a recording layout stands in for UILayout)."""
import bpy

from conftest import FakeLayout
from idol_blender import deps
from idol_blender.ui import panels


def test_with_dependencies_the_panel_shows_photo_picker_and_options(addon):
    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    assert [a[1] for a, _ in layout.calls("template_ID")] == ["image"]
    assert {a[1] for a, _ in layout.calls("prop")} >= {"avatar_name", "pose_to_photo", "clothing_layer"}
    assert "Python dependencies found" in layout.texts()
    assert layout.calls("template_icon") == [], "no thumbnail without a photo"


def test_thumbnail_appears_once_a_photo_is_picked(addon):
    image = bpy.data.images.new("photo", 64, 96)
    bpy.context.scene.idol.image = image
    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    assert len(layout.calls("template_icon")) == 1
    assert "64 x 96 px" in layout.texts()


def test_missing_dependencies_replace_the_ui_with_what_to_do(addon, monkeypatch):
    missing = deps.detect((("torch", "torch"), ("idol_no_such_module", "nope")))
    monkeypatch.setattr(deps, "report", lambda refresh=False: missing)
    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    assert "Missing Python modules: idol_no_such_module (nope)" in layout.texts()  # one line
    assert [a[0] for a, _ in layout.calls("operator")] == ["preferences.addon_show"]
    assert layout.calls("template_ID") == []


def test_install_progress_is_drawn_while_a_job_runs(addon, monkeypatch):
    status = deps.JobStatus(True, None, False, 0.4, "Collecting torch==2.13.0", ())
    job = type("Job", (), {"poll": lambda self: status})()
    monkeypatch.setattr(deps, "current_job", lambda: job)
    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    (args, kw), = layout.calls("progress")
    assert kw["factor"] == 0.4 and kw["text"] == "Collecting torch==2.13.0"
    assert "idol.cancel_dependency_install" in [a[0] for a, _ in layout.calls("operator")]


def test_no_pinned_set_is_one_line_that_fits_the_sidebar(addon, monkeypatch):
    # Debian's Blender 4.3 runs Python 3.13 without a 3.13 set in old versions; Python 3.12 has
    # none: one line says so, short enough for the sidebar's default width (a long label is cut
    # in the middle there), shown where something is missing.
    real = deps.lock_choice
    monkeypatch.setattr(deps, "lock_choice", lambda: real((3, 12), "linux", "x86_64"))
    missing = deps.detect((("torch", "torch"), ("idol_no_such_module", "nope")))
    monkeypatch.setattr(deps, "report", lambda refresh=False: missing)
    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    warning = [t for t in layout.texts() if "3.12" in t]
    assert warning == ["No dependency set for Python 3.12"] and len(warning[0]) <= 36
    assert "Missing Python modules: idol_no_such_module (nope)" in layout.texts()


def test_display_buttons_switch_the_avatar_display_in_one_click(addon):
    """With an avatar in the scene the panel shows Points / Splats / Gaussian, the current one
    pressed; pressing one (the operator) switches the display modifier."""
    from test_scene_build import synthetic_avatar, synthetic_body
    from idol_blender.scene import build_avatar_objects, nodes

    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    assert "idol.display_mode" not in [a[0] for a, _ in layout.calls("operator")]  # no avatar: no buttons
    body = synthetic_body()
    _, sp = build_avatar_objects(synthetic_avatar(body, 500), "panel", body=body, points_mode=False)
    for mode in ('GAUSSIAN', 'POINTS', 'SPLATS'):
        layout = FakeLayout()
        panels.draw_main(layout, bpy.context)
        buttons = [(k["text"], k["depress"]) for a, k in layout.calls("operator") if a[0] == "idol.display_mode"]
        current = nodes.get_display_mode(sp)
        assert buttons == [(t, key == current) for key, t in (('POINTS', "Points"), ('SPLATS', "Splats"), ('GAUSSIAN', "Gaussian"))]
        assert bpy.ops.idol.display_mode(mode=mode) == {'FINISHED'}
        assert nodes.get_display_mode(sp) == mode


def test_extra_photos_list_add_thumbnail_remove(addon):
    """Extra photos (issue 16): Add makes a slot with its own picker; a picked image shows a
    thumbnail; the slot's X removes it."""
    s = bpy.context.scene.idol
    assert bpy.ops.idol.extra_photo_add() == {'FINISHED'}
    assert bpy.ops.idol.extra_photo_add() == {'FINISHED'}
    s.extra_photos[1].image = bpy.data.images.new("back", 32, 48)
    layout = FakeLayout()
    panels.draw_main(layout, bpy.context)
    assert [a[1] for a, _ in layout.calls("template_ID")] == ["image", "image", "image"]
    assert len(layout.calls("template_icon")) == 1  # the picked extra photo only
    removes = [a for a, _ in layout.calls("operator") if a[0] == "idol.extra_photo_remove"]
    assert len(removes) == 2
    assert bpy.ops.idol.extra_photo_remove(index=0) == {'FINISHED'}
    assert len(s.extra_photos) == 1 and s.extra_photos[0].image.name == "back"
    import pytest

    with pytest.raises(RuntimeError, match="no extra photo 6"):  # an ERROR report (bpy.ops raises it)
        bpy.ops.idol.extra_photo_remove(index=5)
    assert len(s.extra_photos) == 1
