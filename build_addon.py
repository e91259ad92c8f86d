#!/usr/bin/env python3
"""Build the installable Blender extension: dist/idol_blender-<version>.zip.

    python build_addon.py                       # -> dist/idol_blender-0.1.0.zip
    python build_addon.py --output-dir out/     # elsewhere
    python build_addon.py --wheel               # only dist/idol_core-0.1.0-py3-none-any.whl
    python build_addon.py --update-requirements # re-resolve idol_blender/requirements-blender-py3XX.txt
                                                # (pip against PyPI, per Python and platform)

Zip layout (what Blender's "Install from Disk" expects: the manifest at the top):

    blender_manifest.toml, __init__.py, ...   the idol_blender/ folder's files, with the add-on's
                                              pinned sets requirements-blender-py311.txt / -py313.txt
    wheels/idol_core-<version>-py3-none-any.whl
                                              idol_core (+ its assets) as a pure-Python wheel
    LICENSE                                   the repo's licence file, if there is one

The manifest lists the wheel (`wheels = ["./wheels/idol_core-<version>-py3-none-any.whl"]`),
so Blender installs idol_core into its extensions site-packages
(<extensions>/.local/lib/pythonX.Y/site-packages) when the extension is installed or
enabled and removes it with the extension: idol_core is then a normal top-level package
outside the extension's folder (no "Policy violation" warnings in Preferences > Add-ons).

No __pycache__, *.pyc or tests. Zip and wheel are deterministic: sorted entries, fixed
timestamps (SOURCE_DATE_EPOCH if set, else 1980-01-01), fixed permissions. The wheel is
written here with zipfile per the wheel spec (PEP 427 / 491: WHEEL, METADATA, RECORD with
sha256 hashes), so every file of idol_core/ ships, assets and configs included.
Only the standard library is needed, except --update-requirements (needs `packaging` and a
recent pip, as in the project venv, and network access to PyPI).
"""
from __future__ import annotations

import argparse
import base64
import hashlib
import io
import os
import re
import sys
import time
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent
ADDON = ROOT / "idol_blender"
CORE = ROOT / "idol_core"
MANIFEST = ADDON / "blender_manifest.toml"
LOCK = ROOT / "requirements.lock"
PYPROJECT = ROOT / "pyproject.toml"
# The add-on's pinned sets, one per Blender Python (idol_blender.deps.LOCK_FILES names them).
REQUIREMENTS = (ADDON / "requirements-blender-py311.txt", ADDON / "requirements-blender-py313.txt")

EXCLUDED_DIRS = {"__pycache__", "tests", "test", ".pytest_cache", ".git", ".mypy_cache", ".ruff_cache"}
EXCLUDED_SUFFIXES = {".pyc", ".pyo", ".orig", ".rej", ".swp"}
EXCLUDED_NAMES = {".DS_Store", "Thumbs.db"}


class BuildError(Exception):
    pass


# --------------------------------------------------------------------------- versions

def core_version(core: Path = CORE) -> str:
    """idol_core.__version__, read from the file (importing idol_core would need torch)."""
    text = (core / "__init__.py").read_text(encoding="utf-8")
    m = re.search(r'^__version__\s*=\s*["\']([^"\']+)["\']', text, re.M)
    if not m:
        raise BuildError("idol_core/__init__.py has no __version__")
    return m.group(1)


def manifest(path: Path = MANIFEST) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def check_versions() -> str:
    mv, cv = manifest()["version"], core_version()
    if mv != cv:
        raise BuildError(f"blender_manifest.toml version {mv} != idol_core.__version__ {cv}: keep them equal")
    return mv


# --------------------------------------------------------------------------- requirements

