"""argparse pieces shared by the command-line entry points: a parser whose errors are one line,
and `type=` converters that check ranges at parse time (before any work starts)."""
from __future__ import annotations

import argparse
import math
import sys

from .limits import MAX_THREADS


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
THREADS = int_range(0, MAX_THREADS)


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


def torch_device(text: str) -> str:
    """'cpu', 'cuda' or 'cuda:N' (whether this torch can use it is checked by check_device)."""
    import re

    if not re.fullmatch(r"cpu|cuda(:\d{1,2})?", text or ""):
        raise argparse.ArgumentTypeError(f"expected cpu, cuda or cuda:N, got {text!r}")
    return text


def view_list(text: str) -> list[int] | None:
    """'all' (None) or comma-separated view numbers, each in [0, 1023], at least one."""
    if text == "all":
        return None
    try:
        views = [int(v, 10) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'all' or comma-separated view numbers, got {text!r}") from None
    if not views or any(v < 0 or v > 1023 for v in views):
        raise argparse.ArgumentTypeError(f"view numbers must be in [0, 1023], at least one; got {text!r}")
    return views


def dataset_source(text: str) -> str:
    """A dataset folder, or a synthetic spec 'synthetic:N[:WxH[:SEED]]' whose numbers are in
    range (train.datasets.parse_synthetic); the folder itself is read later."""
    if not text or not text.strip():
        raise argparse.ArgumentTypeError("expected a dataset folder or synthetic:N[:WxH[:SEED]]")
    if text.startswith("synthetic:"):
        from .errors import IdolError
        from .train.datasets import parse_synthetic

        try:
            parse_synthetic(text)
        except IdolError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    return text


def check_device(device: str) -> str:
    """'cpu', or 'cuda' / 'cuda:N' when this torch can use it (checked before the work, not after)."""
    if device.startswith("cuda"):
        import torch

        from .errors import IdolError

        if not torch.cuda.is_available():
            raise IdolError(f"--device {device}: this torch build has no usable CUDA device; use --device cpu")
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise IdolError(f"--device {device}: there are {torch.cuda.device_count()} CUDA devices")
    return device


def stderr_is_tty() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False
