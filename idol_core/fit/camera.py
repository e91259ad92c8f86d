"""Which focal length the fit uses, and where it came from.

In order: a focal given by the caller (pixels), a full-frame-equivalent focal given by the
user (`--focal-mm`), the photo's EXIF (FocalLengthIn35mmFilm; or FocalLength with the
focal-plane resolution, i.e. the sensor size), else the fit estimates it. The 35 mm
equivalent is taken on the diagonal (CIPA DC-008), as `focal_from_mm` does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

FULL_FRAME_DIAG_MM = 43.27
# EXIF FocalPlaneResolutionUnit -> millimetres per unit (2 inch, 3 cm, 4 mm, 5 micrometre).
_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}
# Focal lengths outside this 35 mm-equivalent range are EXIF garbage, not cameras.
PLAUSIBLE_MM_35 = (8.0, 800.0)


@dataclass(frozen=True)
class FocalChoice:
    focal_px: float | None  # None: the fit estimates it
    source: str  # "given", "user", "exif:FocalLengthIn35mmFilm", "exif:FocalLength", "estimated"


def focal_from_mm(mm: float, width: int, height: int) -> float:
    """Pixels of a full-frame-equivalent focal (mm) for an image of width x height pixels."""
    return mm * math.hypot(width, height) / FULL_FRAME_DIAG_MM


def mm_from_focal(focal_px: float, width: int, height: int) -> float:
    return focal_px * FULL_FRAME_DIAG_MM / math.hypot(width, height)


def vertical_fov_deg(focal_px: float, height: int) -> float:
    return math.degrees(2.0 * math.atan(0.5 * height / focal_px))


def focal_from_exif(exif: dict[str, float], width: int, height: int) -> FocalChoice | None:
    """The focal (pixels, for the image as displayed: width x height) from EXIF tags, or None."""
    def plausible(px: float) -> bool:
        lo, hi = PLAUSIBLE_MM_35
        return math.isfinite(px) and lo <= mm_from_focal(px, width, height) <= hi

    f35 = exif.get("FocalLengthIn35mmFilm")
    if f35:
        px = focal_from_mm(f35, width, height)
        if plausible(px):
            return FocalChoice(px, "exif:FocalLengthIn35mmFilm")
    f_mm, res, unit = exif.get("FocalLength"), exif.get("FocalPlaneXResolution"), exif.get("FocalPlaneResolutionUnit", 2)
    if f_mm and res and int(unit) in _UNIT_MM:
        px = f_mm * res / _UNIT_MM[int(unit)]  # sensor pixels per mm along x
        full = exif.get("PixelXDimension")  # the resolution those sensor pixels refer to
        stored_long = max(width, height)
        if full and max(full, exif.get("PixelYDimension", 0)) > 0:
            px *= stored_long / max(full, exif.get("PixelYDimension", 0))
        if plausible(px):
            return FocalChoice(px, "exif:FocalLength")
    return None


def choose_focal(width: int, height: int, exif: dict[str, float] | None = None, focal_px: float | None = None,
                 focal_mm: float | None = None) -> FocalChoice:
    if focal_px is not None:
        return FocalChoice(float(focal_px), "given")
    if focal_mm is not None:
        return FocalChoice(focal_from_mm(focal_mm, width, height), "user")
    found = focal_from_exif(exif or {}, width, height)
    return found if found is not None else FocalChoice(None, "estimated")