def _canon(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_lock(text: str) -> dict[str, str]:
    """canonical name -> 'Name==version' line of requirements.lock."""
    out = {}
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            name = re.split(r"[=<>!~\[; ]", line, maxsplit=1)[0]
            out[_canon(name)] = line
    return out


# The add-on's pinned sets (idol_blender/requirements-blender-py3XX.txt), one per Python
# version of the Blender lines, each resolved here for Linux x86_64, Windows x64 and macOS arm64
# by pip's own resolver (`pip install --dry-run --report` with --python-version/--platform)
# against PyPI. Two things pip cannot do from one machine are done around it:
# - markers: pip evaluates environment markers for the machine it runs on even with
#   --platform (tqdm's `colorama; platform_system == "Windows"` would be lost), so pip runs with
#   the target platform's marker variables patched in (PIP_FOR_PLATFORM below; the report's
#   "environment" is checked to be the patched one);
# - torch: PyPI's Linux torch is the CUDA build (cuda-toolkit, nvidia-*, triton: GBs), so torch
#   itself is not resolved: its requirements are (from the PyPI win_amd64 wheel's metadata, the
#   CPU build's list; the Linux-only CUDA ones are dropped for Linux, whose line is the
#   `+cpu` build of the PyTorch CPU index) and the pin is written for each platform, with the
#   wheel looked up in the index listing (PyPI; the CPU index where it is reachable).
# numpy is resolved against the Blender line's numpy and left out (Blender's own is used); every
# package's numpy requirement must take each numpy in BLENDER_NUMPY.

PYPI_SIMPLE = "https://pypi.org/simple"
PYTORCH_CPU_SIMPLE = "https://download.pytorch.org/whl/cpu"

# The pip --platform tags of each platform (oldest first where it matters: Blender 4.2+ needs
# glibc 2.28 on Linux; the macOS floor is whatever the wheels need, written to the header).
PIP_PLATFORMS: dict[str, tuple[str, ...]] = {
    "linux-x86_64": tuple(f"manylinux_2_{m}_x86_64" for m in range(28, 16, -1)) + ("manylinux2014_x86_64",),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_14_0_arm64",),
}

# numpy of each Blender line: resolved against the first, and every package must also take the
# others (never installed). 3.11: Blender 4.2-5.0 ship numpy 1.26; 3.13: bpy 5.2 asks numpy>=2.2,<3.
BLENDER_NUMPY: dict[tuple[int, int], tuple[str, ...]] = {
    (3, 11): ("1.26.4",),
    (3, 13): ("2.2.6", "2.3.5", "2.4.6"),
}

# Pins taken from requirements.lock (the tested 3.11 environment) for both lines, so the sets
# run what the tests ran; a package the lock has under another name is pinned to that one's
# version (cv2: the lock's opencv-contrib-python is mediapipe's, the add-on takes the headless
# build of the same OpenCV release, abi3 for 3.11 and 3.13, numpy 1.x and 2.x).
CONSTRAINT_ALIASES: dict[str, str] = {"opencv-python-headless": "opencv-contrib-python"}

# Run pip with another platform's marker variables (argv: env-json, pip arguments...).
PIP_FOR_PLATFORM = r"""
import json, sys
target = json.loads(sys.argv[1])
from pip._vendor.packaging import markers
_default = markers.default_environment
def _for_target():
    env = _default()
    env.update(target)
    return env
markers.default_environment = _for_target
from pip._internal.cli.main import main
sys.exit(main(sys.argv[2:]))
"""


def lock_path(python: tuple[int, int]) -> Path:
    return ADDON / f"requirements-blender-py{python[0]}{python[1]}.txt"


def _addon_deps():
    """idol_blender.deps (bpy-free; importing the idol_blender package runs nothing)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from idol_blender import deps
    return deps


def project_dependencies() -> list[str]:
    with open(PYPROJECT, "rb") as f:
        return list(tomllib.load(f)["project"]["dependencies"])


def marker_env(plat, python: tuple[int, int]) -> dict[str, str]:
    env = dict(plat.marker_env)
    env.update(python_version=f"{python[0]}.{python[1]}", python_full_version=f"{python[0]}.{python[1]}.0",
               implementation_name="cpython", platform_python_implementation="CPython")
    return env


def _ssl_context():
    import ssl
    return ssl.create_default_context(cafile=os.environ.get("PIP_CERT") or os.environ.get("SSL_CERT_FILE"))


def _get(url: str, accept: str | None = None, timeout: float = 60) -> bytes:
    import urllib.request
    req = urllib.request.Request(url, headers={"Accept": accept} if accept else {})
    with urllib.request.urlopen(req, context=_ssl_context(), timeout=timeout) as r:
        return r.read()


def index_files(project: str, simple: str = PYPI_SIMPLE) -> list[dict]:
    """Files of `project` on a PEP 691 (JSON) or PEP 503 (HTML) simple index: filename, url."""
    base = f"{simple}/{project}/"
    return parse_simple_index(_get(base, accept="application/vnd.pypi.simple.v1+json, text/html;q=0.1"), base)


def parse_simple_index(body: bytes, base: str) -> list[dict]:
    import json
    try:
        return [{"filename": f["filename"], "url": f["url"]} for f in json.loads(body)["files"]]
    except ValueError:   # PEP 503 HTML (the PyTorch index)
        import html
        import urllib.parse
        found = re.findall(r'<a [^>]*href="([^"]+)"[^>]*>([^<]+)</a>', body.decode("utf-8", "replace"))
        return [{"filename": html.unescape(name).strip(),
                 "url": urllib.parse.urljoin(base, html.unescape(href))} for href, name in found]


def _wheel_matches(filename: str, name: str, version: str, python: tuple[int, int], tags: tuple[str, ...]) -> bool:
    from packaging.utils import parse_wheel_filename
    try:
        n, v, _, wtags = parse_wheel_filename(filename)
    except ValueError:
        return False
    cp = f"cp{python[0]}{python[1]}"
    return (_canon(str(n)) == _canon(name) and str(v) == version
            and any(t.interpreter in (cp, "py3") and t.platform in tags for t in wtags))


def _mac_min(filenames) -> tuple[int, int] | None:
    found = [(int(a), int(b)) for f in filenames for a, b in re.findall(r"macosx_(\d+)_(\d+)_", f)]
    return max(found) if found else None


def torch_wheel(version: str, python: tuple[int, int], plat_key: str) -> tuple[str, str | None, str]:
    """(requirement line, wheel file name or None when not checked, note) of torch for one platform."""
    cp = f"cp{python[0]}{python[1]}"
    if plat_key == "linux-x86_64":
        pin = f"torch=={version}+cpu"
        want = f"torch-{version}+cpu-{cp}-{cp}-"
        try:
            files = index_files("torch", PYTORCH_CPU_SIMPLE)
        except OSError as ex:
            return pin, None, (f"{pin} from {PYTORCH_CPU_SIMPLE}: that index was unreachable when this was "
                               f"generated ({type(ex).__name__}), so its wheel was not checked")
        hits = [f["filename"] for f in files if f["filename"].replace("%2B", "+").startswith(want)
                and f["filename"].endswith("x86_64.whl")]
        if not hits:
            raise BuildError(f"{PYTORCH_CPU_SIMPLE} has no {want}*x86_64 wheel")
        return pin, hits[0], f"{pin}: {hits[0]} on {PYTORCH_CPU_SIMPLE}"
    tags = _expand_tags(PIP_PLATFORMS[plat_key])
    files = [f["filename"] for f in index_files("torch") if _wheel_matches(f["filename"], "torch", version, python, tags)]
    if not files:
        raise BuildError(f"PyPI has no torch {version} wheel for Python {python} on {plat_key}")
    return f"torch=={version}", files[0], f"torch=={version}: {files[0]} on PyPI"


def _expand_tags(tags: tuple[str, ...]) -> tuple[str, ...]:
    """The platform tags pip accepts for `tags` (macOS: every older version too)."""
    out = list(tags)
    for t in tags:
        if (m := re.match(r"macosx_(\d+)_(\d+)_(\w+)$", t)):
            major, arch = int(m.group(1)), m.group(3)
            out += [f"macosx_{v}_0_{arch}" for v in range(major, 10, -1)]
            out += [f"macosx_{v}_0_universal2" for v in range(major, 10, -1)]
    return tuple(dict.fromkeys(out))


def torch_requirements(version: str, python: tuple[int, int], plat) -> list[str]:
    """torch's run-time requirements on `plat` (CPU build): the PyPI win_amd64 wheel's
    Requires-Dist (same list as the macOS wheel and, without its Linux-only CUDA entries, as the
    Linux +cpu wheel), markers evaluated for the target."""
    from packaging.requirements import Requirement
    cp = f"cp{python[0]}{python[1]}"
    files = [f for f in index_files("torch") if f["filename"] == f"torch-{version}-{cp}-{cp}-win_amd64.whl"]
    if not files:
        raise BuildError(f"PyPI has no torch {version} {cp} win_amd64 wheel")
    try:  # PEP 658 metadata (fetched even where the listing does not announce it)
        meta = _get(files[0]["url"] + ".metadata").decode("utf-8")
    except OSError as ex:
        raise BuildError(f"no metadata file for {files[0]['filename']} on PyPI ({ex})") from None
    env = dict(marker_env(plat, python), extra="")
    out = []
    for line in meta.splitlines():
        if not line.startswith("Requires-Dist:"):
            continue
        req = Requirement(line.split(":", 1)[1].strip())
        if req.marker is None:
            out.append(str(req))
            continue
        text = str(req.marker)
        if "extra ==" in text:
            continue
        if 'platform_system == "Linux"' in text:   # the CUDA build's (cuda-toolkit, nvidia-*, triton)
            continue
        if req.marker.evaluate(env):
            raise BuildError(f"torch requirement with an unexpected marker, review: {line}")
    return out


def pypi_args() -> list[str]:
    """pip arguments for PyPI alone: no user/site config (this machine's extra indexes, wheel
    folders and constraints stay out), the CA bundle kept."""
    args = ["--isolated"]   # pip's default index: PyPI
    if os.environ.get("PIP_CERT"):
        args += ["--cert", os.environ["PIP_CERT"]]
    return args


def resolve_platform(python: tuple[int, int], plat, roots: list[str], constraints: list[str],
                     workdir: Path, index_args: list[str] | None = None) -> list[dict]:
    """pip's resolution of `roots` for one platform (its tags and its marker variables): the
    report's `install` items."""
    import json
    import subprocess
    cp = f"{python[0]}{python[1]}"
    cons = workdir / f"constraints-py{cp}-{plat.key}.txt"
    cons.write_text("\n".join(constraints) + "\n", encoding="utf-8")
    report = workdir / f"report-py{cp}-{plat.key}.json"
    env = marker_env(plat, python)
    cmd = [sys.executable, "-c", PIP_FOR_PLATFORM, json.dumps(env), "install",
           *(pypi_args() if index_args is None else index_args), "--dry-run", "--ignore-installed", "--quiet",
           "--disable-pip-version-check", "--report", str(report), "--only-binary=:all:",
           "--python-version", f"{python[0]}.{python[1]}", "--implementation", "cp", "--abi", f"cp{cp}"]
    for tag in PIP_PLATFORMS[plat.key]:
        cmd += ["--platform", tag]
    cmd += ["-c", str(cons), *roots]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"pip could not resolve Python {python[0]}.{python[1]} / {plat.key}:\n{r.stdout[-3000:]}{r.stderr[-3000:]}")
    data = json.loads(report.read_text(encoding="utf-8"))
    seen = {k: data["environment"].get(k) for k in env}
    if seen != env:
        raise BuildError(f"pip resolved with the markers of {seen}, not {env}")
    return data["install"]


