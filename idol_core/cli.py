"""The `idol` command. Each subcommand lives beside its feature (add_parser/run); this module
only wires them and turns user-facing errors into one line + a non-zero exit."""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import IdolError

# subcommand -> module with add_parser(subparsers) and run(args)
SUBCOMMANDS: dict[str, str] = {
    "demo": "idol_core.demo",
}
OPTIONAL_SUBCOMMANDS: dict[str, str] = {
    "fit": "idol_core.fit.cli_fit",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="idol", description="One photo -> animatable 3D Gaussian avatar (IDOL).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in {**SUBCOMMANDS, **OPTIONAL_SUBCOMMANDS}.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if name in SUBCOMMANDS or e.name != module:
                raise
            continue
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = args._run(args)
        return int(result or 0)
    except IdolError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
