"""The `idol` command. Each subcommand lives beside its feature (add_parser/run); this module
only wires them and turns user-facing errors into one line + a non-zero exit."""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import IdolError

# subcommand -> module with add_parser(subparsers) and run(args)
SUBCOMMANDS: dict[str, str] = {
    "reconstruct": "idol_core.pipeline.cli_reconstruct",
    "fit": "idol_core.fit.cli_fit",
    "animate": "idol_core.pipeline.cli_animate",
    "render": "idol_core.pipeline.cli_render",
    "train": "idol_core.train.cli_train",
    "finetune": "idol_core.train.cli_finetune",
    "eval": "idol_core.train.cli_eval",
    "demo": "idol_core.demo",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="idol", description="One photo -> animatable 3D Gaussian avatar (IDOL).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMANDS.values():
        mod = importlib.import_module(module)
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
