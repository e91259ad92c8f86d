"""`python -m idol_core.train train|finetune|eval ...`: the same subcommands as `idol train`,
`idol finetune`, `idol eval` (and `python -m idol_blender.runner train|finetune|eval`).

`--threads N` (before the subcommand) sets torch's intra-op threads; on a shared CPU, 1 is
often fastest."""
from __future__ import annotations

import argparse
import sys

from ..argtypes import OneLineParser, add_threads_argument, apply_threads
from ..errors import debug_enabled, one_line_warnings, report_exception


def build_parser() -> argparse.ArgumentParser:
    from . import cli_eval, cli_finetune, cli_train

    p = OneLineParser(prog="python -m idol_core.train", description="IDOL training / evaluation")
    add_threads_argument(p, dest="threads_top")
    p.add_argument("--debug", action="store_true", help="on an error, print the traceback too (or IDOL_DEBUG=1)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)
    for mod in (cli_train, cli_finetune, cli_eval):
        sp = mod.add_parser(sub)
        add_threads_argument(sp)
        sp.set_defaults(_run=mod.run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    apply_threads(args.threads or args.threads_top)
    with one_line_warnings():
        try:
            return int(args._run(args) or 0)
        except BaseException as e:  # noqa: BLE001 - one line (SystemExit passes)
            if isinstance(e, SystemExit):
                raise
            return report_exception(e, debug_enabled(args.debug))


if __name__ == "__main__":
    sys.exit(main())
