"""`python -m idol_core.train train|finetune|eval ...`: the same subcommands as `idol train`,
`idol finetune`, `idol eval` (and `python -m idol_blender.runner train|finetune|eval`).

`--threads N` (before the subcommand) sets torch's intra-op threads; on a shared CPU, 1 is
often fastest."""
from __future__ import annotations

import argparse
import sys

from ..errors import IdolError


def build_parser() -> argparse.ArgumentParser:
    from . import cli_eval, cli_finetune, cli_train

    p = argparse.ArgumentParser(prog="python -m idol_core.train", description="IDOL training / evaluation")
    p.add_argument("--threads", dest="threads_top", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in (cli_train, cli_finetune, cli_eval):
        sp = mod.add_parser(sub)
        sp.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
        sp.set_defaults(_run=mod.run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    threads = args.threads or args.threads_top
    if threads > 0:
        import torch

        torch.set_num_threads(threads)
    try:
        return int(args._run(args) or 0)
    except IdolError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.exit_code


if __name__ == "__main__":
    sys.exit(main())
