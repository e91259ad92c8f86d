"""Dependency detection, the pinned sets (one lock per Blender Python, markers per platform),
the pip command (never numpy), the private site folder and the background job. pip is run
here only offline, on small wheels the tests write; the job is tested with a stand-in script."""
import json
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path

import bpy
import pytest
from packaging.requirements import Requirement

import build_addon
from conftest import ROOT, blender_env
from idol_blender import deps
from idol_blender.errors import AddonError

RUNTIME = {"torch", "safetensors", "scipy", "openimageio", "opencv-python-headless", "tqdm", "av"}  # + numpy


def _pinned_env() -> bool:
    """This is the pinned 3.11 test environment (`make test`'s .venv: requirements.lock's
    versions), not e.g. the Python 3.13 line's Debian packages."""
    import importlib.metadata as md
    pins = build_addon.parse_lock((ROOT / "requirements.lock").read_text())
    try:
        return all(md.version(n).split("+")[0] == pins[n].split("==")[1] for n in ("torch", "scipy", "numpy"))
    except md.PackageNotFoundError:
        return False


PINNED_ENV = _pinned_env()
needs_pinned_env = pytest.mark.skipif(not PINNED_ENV, reason="compares with requirements.lock's installed versions")


def test_every_required_module_is_found_here():
    report = deps.detect()
    assert report.ok, report.missing
    assert report.missing_line() == ""
    assert {m.module for m in report.modules} == {
        "torch", "numpy", "safetensors", "scipy", "OpenImageIO", "cv2", "tqdm", "av"}
    assert {build_addon._canon(m.distribution) for m in report.modules} == RUNTIME | {"numpy"}
    if PINNED_ENV:
        torch = next(m for m in report.modules if m.module == "torch")
        assert torch.version and torch.version.startswith("2.13.0")
        # cv2 here is mediapipe's opencv-contrib-python (requirements.lock): found, version shown
        cv2 = next(m for m in report.modules if m.module == "cv2")
        assert cv2.distribution == "opencv-python-headless" and cv2.version == "4.11.0.86"


def test_missing_modules_are_named_in_one_line():
    report = deps.detect((("numpy", "numpy"), ("idol_no_such_module", "idol-nope"),
                          ("idol_no_such.sub", "x"), ("idol_nope_cv", "opencv-python-headless")))
    assert report.missing == ("idol_no_such_module", "idol_no_such.sub", "idol_nope_cv")
    assert report.as_dict()["idol_no_such_module"]["found"] is False
    line = report.missing_line()
    assert line == ("Missing Python modules: idol_no_such_module (idol-nope), idol_no_such.sub (x), "
                    "idol_nope_cv (opencv-python-headless)")
    assert "numpy" not in line and "\n" not in line


def test_require_raises_the_missing_line(monkeypatch):
    fake = deps.detect((("torch", "torch"), ("idol_nope_cv", "opencv-python-headless")))
    monkeypatch.setattr(deps, "report", lambda refresh=False: fake)
    with pytest.raises(AddonError) as info:
        deps.require()
    msg = str(info.value)
    assert msg.startswith("Missing Python modules: idol_nope_cv (opencv-python-headless) (Edit > Preferences")
    assert "\n" not in msg and "torch" not in msg


def test_reconstruct_operator_names_what_is_missing_in_one_line(addon, monkeypatch):
    bpy.context.scene.idol.image = bpy.data.images.new("photo", 8, 8)
    fake = deps.detect((("torch", "torch"), ("idol_nope_cv", "opencv-python-headless")))
    monkeypatch.setattr(deps, "report", lambda refresh=False: fake)
    with pytest.raises(RuntimeError) as info:
        bpy.ops.idol.reconstruct()
    msg = str(info.value).strip()
    assert msg.startswith("Error: Missing Python modules: idol_nope_cv (opencv-python-headless)")
    assert "\n" not in msg and "Traceback" not in msg


def test_detection_does_not_import_anything(tmp_path):
    code = ("import sys; from idol_blender import deps; r = deps.detect(); "
            "assert r.ok, r.missing; deps.lock_choice(); "
            "bad = [m for m in ('torch','cv2','scipy','OpenImageIO','safetensors','tqdm') "
            "if m in sys.modules]; assert not bad, bad; print('OK')")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=blender_env(tmp_path),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr[-2000:]


# --------------------------------------------------------------------------- choosing the set

def _names(choice) -> dict[str, str]:
    return {ln.name: ln.requirement for ln in choice.lines}


def test_python_311_on_linux_gets_the_311_set_with_the_cpu_torch():
    c = deps.lock_choice((3, 11), "linux", "x86_64")
    assert c.ok and c.problem == "" and c.platform.key == "linux-x86_64"
    assert c.lock.path == ROOT / "idol_blender" / "requirements-blender-py311.txt"
    names = _names(c)
    assert names["torch"] == "torch==2.13.0+cpu" and deps.needs_cpu_index(c.lines)
    assert "colorama" not in names and "numpy" not in names
    assert RUNTIME <= set(names)


def test_python_313_on_windows_gets_the_313_set():
    c = deps.lock_choice((3, 13), "win32", "AMD64")
    assert c.ok and c.platform.key == "windows-x64"
    assert c.lock.path.name == "requirements-blender-py313.txt" and c.lock.python == (3, 13)
    names = _names(c)
    assert names["torch"] == "torch==2.13.0" and not deps.needs_cpu_index(c.lines)
    assert "colorama" in names  # tqdm needs it on Windows only
    assert "numpy" not in names and RUNTIME <= set(names)


