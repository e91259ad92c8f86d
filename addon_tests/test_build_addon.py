"""build_addon.py makes a deterministic extension zip that installs and enables in a
headless Blender (own temporary user folders, in a subprocess); idol_core ships as a wheel
that Blender installs outside the extension's folder (no extension policy warnings)."""
import hashlib
import base64
import io
import json
import subprocess
import sys
import tomllib
import zipfile

import pytest

import build_addon
import idol_core
from conftest import ROOT, blender_env, blender_ext_cli

PKG = "bl_ext.user_default.idol_blender"


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    return build_addon.build(tmp_path_factory.mktemp("dist"))


WHEEL = f"wheels/idol_core-{idol_core.__version__}-py3-none-any.whl"


def test_zip_name_and_layout(built_zip):
    assert built_zip.name == f"idol_blender-{idol_core.__version__}.zip"
    names = zipfile.ZipFile(built_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    # one pinned set per Blender Python, and no stale single-Python one
    assert {"requirements-blender-py311.txt", "requirements-blender-py313.txt", "runner.py"} <= set(names)
    assert "requirements-blender.txt" not in names
    with zipfile.ZipFile(built_zip) as zf:
        for lock in build_addon.REQUIREMENTS:
            assert zf.read(lock.name) == lock.read_bytes()
    assert WHEEL in names
    # idol_core only inside the wheel: no vendored tree, no other top-level package
    assert not [n for n in names if n.startswith(("vendor/", "idol_core/"))]
    assert [n for n in names if n.startswith("wheels/")] == [WHEEL]
    addon_py = {p.relative_to(ROOT / "idol_blender").as_posix()
                for p in (ROOT / "idol_blender").rglob("*.py") if "__pycache__" not in p.parts}
    assert addon_py <= set(names)
    for n in names:
        assert "__pycache__" not in n and not n.endswith(".pyc")
        assert "/tests/" not in "/" + n
    assert names == sorted(names)
    assert {i.date_time for i in zipfile.ZipFile(built_zip).infolist()} == {(1980, 1, 1, 0, 0, 0)}
    with zipfile.ZipFile(built_zip) as zf:
        m = tomllib.loads(zf.read("blender_manifest.toml").decode())
    assert m["wheels"] == ["./" + WHEEL]


def test_wheel_is_a_valid_pure_python_wheel_of_idol_core(built_zip):
    with zipfile.ZipFile(built_zip) as zf:
        data = zf.read(WHEEL)
    whl = zipfile.ZipFile(io.BytesIO(data))
    names = whl.namelist()
    dist_info = f"idol_core-{idol_core.__version__}.dist-info"
    core = {"idol_core/" + p.relative_to(ROOT / "idol_core").as_posix()
            for p in (ROOT / "idol_core").rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"}
    # every file of idol_core, assets (model, free body) and configs included
    assert {n for n in names if n.startswith("idol_core/")} == core
    assert {"idol_core/assets/free_body.npz", "idol_core/assets/models/tiny.safetensors",
            "idol_core/train/configs/tiny_default.json"} <= core
    assert names[-1] == f"{dist_info}/RECORD"
    wheel_meta = whl.read(f"{dist_info}/WHEEL").decode()
    assert "Root-Is-Purelib: true" in wheel_meta and "Tag: py3-none-any" in wheel_meta
    meta = whl.read(f"{dist_info}/METADATA").decode()
    assert "Name: idol-core\n" in meta and f"Version: {idol_core.__version__}\n" in meta
    # RECORD lists every other file with its sha256 and size (PEP 376/427)
    rows = [ln.split(",") for ln in whl.read(f"{dist_info}/RECORD").decode().splitlines()]
    assert [r[0] for r in rows] == names
    for path, digest, size in rows[:-1]:
        blob = whl.read(path)
        want = base64.urlsafe_b64encode(hashlib.sha256(blob).digest()).rstrip(b"=").decode()
        assert digest == "sha256=" + want and int(size) == len(blob), path
    assert rows[-1] == [f"{dist_info}/RECORD", "", ""]
    assert {i.date_time for i in whl.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_pip_installs_the_wheel(built_zip, tmp_path):
    with zipfile.ZipFile(built_zip) as zf:
        whl = tmp_path / WHEEL.split("/")[-1]
        whl.write_bytes(zf.read(WHEEL))
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                        "--disable-pip-version-check", "--target", str(tmp_path / "t"), str(whl)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "t" / "idol_core" / "assets" / "models" / "tiny.safetensors").is_file()


def test_wheel_only_build(tmp_path):
    out = build_addon.build_wheel(tmp_path)
    assert out.name == WHEEL.split("/")[-1]
    with zipfile.ZipFile(out) as whl:
        assert "idol_core/__init__.py" in whl.namelist()


def test_build_refuses_a_manifest_without_the_wheel(monkeypatch, tmp_path):
    real = build_addon.manifest
    monkeypatch.setattr(build_addon, "manifest", lambda path=build_addon.MANIFEST: {
        **real(path), "wheels": ["./wheels/idol_core-0.0.1-py3-none-any.whl"]})
    with pytest.raises(build_addon.BuildError, match="wheels"):
        build_addon.build(tmp_path)


def test_build_refuses_a_missing_lock(monkeypatch, tmp_path):
    monkeypatch.setattr(build_addon, "REQUIREMENTS", (*build_addon.REQUIREMENTS, tmp_path / "requirements-blender-py399.txt"))
    with pytest.raises(build_addon.BuildError, match="py399.*--update-requirements"):
        build_addon.build(tmp_path)


def test_wheel_metadata_takes_both_blender_pythons():
    meta = build_addon.wheel_metadata(idol_core.__version__)
    from packaging.specifiers import SpecifierSet
    req_python = SpecifierSet(next(ln.split(": ", 1)[1] for ln in meta.splitlines()
                                   if ln.startswith("Requires-Python")))
    assert "3.11.9" in req_python and "3.13.5" in req_python
    assert "Requires-Dist: opencv-python-headless>=4.11,<5" in meta
    assert "mediapipe" not in meta


def test_build_is_deterministic(built_zip, tmp_path):
    again = build_addon.build(tmp_path)
    assert again.read_bytes() == built_zip.read_bytes()


def test_build_refuses_a_version_mismatch(monkeypatch, tmp_path):
    monkeypatch.setattr(build_addon, "core_version", lambda core=None: "9.9.9")
    with pytest.raises(build_addon.BuildError, match="9.9.9"):
        build_addon.build(tmp_path)


def test_cli_builds_into_output_dir(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "build_addon.py"), "--output-dir", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / f"idol_blender-{idol_core.__version__}.zip").is_file()


def test_zip_passes_blenders_validation(built_zip):
    r = subprocess.run([sys.executable, blender_ext_cli(), "validate", str(built_zip)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


INSTALL_SCRIPT = r'''
import json, sys
import bpy
import addon_utils

zip_path, pkg = sys.argv[-2], sys.argv[-1]
out = {}
out["install"] = sorted(bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True))
out["enabled"] = pkg in bpy.context.preferences.addons
out["registered"] = [hasattr(bpy.types, n) for n in ("IDOL_PT_main", "IDOL_OT_install_dependencies")]
out["registered"].append(bpy.types.Scene.bl_rna.properties["idol"].fixed_type.identifier)
out["scene_idol"] = bpy.context.scene.idol.avatar_name
prefs = bpy.context.preferences.addons[pkg].preferences
out["prefs"] = [type(prefs).bl_idname, prefs.num_gaussians, prefs.device]
out["heavy_imported"] = [m for m in ("torch", "cv2", "scipy") if m in sys.modules]
deps = sys.modules[pkg + ".deps"]
site = deps.private_site_dir()
out["private_site"] = [str(site), site.is_dir(), str(site) in sys.path,
                       bpy.utils.extension_path_user(pkg, path="site-packages")]
out["deps_ok"] = deps.report().ok
import idol_core
import idol_core.io  # a few sub-modules, as the operators import them
out["idol_core"] = [idol_core.__version__, idol_core.__file__]
out["addon_dir"] = sys.modules[pkg].__file__
out["own_paths"] = list(sys.modules[pkg + ".paths"].added())
out["wheel_site"] = [p for p in sys.path if ".local" in p]
addon_utils._extensions_warnings_get._is_first = True  # recompute, now idol_core is imported
out["warnings"] = {k: v for k, v in addon_utils._extensions_warnings_get().items()}
addon_utils.disable(pkg, default_set=True)
out["after_disable"] = [hasattr(bpy.types.Scene, "idol"), hasattr(bpy.types, "IDOL_PT_main"),
                        "idol_core" in sys.modules]
addon_utils.enable(pkg, default_set=True)
out["reenabled"] = hasattr(bpy.types.Scene, "idol")
import idol_core
out["reimported"] = idol_core.__file__
out["uninstall"] = sorted(bpy.ops.extensions.package_uninstall(
    repo_directory=bpy.utils.user_resource("EXTENSIONS", path="user_default"), pkg_id="idol_blender"))
out["after_uninstall"] = [hasattr(bpy.types.Scene, "idol"), pkg in bpy.context.preferences.addons]
print("RESULT " + json.dumps(out))
'''


def test_zip_installs_and_enables_in_headless_blender(built_zip, tmp_path):
    user = tmp_path / "blender-user"
    work = tmp_path / "cwd"  # not the repo: the extension must bring its own idol_core
    work.mkdir()
    script = work / "install_zip.py"
    script.write_text(INSTALL_SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(built_zip), PKG], cwd=work,
                       env=blender_env(user), capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stdout[-3000:] + r.stderr[-3000:]
    out = json.loads(lines[-1][len("RESULT "):])

    ext_dir = user / "extensions" / "user_default" / "idol_blender"
    assert out["install"] == ["FINISHED"] and out["enabled"]
    assert out["registered"] == [True, True, "IDOL_SceneSettings"]
    assert out["scene_idol"] == "avatar"
    assert out["prefs"] == [PKG, 50_000, "cpu"]
    assert out["heavy_imported"] == []
    assert out["addon_dir"] == str(ext_dir / "__init__.py")
    # idol_core comes from the zip's wheel, installed by Blender into its extensions
    # site-packages (outside the extension's folder), not from the checkout
    wheel_site = user / "extensions" / ".local" / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" \
        / "site-packages"
    assert out["idol_core"] == [idol_core.__version__, str(wheel_site / "idol_core" / "__init__.py")]
    assert out["wheel_site"] == [str(wheel_site)]
    # the add-on put only its private site-packages on sys.path (outside its folder)
    assert out["own_paths"] == [out["private_site"][0]]
    assert not out["own_paths"][0].startswith(str(ext_dir))
    # Preferences > Add-ons: no "Policy violation with top level module / sys.path" items
    assert out["warnings"] == {}
    assert out["reimported"] == str(wheel_site / "idol_core" / "__init__.py")
    site, is_dir, on_path, ext_user = out["private_site"]
    assert site == ext_user == str(user / "extensions" / ".user" / "user_default" / "idol_blender"
                                   / "site-packages")
    assert is_dir and on_path
    assert out["deps_ok"]  # this venv has them all
    assert out["after_disable"] == [False, False, False]  # the wheel's idol_core forgotten too
    assert out["reenabled"]
    assert out["uninstall"] == ["FINISHED"] and out["after_uninstall"] == [False, False]
    assert not ext_dir.exists()
    assert not (wheel_site / "idol_core").exists()  # Blender removed the wheel with the extension
