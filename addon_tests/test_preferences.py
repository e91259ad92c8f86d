"""Preferences: defaults, the frozen view, the external site-packages folder, drawing."""
import sys
from pathlib import Path

import bpy

from conftest import FakeLayout
from idol_blender import deps, paths
from idol_blender.preferences import (
    DEFAULTS, EMBEDDED_DEFAULT_LABEL, IDOL_AddonPreferences, addon_settings,
)


def test_defaults(prefs):
    assert IDOL_AddonPreferences.bl_idname == paths.PACKAGE == "idol_blender"
    assert prefs.checkpoint_path == ""          # = embedded default
    assert prefs.smplx_dir == ""
    assert prefs.device == 'cpu'
    assert {i.identifier for i in prefs.bl_rna.properties["device"].enum_items} == {"cpu", "cuda"}
    assert prefs.num_gaussians == 50_000
    assert prefs.bl_rna.properties["smplx_dir"].subtype == 'DIR_PATH'
    assert prefs.bl_rna.properties["checkpoint_path"].subtype == 'FILE_PATH'
    assert prefs.external_site_packages == ""
    assert addon_settings(bpy.context) == DEFAULTS


def test_settings_view_is_plain_and_frozen(prefs, tmp_path):
    prefs.checkpoint_path = str(tmp_path / "model.safetensors")
    prefs.device = 'cuda'
    prefs.num_gaussians = 200_000
    prefs.pip_extra_args = "--no-index --find-links '/my wheels'"
    s = addon_settings(bpy.context)
    assert s.checkpoint == tmp_path / "model.safetensors"
    assert (s.device, s.num_gaussians, s.smplx_dir) == ("cuda", 200_000, None)
    assert s.pip_extra_args == ("--no-index", "--find-links", "/my wheels")
    try:
        s.device = "cpu"
    except AttributeError:  # dataclasses.FrozenInstanceError
        pass
    else:
        raise AssertionError("settings must be frozen")


def test_settings_without_the_addon_are_the_defaults(factory_scene):
    assert addon_settings(bpy.context) == DEFAULTS


def test_external_site_packages_goes_on_sys_path_and_back(prefs, tmp_path):
    ext = tmp_path / "site-packages"
    (ext / "idol_fake_dep").mkdir(parents=True)
    (ext / "idol_fake_dep" / "__init__.py").write_text("")
    required = (("idol_fake_dep", "idol-fake-dep"),)
    assert deps.detect(required).missing == ("idol_fake_dep",)

    prefs.external_site_packages = str(ext)
    assert sys.path[-1] == str(ext), "external folder goes last (Blender's modules win)"
    assert deps.detect(required).ok
    assert "idol_fake_dep" not in sys.modules, "detection must not import"

    prefs.external_site_packages = ""
    assert str(ext) not in sys.path
    assert deps.detect(required).missing == ("idol_fake_dep",)


def _draw_prefs(prefs) -> FakeLayout:
    layout = FakeLayout()

    class Proxy:  # the real preferences with a recording layout
        def __getattr__(self, name):
            return getattr(prefs, name)
    proxy = Proxy()
    proxy.layout = layout
    IDOL_AddonPreferences.draw(proxy, bpy.context)
    return layout


def test_preferences_draw_shows_embedded_default_and_dependency_box(prefs):
    layout = _draw_prefs(prefs)
    drawn = {a[1] for a, _ in layout.calls("prop")}
    assert {"checkpoint_path", "smplx_dir", "device", "num_gaussians",
            "external_site_packages", "pip_extra_args"} <= drawn
    assert any(EMBEDDED_DEFAULT_LABEL in t for t in layout.texts())
    assert any(t.startswith("torch") for t in layout.texts())
    ops = [a[0] for a, _ in layout.calls("operator")]
    assert "idol.check_dependencies" in ops and "idol.copy_pip_command" in ops
    assert "idol.install_dependencies" not in ops, "nothing missing here: no install button"

    prefs.checkpoint_path = "/some/model.safetensors"
    assert not any(EMBEDDED_DEFAULT_LABEL in t for t in _draw_prefs(prefs).texts()
                   if t.startswith("Using"))


def test_preferences_draw_offers_install_when_something_is_missing(prefs, monkeypatch):
    missing = deps.detect((("torch", "torch"), ("idol_no_such_module", "idol-nope")))
    monkeypatch.setattr(deps, "report", lambda refresh=False: missing)
    layout = _draw_prefs(prefs)
    assert "idol.install_dependencies" in [a[0] for a, _ in layout.calls("operator")]
    assert "idol_no_such_module (idol-nope): missing" in layout.texts()  # module and pip name
    assert any(str(Path(t.split(": ", 1)[-1])).endswith("site-packages")
               for t in layout.texts() if t.startswith("Private folder"))