def test_python_313_on_apple_silicon_needs_macos_14():
    c = deps.lock_choice((3, 13), "darwin", "arm64", mac_version="14.5")
    assert c.ok and c.platform.key == "macos-arm64" and c.lock.macos_min == (14, 0)
    assert _names(c)["torch"] == "torch==2.13.0" and "colorama" not in _names(c)
    old = deps.lock_choice((3, 13), "darwin", "arm64", mac_version="13.6.1")
    assert not old.ok and old.lines == ()
    assert old.problem.startswith("macOS 13.6.1 is too old: the pinned wheels (torch) need macOS 14.0")
    assert old.short == "Needs macOS 14.0+ (this is 13.6.1)"


@pytest.mark.parametrize("python, plat, machine, start, short", [
    ((3, 12), "linux", "x86_64", "No pinned dependency set for Python 3.12 (sets: 3.11 for Blender 4.2-5.0, "
                                 "3.13 for Blender 5.1+); point", "No dependency set for Python 3.12"),
    ((3, 10), "win32", "AMD64", "No pinned dependency set for Python 3.10", "No dependency set for Python 3.10"),
    ((3, 11), "darwin", "x86_64", "Intel Macs: torch 2.13 has no Intel-mac wheel", "No dependency set for Intel Macs"),
    ((3, 13), "darwin", "x86_64", "Intel Macs:", "No dependency set for Intel Macs"),
    ((3, 13), "win32", "ARM64", "Windows on ARM:", "No dependency set for this platform"),
    ((3, 11), "linux", "aarch64", "Linux ARM64:", "No dependency set for this platform"),
    ((3, 11), "freebsd14", "amd64", "freebsd14 amd64: no pinned set", "No dependency set for this platform"),
])
def test_no_set_is_one_line_saying_why(python, plat, machine, start, short):
    c = deps.lock_choice(python, plat, machine)
    assert not c.ok and c.lines == ()
    assert c.problem.startswith(start), c.problem
    assert c.problem.endswith("; point 'External Python site-packages' at a folder with the packages instead")
    assert "\n" not in c.problem and len(c.problem) < 200
    assert c.short == short and len(c.short) <= 36


def test_a_platform_is_chosen_exactly_where_pip_evaluates_its_marker_true():
    for plat in deps.PLATFORMS:
        env = dict(plat.marker_env)
        assert plat.machines == (env["platform_machine"],) and plat.sys_platform == env["sys_platform"]
        assert Requirement(f"x ; {plat.marker}").marker.evaluate(env)
        assert deps.current_platform(plat.sys_platform, plat.machines[0]) is plat
    assert deps.current_platform("linux", "AMD64") is None and deps.current_platform("win32", "x86_64") is None


def test_an_unreadable_lock_says_reinstall(tmp_path):
    c = deps.lock_choice((3, 11), "linux", "x86_64", locks={(3, 11): tmp_path / "nope.txt"})
    assert not c.ok and "reinstall" in c.problem and c.short == "Add-on incomplete: reinstall it"
    bad = tmp_path / "bad.txt"
    bad.write_text("torch==2.13.0\n")  # no header
    assert "no '# python:'" in deps.lock_choice((3, 11), "linux", "x86_64", locks={(3, 11): bad}).problem


def test_a_lock_not_resolved_for_this_platform_says_so(tmp_path):
    lock = tmp_path / "l.txt"
    lock.write_text("# python: 3.11\n# platforms: windows-x64\ntorch==2.13.0\n")
    c = deps.lock_choice((3, 11), "linux", "x86_64", locks={(3, 11): lock})
    assert not c.ok and c.problem.startswith("The Python 3.11 set was not resolved for Linux x86_64")


def test_the_current_interpreter_gets_its_lock():
    c = deps.lock_choice()
    assert c.ok and c.lock.python == tuple(sys.version_info[:2])
    assert deps.REQUIREMENTS_FILE == c.lock.path


# --------------------------------------------------------------------------- the lock files

def _env(key: str, python: tuple[int, int]) -> dict[str, str]:
    return build_addon.marker_env(next(p for p in deps.PLATFORMS if p.key == key), python)


@pytest.mark.parametrize("python", sorted(deps.LOCK_FILES))
def test_locks_parse_and_pin_every_runtime_dependency_on_every_platform(python):
    path = deps.LOCK_FILES[python]
    assert path in build_addon.REQUIREMENTS and path == build_addon.lock_path(python)
    lock = deps.read_lock(path)
    assert lock.python == python
    assert lock.platforms == ("linux-x86_64", "windows-x64", "macos-arm64")
    assert lock.macos_min == (14, 0)
    assert len({str(ln) for ln in lock.lines}) == len(lock.lines)
    for ln in lock.lines:
        req = Requirement(str(ln))        # a valid PEP 508 line pip accepts
        assert len(req.specifier) == 1 and next(iter(req.specifier)).operator == "==", ln
        assert ln.name not in deps.BLENDER_PROVIDES, f"{path.name} must not install {ln.name}"
        for plat in deps.PLATFORMS:       # the add-on's reading of a marker = pip's
            truth = req.marker is None or req.marker.evaluate(_env(plat.key, python))
            assert ln.applies_to(plat) == truth, (ln, plat.key)
    for plat in deps.PLATFORMS:
        names = [ln.name for ln in lock.for_platform(plat)]
        assert len(names) == len(set(names)), f"two pins of one package on {plat.key}"
        assert RUNTIME <= set(names), (plat.key, RUNTIME - set(names))
        assert "numpy" not in names
    # torch: the CPU build everywhere; on Linux the +cpu wheel of the PyTorch CPU index
    torch = {plat.key: next(ln.requirement for ln in lock.for_platform(plat) if ln.name == "torch")
             for plat in deps.PLATFORMS}
    assert torch == {"linux-x86_64": "torch==2.13.0+cpu", "windows-x64": "torch==2.13.0",
                     "macos-arm64": "torch==2.13.0"}


