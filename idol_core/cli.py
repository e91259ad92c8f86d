"""The `idol` command. Each subcommand lives beside its feature (add_parser/run); this module
only wires them and turns every error into one line on stderr + a non-zero exit: 2 for a
user-facing problem (IdolError, a bad argument), 1 for anything else (an OSError such as a full
disk, a malformed input that slipped past the checks, out of memory), 130 when interrupted.
`--debug` (or IDOL_DEBUG=1) prints the traceback too. `--threads N` sets torch's intra-op threads
once, here, before the command runs (0: torch's own; the fit's steps then run on
fit.api.FIT_THREADS); library code changes them only when a caller asks (fit_image's threads)."""
from __future__ import annotations

import argparse
import importlib
import sys

from .argtypes import OneLineParser, add_threads_argument, apply_threads
from .errors import debug_enabled, one_line_warnings, report_exception

# subcommand -> module with add_parser(subparsers) and run(args)
SUBCOMMANDS: dict[str, str] = {
    "reconstruct": "idol_core.pipeline.cli_reconstruct",
    "fit": "idol_core.fit.cli_fit",
    "motion": "idol_core.video.cli_motion",
    "animate": "idol_core.pipeline.cli_animate",
    "render": "idol_core.pipeline.cli_render",
    "train": "idol_core.train.cli_train",
    "finetune": "idol_core.train.cli_finetune",
    "eval": "idol_core.train.cli_eval",
    "demo": "idol_core.demo",
}


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="idol", description="One photo -> animatable 3D Gaussian avatar (IDOL).")
    parser.add_argument("--debug", action="store_true", help="on an error, print the traceback too (or set IDOL_DEBUG=1)")
    add_threads_argument(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)
    for module in SUBCOMMANDS.values():
        mod = importlib.import_module(module)
        p = mod.add_parser(sub)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    apply_threads(args.threads)
    with one_line_warnings():
        try:
            result = args._run(args)
            return int(result or 0)
        except BaseException as e:  # noqa: BLE001 - every error is one line (SystemExit passes)
            if isinstance(e, SystemExit):
                raise
            return report_exception(e, debug_enabled(getattr(args, "debug", False)))


if __name__ == "__main__":
    sys.exit(main())