def _numpy_specs(item: dict, env: dict[str, str]) -> list:
    from packaging.requirements import Requirement
    out = []
    for text in item["metadata"].get("requires_dist") or []:
        req = Requirement(text)
        if _canon(req.name) == "numpy" and (req.marker is None or req.marker.evaluate(dict(env, extra=""))):
            out.append(req.specifier)
    return out


def resolve_lock(python: tuple[int, int], workdir: Path) -> dict:
    """Everything for one lock file: per platform {canonical name: (name, version)}, the torch
    lines, the macOS floor and notes for the header."""
    deps = _addon_deps()
    numpys = BLENDER_NUMPY[python]
    pins = parse_lock(LOCK.read_text(encoding="utf-8"))
    roots, torch_version = [], None
    for d in project_dependencies():
        name = _canon(re.split(r"[=<>!~\[; ]", d.strip(), maxsplit=1)[0])
        if name == "torch":
            m = re.match(r"torch\s*==\s*([\w.]+)\s*$", d.split(";")[0].strip())
            if not m:
                raise BuildError(f"pyproject's torch must be one exact version (==), not {d!r}")
            torch_version = m.group(1)
        elif name not in deps.BLENDER_PROVIDES:
            roots.append(d.split(";")[0].strip())
    if torch_version is None:
        raise BuildError("pyproject's dependencies have no torch")
    constraints = [line for n, line in sorted(pins.items()) if n not in ("numpy", "torch")]
    for name, alias in CONSTRAINT_ALIASES.items():
        if alias in pins and "==" in pins[alias]:
            constraints.append(f"{name}=={pins[alias].split('==', 1)[1]}")
    out = {"platforms": {}, "torch": {}, "notes": [], "mac_min": None}
    for plat in deps.PLATFORMS:
        env = marker_env(plat, python)
        troots = torch_requirements(torch_version, python, plat)
        items = resolve_platform(python, plat, roots + troots + [f"numpy=={numpys[0]}"], constraints, workdir)
        got = {}
        for item in items:
            name, version = item["metadata"]["name"], item["metadata"]["version"]
            for spec in _numpy_specs(item, env):
                bad = [v for v in numpys if not spec.contains(v, prereleases=True)]
                if bad:
                    raise BuildError(f"{name} {version} wants numpy{spec}, not Blender's {bad} (Python {python})")
            if _canon(name) in deps.BLENDER_PROVIDES:
                continue
            got[_canon(name)] = (name, version, item["download_info"]["url"].rsplit("/", 1)[-1])
        line, torch_file, note = torch_wheel(torch_version, python, plat.key)
        out["torch"][plat.key] = line
        if plat.key == "macos-arm64":
            out["mac_min"] = _mac_min([f for _, _, f in got.values()] + [torch_file or ""])
        out["platforms"][plat.key] = {k: (n, v) for k, (n, v, _) in got.items()}
        out["notes"].append(f"{plat.key}: {len(got) + 1} wheels (pip --platform "
                            f"{PIP_PLATFORMS[plat.key][0]}); {note}")
    return out