@pytest.mark.parametrize("python", sorted(deps.LOCK_FILES))
def test_locks_are_not_stale(python):
    """Each lock records a digest of what it was resolved from; a change to pyproject's
    dependencies, to requirements.lock's pins of its packages or to the platforms means
    `python build_addon.py --update-requirements` (network) must run again."""
    path = deps.LOCK_FILES[python]
    recorded = [ln.split(":", 1)[1].strip() for ln in path.read_text().splitlines() if ln.startswith("# inputs:")]
    names = {ln.name for ln in deps.read_lock(path).lines if ln.name != "torch"}
    assert recorded == [build_addon.lock_inputs_digest(python, names)], \
        f"{path.name} is stale: run `python build_addon.py --update-requirements`"


def _pyproject_roots() -> list[str]:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return [Requirement(d).name for d in tomllib.load(f)["project"]["dependencies"]]


@needs_pinned_env
@pytest.mark.parametrize("python", sorted(deps.LOCK_FILES))
@pytest.mark.parametrize("key", [p.key for p in deps.PLATFORMS])
def test_lock_is_the_closure_of_the_runtime_dependencies(python, key):
    """Walk the installed packages' metadata (the tested 3.11 env: the same versions the locks
    pin) with the target platform's markers: the lock has exactly that closure, less numpy.
    cv2's distribution differs here (mediapipe's opencv-contrib-python): its only requirement is
    numpy, checked on the lock's own pin below."""
    plat = next(p for p in deps.PLATFORMS if p.key == key)
    lock = deps.read_lock(deps.LOCK_FILES[python])
    pinned = {ln.name: ln.version for ln in lock.for_platform(plat)}
    import importlib.metadata as md
    roots = [r for r in _pyproject_roots() if build_addon._canon(r) != "opencv-python-headless"]
    elsewhere: set[str] = set()
    closure = build_addon.runtime_closure(roots, _env(key, python), not_installed=elsewhere)
    assert set(pinned) == (closure - {"numpy"}) | {"opencv-python-headless"}
    # only Windows needs a package this Linux env lacks (tqdm's colorama, no requirements itself)
    assert elsewhere == ({"colorama"} if key == "windows-x64" else set())
    for n, v in pinned.items():
        if n in elsewhere:
            continue
        have = md.version("opencv-contrib-python" if n == "opencv-python-headless" else n)
        assert v.split("+")[0] == have.split("+")[0], f"{n}: lock {v}, tested env {have}"
    cv2 = next(ln for ln in lock.lines if ln.name == "opencv-python-headless")
    assert cv2.version == "4.11.0.86"  # requires numpy only (>=1.21.2 .. >=1.26 by Python; no cap)


def test_311_lock_pins_what_the_tested_environment_runs():
    pins = build_addon.parse_lock((ROOT / "requirements.lock").read_text())
    lock = deps.read_lock(deps.LOCK_FILES[(3, 11)])
    for ln in lock.lines:
        if ln.name in pins:
            assert pins[ln.name].split("==")[1] == ln.version.split("+")[0], ln
    cv2 = next(ln for ln in lock.lines if ln.name == "opencv-python-headless")
    assert cv2.version == pins["opencv-contrib-python"].split("==")[1]  # the same OpenCV release


def test_requirements_lock_keeps_one_cv2_distribution_and_mediapipe():
    pins = build_addon.parse_lock((ROOT / "requirements.lock").read_text())
    assert pins["mediapipe"] == "mediapipe==0.10.21" and "opencv-contrib-python" in pins
    assert "opencv-python-headless" not in pins and "opencv-python" not in pins


def test_pyproject_admits_both_blender_lines():
    with open(ROOT / "pyproject.toml", "rb") as f:
        project = tomllib.load(f)["project"]
    from packaging.specifiers import SpecifierSet
    assert SpecifierSet(project["requires-python"]) == SpecifierSet(">=3.11,<3.14")
    reqs = {build_addon._canon(Requirement(d).name): Requirement(d) for d in project["dependencies"]}
    assert set(reqs) == RUNTIME | {"numpy"}, "no mediapipe, jax, protobuf, matplotlib, trimesh at run time"
    assert reqs["numpy"].specifier.contains("1.26.4") and reqs["numpy"].specifier.contains("2.2.6")
    assert not reqs["numpy"].specifier.contains("3.0.0")
    assert str(reqs["torch"].specifier) == "==2.13.0"
    for py in sorted(deps.LOCK_FILES):    # every lock pin inside pyproject's ranges
        for ln in deps.read_lock(deps.LOCK_FILES[py]).lines:
            if ln.name in reqs:
                assert reqs[ln.name].specifier.contains(ln.version.split("+")[0]), ln
    dev = [Requirement(d) for d in project["optional-dependencies"]["dev"]]
    mp = next(r for r in dev if r.name == "mediapipe")
    assert str(mp.specifier) == "==0.10.21"
    assert mp.marker.evaluate({"python_version": "3.11"}) and not mp.marker.evaluate({"python_version": "3.13"})


