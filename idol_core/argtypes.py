"""argparse pieces shared by the command-line entry points: a parser whose errors are one line,
and `type=` converters that check ranges at parse time (before any work starts)."""
from __future__ import annotations

import argparse
import math
import sys


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit status 2); --help is
    unchanged."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


def int_range(lo: int | None = None, hi: int | None = None):
    """A whole number in [lo, hi] (either end open when None)."""

    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v} is out of range {_span(lo, hi)}")
        return v

    parse.__name__ = "integer"
    return parse


def float_range(lo: float | None = None, hi: float | None = None, lo_open: bool = False):
    """A finite number in [lo, hi] ((lo, hi] with lo_open); NaN and infinities are refused."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v:g} is out of range {_span(lo, hi, lo_open)}")
        return v

    parse.__name__ = "number"
    return parse


def _span(lo, hi, lo_open: bool = False) -> str:
    def num(v):
        return str(v) if isinstance(v, int) else f"{v:g}"

    return f"{'(' if lo_open else '['}{'-inf' if lo is None else num(lo)}, {'inf' if hi is None else num(hi)}]"


SEED = int_range(0, 2 ** 32 - 1)
THREADS = int_range(0, 4096)


def add_threads_argument(parser: argparse.ArgumentParser, **kwargs) -> None:
    """`--threads N`: torch's intra-op threads for the whole run (0: the command's default)."""
    parser.add_argument("--threads", type=THREADS, default=0, **kwargs,
                        help="torch intra-op threads for this run (0: the command's default)")


def apply_threads(n: int) -> None:
    """Set torch's intra-op threads (n > 0) for the process. Only an entry point calls this, once,
    at start-up: library code (the fit, the renderer) never changes process-wide thread settings,
    so a host such as Blender keeps its own."""
    if n > 0:
        import torch

        torch.set_num_threads(n)


def check_device(device: str) -> str:
    """'cpu', or 'cuda' when this torch can use it (checked before the work, not after)."""
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            from .errors import IdolError

            raise IdolError("--device cuda: this torch build has no usable CUDA device; use --device cpu")
    return device


def stderr_is_tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False
