"""Headless-Blender test harness (the `bpy` module; run as `python -m pytest addon_tests`,
in its own process, separate from the idol_core tests).

Every Blender user folder (config, scripts, extensions) points into one temporary
folder for the whole session, set BEFORE bpy is imported, so the user's real Blender
configuration is never read or written. Subprocesses get their own temporary folder
through `blender_env()`.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_USER_DIR = Path(tempfile.mkdtemp(prefix="idol-addon-tests-"))
for _k in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
           "BLENDER_USER_DATAFILES", "BLENDER_SYSTEM_SCRIPTS"):
    os.environ.pop(_k, None)
os.environ["BLENDER_USER_RESOURCES"] = str(_USER_DIR)
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # the checkout's idol_blender / idol_core / build_addon

import bpy  # noqa: E402  (first: it puts Blender's script modules on sys.path)
import addon_utils  # noqa: E402
import pytest  # noqa: E402

ADDON = "idol_blender"


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_USER_DIR, ignore_errors=True)


def blender_env(user_dir: Path, **extra: str) -> dict[str, str]:
    """Environment for a subprocess with its own Blender user folders under `user_dir`."""
    env = dict(os.environ)
    for k in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
              "BLENDER_USER_DATAFILES", "BLENDER_SYSTEM_SCRIPTS", "PYTHONPATH"):
        env.pop(k, None)
    env["BLENDER_USER_RESOURCES"] = str(user_dir)
    env.update(extra)
    return env


def blender_ext_cli() -> str:
    """Blender's own extension tool (bl_pkg's blender_ext.py, shipped inside the bpy module):
    `python blender_ext.py validate <dir|zip>` runs Blender's manifest checks."""
    path = Path(bpy.utils.system_resource('SCRIPTS')) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    assert path.is_file(), path
    return str(path)


def _raise(ex: BaseException) -> None:
    raise ex


@pytest.fixture(scope="session")
def user_dir() -> Path:
    """The session's temporary Blender user folder (BLENDER_USER_RESOURCES)."""
    return _USER_DIR


@pytest.fixture
def factory_scene():
    """Factory settings, empty scene (add-ons disabled by the reset)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene


@pytest.fixture
def addon(factory_scene):
    """The repo's idol_blender enabled the way Blender enables an add-on; disabled after."""
    mod = addon_utils.enable(ADDON, default_set=True, handle_error=_raise)
    assert mod is not None
    yield mod
    addon_utils.disable(ADDON, default_set=True, handle_error=_raise)


@pytest.fixture
def prefs(addon):
    return bpy.context.preferences.addons[ADDON].preferences


class FakeLayout:
    """Records UILayout calls so draw() code runs headless (no real layout exists there).

    prop()/template_ID() check the property exists, so a typo fails the test."""

    _CONTAINERS = {"row", "column", "box", "split", "column_flow", "grid_flow", "panel"}

    def __init__(self, log: list | None = None) -> None:
        self.log = [] if log is None else log

    def __getattr__(self, name: str):
        def call(*args, **kw):
            self.log.append((name, args, kw))
            if name in ("prop", "template_ID"):
                data, prop = args[0], args[1]
                assert prop in data.bl_rna.properties, f"{type(data).__name__} has no {prop!r}"
            if name in self._CONTAINERS:
                return FakeLayout(self.log)
            if name == "operator":
                assert args[0].count(".") == 1, args[0]
                return types.SimpleNamespace()
            if name == "icon":
                return 0
            return None
        return call

    def calls(self, name: str) -> list[tuple[tuple, dict]]:
        return [(a, k) for n, a, k in self.log if n == name]

    def texts(self) -> list[str]:
        return [k.get("text", "") for n, a, k in self.log if "text" in k]