def test_merge_writes_one_line_per_version_with_platform_markers():
    per = {"linux-x86_64": {"a": ("A", "1"), "b": ("b", "2")},
           "windows-x64": {"a": ("A", "1"), "b": ("b", "3"), "c": ("c", "9")},
           "macos-arm64": {"a": ("A", "1"), "b": ("b", "2")}}
    torch = {"linux-x86_64": "torch==2+cpu", "windows-x64": "torch==2", "macos-arm64": "torch==2"}
    lines = build_addon.merge_platform_pins(per, torch, deps.PLATFORMS)
    lin, win, mac = (p.marker for p in deps.PLATFORMS)
    assert lines == ["A==1", f"b==2 ; ({lin}) or ({mac})", f"b==3 ; {win}", f"c==9 ; {win}",
                     f"torch==2 ; ({win}) or ({mac})", f"torch==2+cpu ; {lin}"]
    for line in lines:
        Requirement(line)


# --------------------------------------------------------------------------- pip never installs numpy

def _wheel(folder: Path, name: str, version: str, requires: tuple[str, ...] = ()) -> Path:
    """A minimal pure-Python wheel (enough for pip to resolve and install it)."""
    mod = name.replace("-", "_")
    dist = f"{mod}-{version}.dist-info"
    files = {
        f"{mod}/__init__.py": f"VERSION = {version!r}\n",
        f"{dist}/METADATA": "Metadata-Version: 2.1\n" f"Name: {name}\nVersion: {version}\n"
                            + "".join(f"Requires-Dist: {r}\n" for r in requires),
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: idol-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
    }
    files[f"{dist}/RECORD"] = "".join(f"{n},,\n" for n in files) + f"{dist}/RECORD,,\n"
    path = folder / f"{mod}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as zf:
        for n, text in files.items():
            zf.writestr(n, text)
    return path


@pytest.fixture
def wheel_folder(tmp_path):
    wheels = tmp_path / "wheels"
    wheels.mkdir()
    _wheel(wheels, "numpy", "99.0")                       # stands in for any numpy
    _wheel(wheels, "idolfake-dep", "1.0", ("numpy>=1",))
    _wheel(wheels, "idolfake-lib", "1.0", ("idolfake-dep", "numpy>=1"))
    (tmp_path / "lock.txt").write_text("# python: 3.11\n# platforms: linux-x86_64\n"
                                       "idolfake-lib==1.0\nidolfake-dep==1.0\n")
    return wheels


def _installed(target: Path) -> set[str]:
    return {p.name.split("-")[0] for p in target.glob("*.dist-info")}


