"""The headless runner: `python -m idol_blender.runner info` and the Blender-style
`... --python idol_blender/runner.py -- info` form (simulated with this venv's Python:
no Blender binary here, only the bpy module)."""
import json
import subprocess
import sys

import bpy
import pytest

import idol_core
from conftest import ROOT, blender_env
from idol_blender import runner


def _run(args, tmp_path, **kw):
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=blender_env(tmp_path),
                          capture_output=True, text=True, timeout=120, **kw)


@pytest.mark.parametrize("argv, expected", [
    (["blender", "--background", "--factory-startup", "--python", "runner.py", "--", "info", "--json"],
     ["info", "--json"]),
    (["runner.py", "info"], ["info"]),
    (["runner.py", "--", "info"], ["info"]),
])
def test_runner_argv(argv, expected):
    assert runner.runner_argv(argv) == expected


def test_info_in_process(capsys):
    assert runner.main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["blender"]["version"] == bpy.app.version_string
    assert info["idol_core"]["version"] == idol_core.__version__
    assert info["idol_blender"]["version"] == idol_core.__version__
    assert info["dependencies"]["torch"]["found"] is True


def test_info_as_module(tmp_path):
    # a private folder the installed extension would have filled
    site = tmp_path / "extensions" / ".user" / "user_default" / "idol_blender" / "site-packages"
    site.mkdir(parents=True)
    r = _run(["-m", "idol_blender.runner", "info", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["blender"]["available"] and info["dependencies"]["torch"]["found"]
    assert info["private_site_packages"] == [str(site)]


def test_info_as_blender_python_script(tmp_path):
    """What `blender --background --python idol_blender/runner.py -- info` executes."""
    r = _run([str(ROOT / "idol_blender" / "runner.py"), "--", "info"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"idol_core:    {idol_core.__version__}" in r.stdout
    assert f"Blender:      {bpy.app.version_string}" in r.stdout
    assert "torch" in r.stdout and "MISSING" not in r.stdout


def test_bad_arguments_exit_2(tmp_path):
    r = _run(["-m", "idol_blender.runner", "no-such-command"], tmp_path)
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_errors_exit_1_with_one_line(monkeypatch, capsys):
    def boom():
        raise RuntimeError("disk on fire\nmore detail")
    monkeypatch.setattr(runner, "gather_info", boom)
    monkeypatch.delenv("IDOL_DEBUG", raising=False)
    assert runner.main(["info"]) == 1
    err = capsys.readouterr().err
    assert err == "idol_blender.runner info: error: RuntimeError: disk on fire\n"


def test_importing_the_runner_does_nothing(tmp_path):
    r = _run(["-c", "import sys; import idol_blender.runner; "
                    "assert 'bpy' not in sys.modules and 'idol_core' not in sys.modules"], tmp_path)
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", r.stderr