def merge_platform_pins(per_platform: dict[str, dict[str, tuple[str, str]]], torch_lines: dict[str, str],
                        platforms) -> list[str]:
    """Per-platform pins -> requirement lines: one plain line where every platform has the same
    version, else one line per version with the marker of the platforms that get it."""
    keys = [p.key for p in platforms if p.key in per_platform]
    markers = {p.key: p.marker for p in platforms}

    def marker_for(ks: list[str]) -> str:
        if len(ks) == len(keys):
            return ""
        return markers[ks[0]] if len(ks) == 1 else " or ".join(f"({markers[k]})" for k in ks)

    entries: list[tuple[str, str]] = []
    names = sorted({n for pins in per_platform.values() for n in pins})
    for n in names:
        by_version: dict[tuple[str, str], list[str]] = {}
        for k in keys:
            if n in per_platform[k]:
                by_version.setdefault(per_platform[k][n], []).append(k)
        for (display, version), ks in sorted(by_version.items(), key=lambda kv: keys.index(kv[1][0])):
            entries.append((f"{display}=={version}", marker_for(ks)))
    by_line: dict[str, list[str]] = {}
    for k in keys:
        by_line.setdefault(torch_lines[k], []).append(k)
    for line, ks in by_line.items():
        entries.append((line, marker_for(ks)))
    entries.sort(key=lambda e: (_canon(e[0].split("==")[0]), e[1]))
    return [f"{req} ; {m}" if m else req for req, m in entries]


