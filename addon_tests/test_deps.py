"""Dependency detection, the private site folder, the pip command and the background job.
pip itself is never run here: the job is tested with a small stand-in script."""
import subprocess
import sys
import time
from pathlib import Path

import bpy
import pytest

import build_addon
from conftest import ROOT, blender_env
from idol_blender import deps
from idol_blender.errors import IDOLError


def test_every_required_module_is_found_in_this_venv():
    report = deps.detect()
    assert report.ok, report.missing
    torch = next(m for m in report.modules if m.module == "torch")
    assert torch.version and torch.version.startswith("2.13.0")
    assert {m.module for m in report.modules} == {
        "torch", "numpy", "safetensors", "scipy", "OpenImageIO", "mediapipe", "trimesh", "tqdm"}


def test_missing_modules_are_reported_not_raised():
    report = deps.detect((("numpy", "numpy"), ("idol_no_such_module", "idol-nope"),
                          ("idol_no_such.sub", "x")))
    assert report.missing == ("idol_no_such_module", "idol_no_such.sub")
    assert report.as_dict()["idol_no_such_module"]["found"] is False


def test_a_mediapipe_without_the_legacy_solutions_is_not_usable(tmp_path, monkeypatch):
    """Newer mediapipe releases import but lack mediapipe.solutions (seen in Blender 4.3 with
    0.10.35): reported as not found, with its location and version, not passed as OK."""
    fake = tmp_path / "site" / "mediapipe"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    monkeypatch.delitem(sys.modules, "mediapipe", raising=False)
    import importlib
    importlib.invalidate_caches()
    report = deps.detect((("mediapipe", "mediapipe"),))
    assert report.missing == ("mediapipe",)
    assert report.modules[0].location == str(fake / "__init__.py")


def test_detection_does_not_import_anything(tmp_path):
    code = ("import sys; from idol_blender import deps; r = deps.detect(); "
            "assert r.ok, r.missing; "
            "bad = [m for m in ('torch','mediapipe','scipy','OpenImageIO','trimesh','safetensors') "
            "if m in sys.modules]; assert not bad, bad; print('OK')")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=blender_env(tmp_path),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr[-2000:]


def test_requirements_file_is_the_generated_runtime_closure():
    text = deps.REQUIREMENTS_FILE.read_text(encoding="utf-8")
    assert text == build_addon.blender_requirements(), \
        "stale: run `python build_addon.py --update-requirements`"
    lines = deps.read_requirements()
    assert "torch==2.13.0" in lines
    names = {build_addon._canon(ln.split("==")[0]) for ln in lines}
    for dev_only in ("bpy", "pytest", "smplx", "plyfile", "av", "cython", "matplotlib-inline", "iniconfig"):
        assert dev_only not in names, dev_only
    for _, dist in deps.REQUIRED:
        assert build_addon._canon(dist) in names, dist
    assert all("==" in ln for ln in lines), "every line pinned"


def test_pip_command_construction(tmp_path):
    cmd = deps.pip_command(tmp_path / "site", python="/blender/python")
    assert cmd[:4] == ["/blender/python", "-m", "pip", "install"]
    assert cmd[cmd.index("--target") + 1] == str(tmp_path / "site")
    assert cmd[cmd.index("-r") + 1] == str(deps.REQUIREMENTS_FILE)
    assert cmd[cmd.index("--extra-index-url") + 1] == "https://download.pytorch.org/whl/cpu"
    assert "--upgrade" in cmd and deps.needs_network(cmd)

    offline = deps.pip_command(tmp_path, use_pytorch_cpu_index=False,
                               extra_args=deps.split_args("--no-index --find-links '/my wheels'"))
    assert offline[0] == sys.executable
    assert "--extra-index-url" not in offline
    assert offline[-3:] == ["--no-index", "--find-links", "/my wheels"]
    assert not deps.needs_network(offline)

    with pytest.raises(IDOLError):
        deps.split_args("--find-links 'unclosed")


def test_private_site_dir_as_extension_and_as_plain_module(user_dir):
    ext = deps.private_site_dir("bl_ext.user_default.idol_blender")
    assert ext == Path(bpy.utils.extension_path_user("bl_ext.user_default.idol_blender",
                                                     path="site-packages"))
    assert ext.parts[-4:] == (".user", "user_default", "idol_blender", "site-packages")
    plain = deps.private_site_dir("idol_blender", create=True)
    assert plain == Path(bpy.utils.user_resource('SCRIPTS')) / "idol_blender_data" / "site-packages"
    assert plain.is_dir()
    for p in (ext, plain):  # the session's temporary user folder, never the real one
        assert Path(user_dir) in p.parents


def test_progress_parsing_is_monotonic_and_ends_at_one():
    prog = deps.PipProgress(expected=3)
    seen = []
    for line in ["Looking in indexes: x", "Collecting torch==2.13.0", "  Downloading torch.whl (200 MB)",
                 "Collecting numpy==1.26.4", "Collecting numpy==1.26.4", "Collecting scipy==1.15.3",
                 "Installing collected packages: numpy, scipy, torch",
                 "Successfully installed numpy-1.26.4 scipy-1.15.3 torch-2.13.0"]:
        prog.feed(line)
        seen.append(prog.fraction)
    assert seen == sorted(seen) and seen[-1] == 1.0 and 0 < seen[1] < seen[3]
    assert prog.text.startswith("Successfully installed")


FAKE_PIP = """
import sys, time
for name in ("torch==2.13.0", "numpy==1.26.4"):
    print("Collecting", name, flush=True)
    time.sleep(0.05)
if sys.argv[1] == "fail":
    print("ERROR: No matching distribution found for torch==2.13.0", flush=True)
    sys.exit(1)
if sys.argv[1] == "hang":
    time.sleep(60)
print("Installing collected packages: numpy, torch", flush=True)
print("Successfully installed numpy-1.26.4 torch-2.13.0", flush=True)
"""


def _fake_job(mode: str) -> deps.PipJob:
    job = deps.PipJob([sys.executable, "-c", FAKE_PIP, mode], expected=2)
    job.start()
    return job


def test_job_success_reports_progress():
    status = _fake_job("ok").wait(timeout=30)
    assert (status.running, status.returncode, status.cancelled) == (False, 0, False)
    assert status.fraction == 1.0 and status.text.startswith("Successfully installed")
    assert status.tail[0] == "Collecting torch==2.13.0"


def test_job_failure_keeps_the_error_line():
    status = _fake_job("fail").wait(timeout=30)
    assert status.returncode == 1
    assert status.tail[-1].startswith("ERROR: No matching distribution")


def test_job_can_be_cancelled_quickly():
    job = _fake_job("hang")
    deadline = time.monotonic() + 10
    while "Collecting numpy" not in job.poll().text and time.monotonic() < deadline:
        time.sleep(0.02)
    assert job.poll().running
    t0 = time.monotonic()
    job.cancel()
    status = job.poll()
    assert not status.running and status.cancelled and time.monotonic() - t0 < 6
