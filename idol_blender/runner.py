"""Headless entry point for scripted work (data generation, training, ... in later issues).

    python -m idol_blender.runner info [--json]
    blender --background --factory-startup --python-exit-code 1 \\
        --python idol_blender/runner.py -- info [--json]

Inside Blender the runner's arguments are the ones after `--`. Importing this module does
nothing; `main()` returns the exit code (0 ok, 1 error with a one-line message on stderr,
2 bad arguments).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from typing import Callable, Sequence

PROG = "idol_blender.runner"


def runner_argv(argv: Sequence[str] | None = None) -> list[str]:
    """The runner's own arguments: after `--` if present; inside a Blender binary without
    `--` there are none (Blender's own flags are not ours); else argv[1:]."""
    argv = list(sys.argv if argv is None else argv)
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    bpy = sys.modules.get("bpy")
    if bpy is not None and getattr(bpy.app, "binary_path", ""):
        return []
    return argv[1:]


# --------------------------------------------------------------------------- info

def gather_info() -> dict[str, object]:
    """Versions and dependency status, without importing any heavy module."""
    import importlib.util

    from . import deps, paths

    blender: dict[str, object] = {"available": False}
    if "bpy" in sys.modules or importlib.util.find_spec("bpy") is not None:
        import bpy

        blender = {
            "available": True,
            "version": bpy.app.version_string,
            "binary": bpy.app.binary_path or "bpy module",
            "background": bool(bpy.app.background),
        }

    paths.activate_idol_core()
    try:
        import idol_core

        core: dict[str, object] = {"version": idol_core.__version__, "path": str(idol_core.__path__[0])}
    except ImportError as ex:
        core = {"version": None, "error": str(ex)}

    # What the add-on installed for this Blender version (it is not enabled here).
    private = deps.existing_private_site_dirs() if blender["available"] else []
    for folder in reversed(private):
        deps.activate_private_site_dir(folder)

    return {
        "blender": blender,
        "python": {"version": platform.python_version(), "executable": sys.executable},
        "idol_core": core,
        "idol_blender": {"version": _manifest_version(), "package": paths.PACKAGE},
        "dependencies": deps.detect().as_dict(),
        "private_site_packages": [str(p) for p in private],
    }


def _manifest_version() -> str | None:
    import tomllib

    from . import paths

    try:
        with open(paths.ADDON_DIR / "blender_manifest.toml", "rb") as f:
            return tomllib.load(f).get("version")
    except OSError:
        return None


def format_info(info: dict) -> str:
    b, core, deps_ = info["blender"], info["idol_core"], info["dependencies"]
    lines = [
        f"Blender:      {b['version'] + ' (' + b['binary'] + ')' if b['available'] else 'not available (no bpy)'}",
        f"Python:       {info['python']['version']} ({info['python']['executable']})",
        f"idol_core:    {core['version'] or 'NOT importable: ' + core.get('error', '')}",
        f"idol_blender: {info['idol_blender']['version']}",
        "Dependencies:",
    ]
    for name, d in deps_.items():
        state = (d["version"] or "found") if d["found"] else "MISSING"
        lines.append(f"  {name:<12} {state}")
    for folder in info["private_site_packages"]:
        lines.append(f"Private site-packages: {folder}")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    info = gather_info()
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


# --------------------------------------------------------------------------- main

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="IDOL headless runner")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("info", help="Blender version, importable dependencies, idol_core version")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; argv defaults to runner_argv(sys.argv)."""
    args = build_parser().parse_args(runner_argv() if argv is None else list(argv))
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as ex:  # one line for the user; rerun with IDOL_DEBUG=1 for the traceback
        import os

        from .errors import one_line

        if os.environ.get("IDOL_DEBUG"):
            raise
        print(f"{PROG} {args.command}: error: {type(ex).__name__}: {one_line(ex)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    if not __package__:
        # Run as a script (`blender --python idol_blender/runner.py`): import the package
        # from the folder above so the relative imports work.
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from idol_blender.runner import main as _main
    else:
        _main = main
    sys.exit(_main())