def lock_inputs_digest(python: tuple[int, int], names) -> str:
    """A digest of what a lock was resolved from: pyproject's dependencies, requirements.lock's
    pins of the lock's packages (and of the aliases' sources), the Blender numpys, the platform
    tags and markers. addon_tests recompute it: a changed input means a stale lock."""
    import json
    deps = _addon_deps()
    pins = parse_lock(LOCK.read_text(encoding="utf-8"))
    wanted = {_canon(n) for n in names} | {CONSTRAINT_ALIASES[n] for n in CONSTRAINT_ALIASES if n in names}
    data = {"dependencies": project_dependencies(),
            "pins": {n: pins[n] for n in sorted(wanted) if n in pins},
            "numpy": BLENDER_NUMPY[python], "aliases": CONSTRAINT_ALIASES,
            "platforms": {p.key: [PIP_PLATFORMS[p.key], p.marker, p.marker_env] for p in deps.PLATFORMS}}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def lock_text(python: tuple[int, int], resolved: dict) -> str:
    deps = _addon_deps()
    numpys = BLENDER_NUMPY[python]
    line = deps.BLENDER_LINES.get(python, "")
    keys = [p.key for p in deps.PLATFORMS if p.key in resolved["platforms"]]
    import importlib.metadata as md
    header = [
        f"# The Python packages IDOL Avatars installs in Blender's Python {python[0]}.{python[1]} ({line}):",
        "# Preferences > Add-ons > IDOL Avatars > Install Dependencies runs",
        "#   pip install --no-deps --only-binary=:all: --target <private folder> -r <this file>",
        "# so the lines for a platform are the whole closure there. numpy is NOT here: Blender's own",
        f"# is used (every package was resolved against numpy {numpys[0]}"
        + (f" and takes {', '.join(numpys[1:])} too)." if numpys[1:] else ")."),
        "# GENERATED by `python build_addon.py --update-requirements` (pip "
        f"{md.version('pip')} dry-run reports against PyPI, per platform); do not edit.",
        f"# python: {python[0]}.{python[1]}",
        f"# platforms: {' '.join(keys)}",
        "# inputs: " + lock_inputs_digest(python, {n for pins in resolved["platforms"].values() for n in pins}),
    ]
    if resolved.get("mac_min"):
        header.append(f"# macos-min: {resolved['mac_min'][0]}.{resolved['mac_min'][1]}")
    header += [f"# resolved {n}" for n in resolved["notes"]]
    lines = merge_platform_pins(resolved["platforms"], resolved["torch"], deps.PLATFORMS)
    return "\n".join(header + lines) + "\n"


