"""Project exceptions. An IdolError is a user-facing problem (bad input, missing file, nothing
to fit): the CLI prints `error: <message>` on one line and exits with status 2."""
from __future__ import annotations


class IdolError(Exception):
    """A user-facing error with a one-line, actionable message."""

    exit_code: int = 2

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))  # always one line


class ImageError(IdolError):
    """An image could not be read, is not an image, or is unreasonably large."""


class DetectionError(IdolError):
    """No usable person in the image."""


class FitFileError(IdolError):
    """A fit JSON is malformed or inconsistent."""


# ---- the command-line entry points' one error line -------------------------------------------

DEBUG_ENV = "IDOL_DEBUG"  # IDOL_DEBUG=1 (or --debug): print the traceback as well


def debug_enabled(flag: bool = False) -> bool:
    import os

    return bool(flag) or os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")


def _first_line(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def error_line(exc: BaseException) -> tuple[str, int]:
    """(one line for the user, exit status) for any exception that reaches an entry point."""
    import errno

    if isinstance(exc, IdolError):
        return str(exc), exc.exit_code
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", 130
    if isinstance(exc, MemoryError):
        return "out of memory" + (f": {_first_line(exc)}" if str(exc) else " (input or settings too large)"), 1
    if isinstance(exc, RecursionError):
        return "input nested too deeply (Python recursion limit)", 1
    if isinstance(exc, OSError):
        what = exc.strerror or _first_line(exc) or type(exc).__name__
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f)
        hint = {errno.ENOSPC: " (disk full)", errno.EDQUOT: " (disk quota)", errno.EROFS: "",
                errno.EFBIG: " (file size limit)"}.get(exc.errno, "")
        return f"{what}{hint}" + (f": {where}" if where else ""), 1
    if isinstance(exc, (ValueError, OverflowError, ArithmeticError, LookupError, TypeError, AssertionError)):
        msg = _first_line(exc)
        return (f"{msg}" if msg and isinstance(exc, ValueError) else f"{type(exc).__name__}: {msg or 'invalid input'}"), 1
    return f"internal error: {type(exc).__name__}: {_first_line(exc)} (set {DEBUG_ENV}=1 for the traceback)", 1


def report_exception(exc: BaseException, debug: bool = False, prefix: str = "error: ") -> int:
    """Print `exc` as one line on stderr (after its traceback when debugging); the exit status."""
    import sys
    import traceback

    line, code = error_line(exc)
    if debug_enabled(debug) and not isinstance(exc, KeyboardInterrupt):
        traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    try:
        sys.stderr.write(f"{prefix}{line}\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    return code


class one_line_warnings:  # noqa: N801 - used as `with one_line_warnings():`
    """Inside the block, Python warnings show as `warning: <message>` (one line each) on stderr."""

    def __enter__(self):
        import warnings

        self._old = warnings.showwarning
        warnings.showwarning = self._show
        return self

    def __exit__(self, *exc) -> None:
        import warnings

        warnings.showwarning = self._old

    @staticmethod
    def _show(message, category, filename, lineno, file=None, line=None) -> None:
        import sys

        try:
            (file or sys.stderr).write(f"warning: {_first_line(message, 400)}\n")
        except (OSError, ValueError):
            pass
