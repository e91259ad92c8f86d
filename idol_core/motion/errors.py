"""Errors and warnings of the motion readers and the retargeter."""
from __future__ import annotations

import warnings

from ..errors import IdolError


class MotionError(IdolError, ValueError):
    """A motion file or a bone map that cannot be used. The message is one line (IdolError)
    and names the file (and line or key) so a UI or the CLI can show it as is."""


class MotionWarning(UserWarning):
    """A tolerated problem (frame count mismatch, ignored channel, guessed units)."""


def warn(message: str, notes: list[str] | None = None) -> None:
    """Emit a MotionWarning and, when given, record it in an animation's meta notes."""
    if notes is not None:
        notes.append(message)
    warnings.warn(message, MotionWarning, stacklevel=3)