def update_requirements(pythons=None) -> list[Path]:
    """Resolve and write every lock file (network: PyPI)."""
    import tempfile
    deps = _addon_deps()
    written = []
    with tempfile.TemporaryDirectory(prefix="idol-locks-") as tmp:
        for python in pythons or sorted(deps.LOCK_FILES):
            resolved = resolve_lock(python, Path(tmp))
            path = lock_path(python)
            path.write_text(lock_text(python, resolved), encoding="utf-8")
            written.append(path)
    return written


def runtime_closure(roots: list[str], env: dict[str, str] | None = None,
                    not_installed: set[str] | None = None) -> set[str]:
    """Canonical names of `roots` and everything they need at run time, from THIS environment's
    installed metadata, markers evaluated for `env` (a marker environment; default: here).
    A name not installed here raises, unless `not_installed` is given: then it is collected
    there (and counted in the closure, its own requirements unknown)."""
    import importlib.metadata as md

    from packaging.requirements import Requirement

    seen: set[str] = set()
    stack = [_canon(r) for r in roots]
    while stack:
        name = stack.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError as ex:
            if not_installed is None:
                raise BuildError(f"{name} is not installed here; run this in the project venv") from ex
            not_installed.add(name)
            continue
        for req in dist.requires or []:
            r = Requirement(req)
            if r.marker is None or r.marker.evaluate(dict(env or {}, extra="")):
                stack.append(_canon(r.name))
    return seen


