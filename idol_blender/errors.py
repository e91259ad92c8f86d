"""The add-on's expected, user-facing failure type (bpy-free): one error hierarchy with idol_core.

`AddonError` is an `idol_core.errors.IdolError` (one line, whitespace folded), raised by add-on
code for anything the user can fix (missing file, missing dependency, bad setting); idol_core
raises its own IdolError subclasses. Operators built on `operators.base.IDOLOperator` report
every IdolError as one line and cancel; anything else is treated as a bug (traceback to the
console, one line to the user). idol_core.errors needs only the standard library; register()
and the runner put idol_core on sys.path (paths.activate_idol_core) before this is imported.
"""
from __future__ import annotations

from idol_core.errors import IdolError


class AddonError(IdolError):
    """An expected failure found by the add-on, whose message is shown to the user as is."""


def one_line(exc: BaseException, limit: int = 240) -> str:
    """First non-empty line of `str(exc)` (or the exception type's name), at most `limit` chars."""
    text = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
    text = text or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."
