"""The extension manifest and the add-on's source obey Blender's extension rules."""
import ast
import subprocess
import sys
import tomllib

import idol_core
from conftest import ROOT, blender_ext_cli

ADDON_DIR = ROOT / "idol_blender"


def manifest() -> dict:
    with open(ADDON_DIR / "blender_manifest.toml", "rb") as f:
        return tomllib.load(f)


def test_manifest_fields_and_version_matches_idol_core():
    m = manifest()
    assert m["schema_version"] == "1.0.0"
    assert m["id"] == "idol_blender"
    assert m["version"] == idol_core.__version__ == "0.1.0"
    assert m["name"] == "IDOL Avatars"
    assert m["type"] == "add-on"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert m["blender_version_min"] == "4.2.0"
    # one extension for every supported Blender (4.2 LTS .. 5.x, Python 3.11 and 3.13) and platform:
    # no upper Blender version, no platform list (an unsupported platform still installs it and
    # the dependency box says in one line that there is no pinned set), and the only wheel is
    # pure Python (py3-none-any), not tied to one Python version
    assert "blender_version_max" not in m and "platforms" not in m
    assert [w.rsplit("-", 3)[1:] for w in m["wheels"]] == [["py3", "none", "any.whl"]]
    assert m["permissions"]["files"] == "Read photos, model files and write avatars"
    assert m["tagline"] and m["maintainer"]


def test_manifest_passes_blenders_validation():
    r = subprocess.run([sys.executable, blender_ext_cli(), "validate", str(ADDON_DIR)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def _py_files():
    return sorted(p for p in ADDON_DIR.rglob("*.py") if "vendor" not in p.parts)


# Runner-only packages: imported by `idol_blender.runner` after it put idol_core on sys.path,
# never by register(), so module-level idol_core imports there cost the UI nothing.
RUNNER_ONLY = ("dataset",)
# idol_core modules that need only the standard library (checked below), so the add-on may import
# them at module level: the one error hierarchy (errors.AddonError is an IdolError).
STDLIB_ONLY_CORE = ("idol_core.errors",)


def test_core_modules_imported_by_register_need_only_the_standard_library():
    for name in STDLIB_ONLY_CORE:
        tree = ast.parse((ROOT / (name.replace(".", "/") + ".py")).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
            assert not (isinstance(node, ast.ImportFrom) and node.level), f"{name}: relative import"
            for m in mods:
                assert m == "__future__" or m.split(".")[0] in sys.stdlib_module_names, f"{name} imports {m}"


def test_only_relative_imports_of_the_addon_and_no_heavy_module_level_imports():
    heavy = {"torch", "cv2", "scipy", "OpenImageIO", "safetensors", "tqdm", "idol_core"}
    for path in _py_files():
        runner_only = path.relative_to(ADDON_DIR).parts[0] in RUNNER_ONLY
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                assert node.module.split(".")[0] != "idol_blender" or path.name == "runner.py", \
                    f"{path}: absolute import of {node.module}"
        for node in tree.body:  # module level only
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                if (runner_only and n.split(".")[0] == "idol_core") or n in STDLIB_ONLY_CORE:
                    continue
                assert n.split(".")[0] not in heavy, f"{path}: module-level import of {n}"


def test_no_pip_or_network_in_register_and_nothing_heavy_imported(tmp_path):
    """Enable the add-on with subprocess/socket use forbidden; torch & co stay unimported."""
    from conftest import blender_env

    code = f"""
import socket, subprocess, sys
import bpy
import addon_utils
def forbidden(*a, **k):
    raise AssertionError("register() must not start processes or open sockets")
subprocess.Popen = forbidden
socket.socket = forbidden
def fail(ex): raise ex
assert addon_utils.enable("idol_blender", default_set=True, handle_error=fail) is not None
heavy = [m for m in ("torch", "cv2", "scipy", "OpenImageIO", "safetensors")
         if m in sys.modules]
assert not heavy, heavy
addon_utils.disable("idol_blender", default_set=True, handle_error=fail)
print("OK")
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=blender_env(tmp_path),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