# --------------------------------------------------------------------------- zip

def _included(path: Path, base: Path) -> bool:
    rel = path.relative_to(base)
    if any(part in EXCLUDED_DIRS for part in rel.parts[:-1]):
        return False
    if path.name in EXCLUDED_NAMES or path.suffix in EXCLUDED_SUFFIXES:
        return False
    return path.is_file() and not path.is_symlink()


def wheel_name(version: str) -> str:
    return f"idol_core-{version}-py3-none-any.whl"


def manifest_wheel_path(version: str) -> str:
    """The `wheels` entry blender_manifest.toml must hold for this version."""
    return f"./wheels/{wheel_name(version)}"


def addon_entries() -> list[tuple[str, Path]]:
    """(name in the zip, file on disk) of the add-on folder and the licence, sorted by name."""
    entries: dict[str, Path] = {}
    for p in ADDON.rglob("*"):
        rel = p.relative_to(ADDON)
        if rel.parts[0] in ("vendor", "wheels"):  # stale local build outputs never ship
            continue
        if _included(p, ADDON):
            entries[rel.as_posix()] = p
    for name in ("LICENSE", "LICENSE.txt", "COPYING"):  # the GPL text, once the repo has it
        if (ROOT / name).is_file():
            entries[name] = ROOT / name
    return sorted(entries.items())


def core_entries(core: Path = CORE) -> list[tuple[str, Path]]:
    """(name in the wheel, file on disk) of idol_core/, sorted by name."""
    return sorted(("idol_core/" + p.relative_to(core).as_posix(), p)
                  for p in core.rglob("*") if _included(p, core))


def _timestamp() -> tuple[int, int, int, int, int, int]:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch:
        t = time.gmtime(max(int(epoch), 315532800))  # zip cannot go before 1980
        return t[:6]
    return (1980, 1, 1, 0, 0, 0)


def _zipinfo(name: str, stamp, compress: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=stamp)
    info.compress_type = compress
    info.external_attr = 0o100644 << 16   # regular file, rw-r--r--
    info.create_system = 3                # unix, so external_attr is honoured
    return info


def _record_hash(data: bytes) -> str:
    digest = hashlib.sha256(data).digest()
    return "sha256=" + base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")


def wheel_metadata(version: str) -> str:
    """METADATA (core metadata 2.1) of the idol_core wheel. Requires-Dist documents what
    idol_core imports; Blender installs no dependencies from it (the add-on's Install
    Dependencies button does, from requirements-blender-py3XX.txt)."""
    with open(PYPROJECT, "rb") as f:
        project = tomllib.load(f)["project"]
    lines = [
        "Metadata-Version: 2.1",
        "Name: idol-core",
        f"Version: {version}",
        "Summary: IDOL core library (one photo -> animatable 3D Gaussian avatar), "
        "shipped inside the IDOL Avatars Blender extension",
        f"License: {project.get('license', 'GPL-3.0-or-later')}",
        # The code is pure Python for 3.11+ (no cp tag, no upper bound: Blender installs it
        # whatever its Python); the add-on's locks pin the 3.11 and 3.13 closures.
        "Requires-Python: >=3.11",
    ]
    lines += [f"Requires-Dist: {d}" for d in project.get("dependencies", [])]
    return "\n".join(lines) + "\n"


