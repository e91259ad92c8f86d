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