def test_the_install_command_never_lets_numpy_in(tmp_path, wheel_folder):
    """The add-on's own command, run for real (offline, --find-links): exactly the lock's lines,
    no numpy although both packages ask for it. The control without --no-deps installs numpy:
    that is what --target (which ignores Blender's numpy) would do."""
    target = tmp_path / "site"
    (cmd,) = deps.pip_commands(target, requirements=tmp_path / "lock.txt",
                               extra_args=["--no-index", "--find-links", str(wheel_folder)])
    assert "--no-deps" in cmd and "--only-binary=:all:" in cmd
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert _installed(target) == {"idolfake_lib", "idolfake_dep"}
    assert not (target / "numpy").exists()

    control = tmp_path / "control"
    cmd = [a if a != str(target) else str(control) for a in cmd if a != "--no-deps"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "numpy" in _installed(control)


def test_install_refuses_in_one_line_where_there_is_no_set(addon, monkeypatch):
    real = deps.lock_choice
    monkeypatch.setattr(deps, "lock_choice", lambda: real((3, 12), "linux", "x86_64"))
    with pytest.raises(RuntimeError) as info:
        bpy.ops.idol.install_dependencies()
    msg = str(info.value).strip()
    assert msg.startswith("Error: No pinned dependency set for Python 3.12") and "\n" not in msg


def test_the_linux_set_needs_the_cpu_index_or_a_wheel_source(addon, prefs, monkeypatch):
    real = deps.lock_choice
    monkeypatch.setattr(deps, "lock_choice", lambda: real((3, 11), "linux", "x86_64"))
    prefs.use_pytorch_cpu_index = False
    with pytest.raises(RuntimeError, match="pins the CPU build of torch"):
        bpy.ops.idol.install_dependencies()
    prefs.pip_extra_args = "--find-links /my/wheels"   # a wheel folder may hold torch+cpu
    with pytest.raises(RuntimeError, match="Online access is off"):  # past that check
        bpy.ops.idol.install_dependencies()


def test_pip_command_construction(tmp_path):
    lock = deps.LOCK_FILES[(3, 13)]
    (cmd,) = deps.pip_commands(tmp_path / "site", python="/blender/python", requirements=lock)
    assert cmd[:7] == ["/blender/python", "-I", "-m", "pip", "install", "--isolated", "--no-input"]
    assert cmd[cmd.index("--target") + 1] == str(tmp_path / "site")
    assert cmd[cmd.index("-r") + 1] == str(lock)
    assert cmd[cmd.index("--index-url") + 1] == deps.PYPI_INDEX and cmd.count("--index-url") == 1
    assert {"--upgrade", "--no-deps", "--only-binary=:all:"} <= set(cmd) and deps.needs_network([cmd])
    assert not [a for a in cmd if "numpy" in a or "pytorch" in a or "extra-index" in a]

    offline = deps.pip_commands(tmp_path, extra_args=deps.split_args("--no-index --find-links '/my wheels'"))
    assert len(offline) == 1 and offline[0][0] == sys.executable
    assert offline[0][offline[0].index("-r") + 1] == str(deps.REQUIREMENTS_FILE)
    assert offline[0][-3:] == ["--no-index", "--find-links", "/my wheels"]
    assert not deps.needs_network(offline)
    assert deps.names_an_index(offline[0]) and deps.names_an_index(["--index-url=https://m/simple"])
    assert not deps.names_an_index(["--proxy", "http://p:3128"])

    with pytest.raises(AddonError):
        deps.split_args("--find-links 'unclosed")


# --------------------------------------------------------------------------- supply chain (issue 19, item 8)

def _requirement_args(cmd: list[str], env: dict[str, str] | None = None) -> list[str]:
    """What a pip run installs on the platform of marker variables `env`: its positional
    requirements and the lines of its -r file whose markers hold there."""
    flags_with_value = {"--target", "--progress-bar", "--index-url", "-i", "--extra-index-url", "--find-links",
                        "-f", "-r", "--requirement", "--proxy", "--cert"}
    reqs, i = [], 5   # after `<python> -I -m pip install`
    while i < len(cmd):
        a = cmd[i]
        if a in ("-r", "--requirement"):
            for ln in deps.read_requirements(Path(cmd[i + 1])):
                ln = ln.split(" --hash=", 1)[0]
                req = Requirement(ln)
                if req.marker is None or req.marker.evaluate(env):
                    reqs.append(ln.split(";")[0].strip())
        if a in flags_with_value:
            i += 2
            continue
        if not a.startswith("-"):
            reqs.append(a)
        i += 1
    return reqs


@pytest.mark.parametrize("plat", [p.key for p in deps.PLATFORMS])
@pytest.mark.parametrize("python", sorted(deps.LOCK_FILES))
def test_the_cpu_index_serves_torch_alone(plat, python, addon, prefs, monkeypatch):
    """The install's pip runs for each set and platform: the PyTorch CPU index only ever in a run
    of its own, as THE index (--index-url) of torch alone; never --extra-index-url (pip would
    then take any package from whichever index offers the higher version: the torchtriton
    dependency confusion); every other pin from PyPI alone; together exactly the set's lines."""
    from idol_blender.operators.dependencies import command_text, install_settings
    p = next(x for x in deps.PLATFORMS if x.key == plat)
    real = deps.lock_choice
    monkeypatch.setattr(deps, "lock_choice", lambda: real(python, p.sys_platform, p.machines[0], "15.0"))
    monkeypatch.setattr(deps, "found_outside", lambda module, folders: None)  # install every line
    for cpu_on in (True, False):
        prefs.use_pytorch_cpu_index = cpu_on
        prefs.pip_extra_args = "" if cpu_on or plat != "linux-x86_64" else "--find-links /w"
        runs = [list(c) for c in install_settings(bpy.context).commands]
        text = command_text(runs)
        assert "extra-index" not in text and "--pre" not in text
        indexes = [r[r.index("--index-url") + 1] for r in runs]
        if cpu_on and plat == "linux-x86_64":
            assert indexes == [deps.PYTORCH_CPU_INDEX, deps.PYPI_INDEX]
            assert _requirement_args(runs[0]) == ["torch==2.13.0+cpu"]
        else:
            assert indexes == [deps.PYPI_INDEX] and deps.PYTORCH_CPU_INDEX not in text
        assert all(r.count("--index-url") == 1 for r in runs)
        env = _env(plat, python)
        pypi = _requirement_args(runs[-1], env)
        assert not any(r.startswith("torch==") and "+cpu" in r for r in pypi) or not cpu_on
        installed = sorted(x for r in runs for x in _requirement_args(r, env))
        assert installed == sorted(ln.requirement for ln in real(python, p.sys_platform, p.machines[0], "15.0").lines)
        for r in runs:
            assert r[1:3] == ["-I", "-m"] and {"--isolated", "--no-input", "--no-deps", "--only-binary=:all:"} <= set(r)
        # the PyPI run installs only the hashed wheels (scripts/lock_hashes.py): every line has hashes;
        # (with the CPU index off, Linux's +cpu torch comes from the user's wheel source: no hash for it)
        pypi_hashed = not (plat == "linux-x86_64" and not cpu_on)
        assert ("--require-hashes" in runs[-1]) == pypi_hashed
        assert len(runs) == 1 or "--require-hashes" not in runs[0]
        lines = deps.read_requirements(Path(runs[-1][runs[-1].index("-r") + 1]))
        assert all(" --hash=sha256:" in ln for ln in lines) == pypi_hashed, lines


def test_the_hash_files_cover_the_locks():
    """Every PyPI pin of every lock and platform has its wheels' sha256 (the PyPI run is then
    --require-hashes); each hash file was written for the lock as it is now (lock-sha256)."""
    import hashlib
    for py, lock_path in deps.LOCK_FILES.items():
        text = deps.HASH_FILES[py].read_text(encoding="utf-8")
        assert f"# lock-sha256: {hashlib.sha256(lock_path.read_bytes()).hexdigest()}" in text, \
            f"{deps.HASH_FILES[py].name} is stale: run python scripts/lock_hashes.py"
        hashes, lock = deps.read_hashes(deps.HASH_FILES[py]), deps.read_lock(lock_path)
        for key in lock.platforms:
            plat = next(p for p in deps.PLATFORMS if p.key == key)
            pypi = [ln for ln in lock.for_platform(plat) if "+cpu" not in ln.requirement]
            assert pypi and all(len(hashes.get(ln.requirement, ())) >= 1 for ln in pypi), (py, key)
            assert all(len(h) == 7 + 64 for ln in pypi for h in hashes[ln.requirement])


def test_require_hashes_installs_only_the_recorded_wheels(tmp_path, wheel_folder, monkeypatch):
    """The PyPI run for real (offline, the test's wheels): with the recorded sha256 it installs;
    a wheel swapped for another file of the same name is refused by pip."""
    import hashlib
    lock = tmp_path / "lock.txt"
    lock.write_text("# python: 3.11\n# platforms: linux-x86_64\nidolfake-lib==1.0\nidolfake-dep==1.0\n")
    digests = {w.name.split("-")[0].replace("_", "-") + "==1.0": hashlib.sha256(w.read_bytes()).hexdigest()
               for w in wheel_folder.glob("idolfake*.whl")}
    (tmp_path / "hashes.txt").write_text("# test\n" + "".join(f"{r} sha256:{h}\n" for r, h in digests.items()))
    monkeypatch.setitem(deps.HASH_FILES, (3, 11), tmp_path / "hashes.txt")
    choice = deps.lock_choice((3, 11), "linux", "x86_64", locks={(3, 11): lock})
    assert deps.all_hashed(choice, choice.lines)
    target = tmp_path / "private" / "site"
    req = deps.install_requirements(choice, target, choice.lines)
    assert req != lock and all(" --hash=sha256:" in ln for ln in deps.read_requirements(req))
    (run,) = deps.pip_commands(target, requirements=req, require_hashes=True,
                               extra_args=["--no-index", "--find-links", str(wheel_folder)])
    assert "--require-hashes" in run
    r = subprocess.run(run, capture_output=True, text=True, timeout=120, env=deps.pip_env())
    assert r.returncode == 0, r.stdout + r.stderr
    assert _installed(target) == {"idolfake_lib", "idolfake_dep"}
    # the same name, other content (a tampered or substituted wheel): refused
    evil = tmp_path / "evil"
    evil.mkdir()
    _wheel(evil, "idolfake-dep", "1.0", ("os-sys",))
    _wheel(evil, "idolfake-lib", "1.0")
    bad = [a if a != str(wheel_folder) else str(evil) for a in run]
    bad[bad.index("--target") + 1] = str(tmp_path / "other")
    r = subprocess.run(bad, capture_output=True, text=True, timeout=120, env=deps.pip_env())
    assert r.returncode != 0 and "HASHES" in (r.stdout + r.stderr).upper(), r.stdout + r.stderr
    assert not (tmp_path / "other").exists() or not _installed(tmp_path / "other")


HOSTILE_ENV = {"PIP_INDEX_URL": "http://evil.invalid/simple", "PIP_EXTRA_INDEX_URL": "http://evil.invalid/x",
               "PIP_CONFIG_FILE": "/evil/pip.conf", "PIP_FIND_LINKS": "/evil/wheels", "pip_trusted_host": "evil",
               "PYTHONPATH": "/evil/path", "PYTHONHOME": "/evil/home", "PYTHONUSERBASE": "/evil/user",
               "PYTHONSTARTUP": "/evil/startup.py", "REQUESTS_CA_BUNDLE": "/evil/ca.pem"}


def test_pip_runs_in_a_clean_environment(monkeypatch):
    """What the child process really gets: none of the variables that redirect pip or Python."""
    for k, v in HOSTILE_ENV.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("HTTPS_PROXY", "http://proxy.example:3128")   # kept: a proxy cannot change a TLS download
    script = "import json, os; print('ENV ' + json.dumps(dict(os.environ)))"
    job = deps.PipJob([[sys.executable, "-c", script]], expected=1)
    assert not set(HOSTILE_ENV) & set(job.env) and job.env["PYTHONNOUSERSITE"] == "1"
    job.start()
    status = job.wait(timeout=60)
    assert status.returncode == 0, status.tail
    seen = json.loads(next(ln for ln in status.tail if ln.startswith("ENV "))[4:])
    assert not [k for k in seen if k.upper().startswith("PIP_") or k in HOSTILE_ENV], seen
    assert seen["HTTPS_PROXY"] == "http://proxy.example:3128"


def test_a_hostile_environment_does_not_redirect_a_real_install(tmp_path, wheel_folder, monkeypatch):
    """The add-on's real pip run (offline) with a hostile environment: PIP_CONSTRAINT that
    contradicts the lock, PIP_CONFIG_FILE, and a PYTHONPATH whose sitecustomize would run code.
    Installed as locked, nothing of it ran. The control (the same argv without -I / --isolated,
    the raw environment) is redirected: pip fails on the constraint and the code runs."""
    evil = tmp_path / "evil"
    evil.mkdir()
    marker = tmp_path / "ran"
    (evil / "sitecustomize.py").write_text(f"open({str(marker)!r}, 'w').write('x')\n")
    (evil / "constraints.txt").write_text("idolfake-lib==9.9\n")
    (evil / "pip.conf").write_text("[global]\nno-deps = false\n")
    hostile = dict(__import__("os").environ, PYTHONPATH=str(evil), PIP_CONSTRAINT=str(evil / "constraints.txt"),
                   PIP_CONFIG_FILE=str(evil / "pip.conf"))
    target = tmp_path / "site"
    runs = deps.pip_commands(target, requirements=tmp_path / "lock.txt",
                             extra_args=["--no-index", "--find-links", str(wheel_folder)])
    job = deps.PipJob(runs, expected=2, env=deps.pip_env(hostile))
    job.start()
    status = job.wait(timeout=120)
    assert status.returncode == 0, status.tail
    assert _installed(target) == {"idolfake_lib", "idolfake_dep"} and not marker.exists()

    control = [[a for a in runs[0] if a not in ("-I", "--isolated")]]
    job = deps.PipJob(control, expected=2, env=hostile)
    job.start()
    status = job.wait(timeout=120)
    assert status.returncode != 0 and marker.exists(), status.tail


def test_a_job_of_several_runs_stops_at_the_first_failure(tmp_path):
    ok = [sys.executable, "-c", "print('Collecting a==1'); print('Successfully installed a-1')"]
    bad = [sys.executable, "-c", "import sys; print('ERROR: no b'); sys.exit(3)"]
    never = [sys.executable, "-c", f"open({str(tmp_path / 'ran')!r}, 'w')"]
    job = deps.PipJob([ok, bad, never], expected=2)
    job.start()
    status = job.wait(timeout=60)
    assert status.returncode == 3 and status.tail[-1] == "ERROR: no b" and status.fraction < 1.0
    assert not (tmp_path / "ran").exists()
    job = deps.PipJob([ok, ok], expected=1)
    job.start()
    assert job.wait(timeout=60).fraction == 1.0


def test_what_would_shadow_blenders_own_is_found_and_removed(tmp_path, monkeypatch):
    site = tmp_path / "site"
    for d in ("numpy", "numpy.libs", "numpy-1.26.4.dist-info", "numpyro", "torch", "numpy_financial-1.0.dist-info",
              "OpenImageIO", "OpenImageIO-3.0.21.0.dist-info"):
        (site / d).mkdir(parents=True)
    (site / "numpy" / "__init__.py").write_text("")
    (site / "OpenImageIO" / "__init__.py").write_text("")
    numpy_only = ["numpy", "numpy-1.26.4.dist-info", "numpy.libs"]
    # this Blender has no OpenImageIO of its own (4.2): the private folder's one stays
    monkeypatch.setattr(deps, "found_outside", lambda module, folders: None)
    assert [p.name for p in deps.shadowing(site)] == numpy_only
    # Blender 4.5+: its own OpenImageIO exists, the private copy would shadow it
    monkeypatch.setattr(deps, "found_outside", lambda module, folders: "/blender/site-packages/x/__init__.py")
    assert [p.name for p in deps.shadowing(site)] == ["OpenImageIO", "OpenImageIO-3.0.21.0.dist-info"] + numpy_only
    deps.remove_shadowing(site)
    assert sorted(p.name for p in site.iterdir()) == ["numpy_financial-1.0.dist-info", "numpyro", "torch"]
    assert deps.shadowing(tmp_path / "nope") == []


def test_found_outside_leaves_the_private_folder_out(tmp_path, monkeypatch):
    site = tmp_path / "site"
    (site / "idol_fake_oiio").mkdir(parents=True)
    (site / "idol_fake_oiio" / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(site))
    assert deps.found_outside("idol_fake_oiio", []) == str(site / "idol_fake_oiio" / "__init__.py")
    assert deps.found_outside("idol_fake_oiio", [site]) is None


def test_openimageio_is_left_to_blender_where_it_has_one(tmp_path, monkeypatch):
    choice = deps.lock_choice((3, 11), "linux", "x86_64")
    target = tmp_path / "private" / "site-packages"
    # here the test env has OpenImageIO outside the private folder, as Blender 4.5+ do
    assert deps.install_lines(choice, target)[1] == ("openimageio",)
    monkeypatch.setattr(deps, "found_outside", lambda module, folders: None)          # Blender 4.2
    lines, elsewhere = deps.install_lines(choice, target)
    assert lines == choice.lines and elsewhere == ()
    assert deps.install_requirements(choice, target, lines) == choice.lock.path
    monkeypatch.setattr(deps, "found_outside",                                         # Blender 4.5+
                        lambda module, folders: "/blender/OpenImageIO/__init__.py" if module == "OpenImageIO" else None)
    lines, elsewhere = deps.install_lines(choice, target)
    assert elsewhere == ("openimageio",) and len(lines) == len(choice.lines) - 1
    req = deps.install_requirements(choice, target, lines)
    assert req == tmp_path / "private" / "requirements-install-py311.txt"
    written = deps.read_requirements(req)
    assert written == [ln.requirement for ln in lines] and "torch==2.13.0+cpu" in written
    assert not [w for w in written if w.lower().startswith(("openimageio", "numpy"))]


# --------------------------------------------------------------------------- resolving for a platform

def test_resolution_uses_the_target_platforms_markers(tmp_path):
    """build_addon resolves with the TARGET's marker variables (pip alone evaluates markers for
    the machine it runs on, even with --platform): offline, on a package that needs another
    one on Windows only."""
    wheels = tmp_path / "w"
    wheels.mkdir()
    _wheel(wheels, "idolfake-win", "1.0")
    _wheel(wheels, "idolfake-app", "1.0", ('idolfake-win; platform_system == "Windows"',))
    offline = ["--no-index", "--find-links", str(wheels)]
    got = {}
    for plat in deps.PLATFORMS:
        items = build_addon.resolve_platform((3, 13), plat, ["idolfake-app"], [], tmp_path, offline)
        got[plat.key] = sorted(i["metadata"]["name"] for i in items)
    assert got == {"linux-x86_64": ["idolfake-app"], "windows-x64": ["idolfake-app", "idolfake-win"],
                   "macos-arm64": ["idolfake-app"]}
    # pip without the marker patch misses it (the reason for PIP_FOR_PLATFORM)
    report = tmp_path / "plain.json"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "-q",
                        "--report", str(report), "--only-binary=:all:", "--platform", "win_amd64",
                        "--python-version", "3.13", *offline, "idolfake-app"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert [i["metadata"]["name"] for i in json.loads(report.read_text())["install"]] == ["idolfake-app"]


TORCH_CPU_HTML = b"""<!DOCTYPE html><html><body><h1>Links for torch</h1>
<a href="/whl/cpu/torch-2.13.0%2Bcpu-cp313-cp313-manylinux_2_28_x86_64.whl#sha256=ab" data-requires-python="&gt;=3.10">torch-2.13.0+cpu-cp313-cp313-manylinux_2_28_x86_64.whl</a><br/>
<a href="/whl/cpu/torch-2.13.0%2Bcpu-cp313-cp313-win_amd64.whl#sha256=cd">torch-2.13.0+cpu-cp313-cp313-win_amd64.whl</a><br/>
</body></html>"""


def test_the_linux_torch_pin_is_looked_up_on_the_cpu_index(monkeypatch):
    """The PyTorch CPU index (PEP 503 HTML) could not be reached where the locks were made:
    its parsing and the three outcomes are checked here on a listing of its shape."""
    files = build_addon.parse_simple_index(TORCH_CPU_HTML, "https://example.invalid/whl/cpu/torch/")
    assert files[0] == {"filename": "torch-2.13.0+cpu-cp313-cp313-manylinux_2_28_x86_64.whl",
                        "url": "https://example.invalid/whl/cpu/torch-2.13.0%2Bcpu-cp313-cp313-manylinux_2_28_x86_64.whl#sha256=ab"}
    monkeypatch.setattr(build_addon, "index_files", lambda project, simple=None: files)
    line, wheel, note = build_addon.torch_wheel("2.13.0", (3, 13), "linux-x86_64")
    assert line == "torch==2.13.0+cpu" and wheel == files[0]["filename"] and "on https" in note
    with pytest.raises(build_addon.BuildError, match="cp311"):
        build_addon.torch_wheel("2.13.0", (3, 11), "linux-x86_64")

    def unreachable(project, simple=None):
        raise OSError("no route")
    monkeypatch.setattr(build_addon, "index_files", unreachable)
    line, wheel, note = build_addon.torch_wheel("2.13.0", (3, 13), "linux-x86_64")
    assert (line, wheel) == ("torch==2.13.0+cpu", None) and "not checked" in note


def test_pypi_torch_wheels_set_the_macos_floor(monkeypatch):
    listing = [{"filename": f"torch-2.13.0-cp313-cp313-{t}.whl", "url": "u"}
               for t in ("macosx_14_0_arm64", "win_amd64", "manylinux_2_28_x86_64")]
    monkeypatch.setattr(build_addon, "index_files", lambda project, simple=None: listing)
    line, wheel, _ = build_addon.torch_wheel("2.13.0", (3, 13), "macos-arm64")
    assert (line, wheel) == ("torch==2.13.0", "torch-2.13.0-cp313-cp313-macosx_14_0_arm64.whl")
    assert build_addon._mac_min([wheel, "scipy-1.15.3-cp313-cp313-macosx_12_0_arm64.whl"]) == (14, 0)
    assert build_addon.torch_wheel("2.13.0", (3, 13), "windows-x64")[1].endswith("win_amd64.whl")
    with pytest.raises(build_addon.BuildError, match="no torch 2.13.0 wheel"):
        build_addon.torch_wheel("2.13.0", (3, 12), "macos-arm64")


# --------------------------------------------------------------------------- private folder, job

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
                 "Collecting scipy==1.15.3", "Collecting scipy==1.15.3", "Collecting tqdm==4.70.1",
                 "Installing collected packages: scipy, torch, tqdm",
                 "Successfully installed scipy-1.15.3 torch-2.13.0 tqdm-4.70.1"]:
        prog.feed(line)
        seen.append(prog.fraction)
    assert seen == sorted(seen) and seen[-1] == 1.0 and 0 < seen[1] < seen[3]
    assert prog.text.startswith("Successfully installed")


FAKE_PIP = """
import sys, time
for name in ("torch==2.13.0", "scipy==1.15.3"):
    print("Collecting", name, flush=True)
    time.sleep(0.05)
if sys.argv[1] == "fail":
    print("ERROR: No matching distribution found for torch==2.13.0", flush=True)
    sys.exit(1)
if sys.argv[1] == "hang":
    time.sleep(60)
print("Installing collected packages: scipy, torch", flush=True)
print("Successfully installed scipy-1.15.3 torch-2.13.0", flush=True)
"""


def _fake_job(mode: str) -> deps.PipJob:
    job = deps.PipJob([[sys.executable, "-c", FAKE_PIP, mode]], expected=2)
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
    while "Collecting scipy" not in job.poll().text and time.monotonic() < deadline:
        time.sleep(0.02)
    assert job.poll().running
    t0 = time.monotonic()
    job.cancel()
    status = job.poll()
    assert not status.running and status.cancelled and time.monotonic() - t0 < 6