def wheel_bytes(version: str | None = None) -> bytes:
    """The idol_core wheel (py3-none-any), deterministic: idol_core/** then the dist-info
    (METADATA, WHEEL, top_level.txt, licence, RECORD last)."""
    version = version or core_version()
    dist_info = f"idol_core-{version}.dist-info"
    files: list[tuple[str, bytes]] = [(n, p.read_bytes()) for n, p in core_entries()]
    if not any(n == "idol_core/__init__.py" for n, _ in files):
        raise BuildError("idol_core/__init__.py missing from the wheel")
    meta = [
        (f"{dist_info}/METADATA", wheel_metadata(version).encode()),
        (f"{dist_info}/WHEEL", ("Wheel-Version: 1.0\nGenerator: build_addon.py\n"
                                "Root-Is-Purelib: true\nTag: py3-none-any\n").encode()),
        (f"{dist_info}/top_level.txt", b"idol_core\n"),
    ]
    for name in ("LICENSE", "LICENSE.txt", "COPYING"):
        if (ROOT / name).is_file():
            meta.append((f"{dist_info}/{name}", (ROOT / name).read_bytes()))
    files += meta
    record = "".join(f"{n},{_record_hash(d)},{len(d)}\n" for n, d in files) + f"{dist_info}/RECORD,,\n"
    files.append((f"{dist_info}/RECORD", record.encode()))
    stamp = _timestamp()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in files:
            zf.writestr(_zipinfo(name, stamp, zipfile.ZIP_DEFLATED), data, compresslevel=9)
    return buf.getvalue()


def check_manifest_wheels(version: str) -> None:
    want = [manifest_wheel_path(version)]
    have = manifest().get("wheels")
    if have != want:
        raise BuildError(f"blender_manifest.toml wheels = {have!r}, expected {want!r}")


def build_wheel(output_dir: Path = ROOT / "dist") -> Path:
    version = check_versions()
    output_dir.mkdir(parents=True, exist_ok=True)
    out = output_dir / wheel_name(version)
    out.write_bytes(wheel_bytes(version))
    return out


def build(output_dir: Path = ROOT / "dist") -> Path:
    version = check_versions()
    check_manifest_wheels(version)
    for lock in REQUIREMENTS:
        if not lock.is_file():
            raise BuildError(f"{lock.name} missing: run `python build_addon.py --update-requirements`")
    entries: list[tuple[str, bytes]] = [(n, p.read_bytes()) for n, p in addon_entries()]
    if "blender_manifest.toml" not in dict(entries):
        raise BuildError("manifest missing from the zip")
    entries.append((manifest_wheel_path(version)[2:], wheel_bytes(version)))
    entries.sort()
    output_dir.mkdir(parents=True, exist_ok=True)
    out = output_dir / f"{manifest()['id']}-{version}.zip"
    tmp = out.with_suffix(".zip.tmp")
    stamp = _timestamp()
    with zipfile.ZipFile(tmp, "w") as zf:
        for name, data in entries:
            if name.endswith(".whl"):   # already compressed
                zf.writestr(_zipinfo(name, stamp, zipfile.ZIP_STORED), data)
            else:
                zf.writestr(_zipinfo(name, stamp, zipfile.ZIP_DEFLATED), data, compresslevel=9)
    tmp.replace(out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output-dir", type=Path, default=ROOT / "dist")
    ap.add_argument("--wheel", action="store_true",
                    help="only write the idol_core wheel (idol_core-<version>-py3-none-any.whl) and exit")
    ap.add_argument("--update-requirements", action="store_true",
                    help="re-resolve the add-on's pinned sets (" + ", ".join(p.name for p in REQUIREMENTS)
                    + ") with pip against PyPI, from pyproject's dependencies and requirements.lock, and exit")
    args = ap.parse_args(argv)
    try:
        if args.update_requirements:
            for path in update_requirements():
                print(path)
            return 0
        if args.wheel:
            print(build_wheel(args.output_dir))
            return 0
        print(build(args.output_dir))
        return 0
    except (BuildError, OSError, KeyError, tomllib.TOMLDecodeError) as ex:
        print(f"build_addon: error: {ex}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
