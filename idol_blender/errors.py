"""The add-on's expected, user-facing failure type (bpy-free).

Raise `IDOLError("one line a user can act on")` for anything the user can fix (missing
file, missing dependency, bad setting). Operators built on `operators.base.IDOLOperator`
report it, and idol_core's own `idol_core.errors.IdolError`, as one line and cancel;
anything else is treated as a bug (traceback to the console, one line to the user).
"""
from __future__ import annotations

import importlib


class IDOLError(Exception):
    """An expected failure whose message is shown to the user as is."""


def one_line(exc: BaseException, limit: int = 240) -> str:
    """First non-empty line of `str(exc)` (or the exception type's name), at most `limit` chars."""
    text = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
    text = text or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def expected_error_types() -> tuple[type[BaseException], ...]:
    """IDOLError plus idol_core's IdolError when idol_core is importable (looked up when an
    error happens, so this module never needs idol_core or its path at import time)."""
    try:
        core = importlib.import_module("idol_core.errors")
    except ImportError:
        return (IDOLError,)
    core_error = getattr(core, "IdolError", None)
    return (IDOLError, core_error) if isinstance(core_error, type) else (IDOLError,)
