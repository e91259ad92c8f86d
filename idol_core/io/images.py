"""Image files via OpenImageIO: read anything OIIO reads into float32 RGB [H, W, 3] in [0, 1]
(plus alpha [H, W] when present), with the EXIF orientation applied; write PNG/JPG/EXR
atomically (temporary file + rename).

Colour: 8/16-bit files are taken as sRGB-encoded; linear files (EXR, HDR, anything whose
`oiio:ColorSpace` says linear) are converted to sRGB and clipped to [0, 1]. Colours are
returned un-premultiplied (straight alpha).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ImageError
from .atomic import atomic_path

DEFAULT_MAX_MEGAPIXELS: float = 50.0  # refuse larger inputs unless the caller raises the limit
MAX_MEGAPIXELS_ENV = "IDOL_MAX_IMAGE_MEGAPIXELS"
WORK_MEGAPIXELS: float = 4.0  # reconstruct / fit work on photos downscaled to this (more adds nothing, costs memory)
_LINEAR_FORMATS = ("openexr", "hdr", "pfm")


@dataclass
class LoadedImage:
    rgb: np.ndarray  # [H, W, 3] float32 in [0, 1], sRGB, row 0 at the top, orientation applied
    alpha: np.ndarray | None  # [H, W] float32 in [0, 1] or None
    path: str = ""
    orientation: int = 1  # the EXIF orientation that was applied (1 = none)
    meta: dict = field(default_factory=dict)  # format, original size, colour space

    @property
    def height(self) -> int:
        return self.rgb.shape[0]

    @property
    def width(self) -> int:
        return self.rgb.shape[1]


def max_megapixels() -> float:
    try:
        return float(os.environ.get(MAX_MEGAPIXELS_ENV, DEFAULT_MAX_MEGAPIXELS))
    except ValueError:
        return DEFAULT_MAX_MEGAPIXELS


def apply_orientation(img: np.ndarray, orientation: int) -> np.ndarray:
    """Turn a stored [H, W, ...] array into its display orientation (EXIF tag values 1..8)."""
    o = int(orientation)
    if o == 2:
        return img[:, ::-1]
    if o == 3:
        return img[::-1, ::-1]
    if o == 4:
        return img[::-1]
    if o == 5:  # transpose
        return np.swapaxes(img, 0, 1)
    if o == 6:  # rotate 90 clockwise
        return np.rot90(img, k=-1)
    if o == 7:  # transverse
        return np.swapaxes(img[::-1, ::-1], 0, 1)
    if o == 8:  # rotate 90 counter-clockwise
        return np.rot90(img, k=1)
    return img


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, None)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))


def _is_linear(spec, fmt_name: str) -> bool:
    cs = spec.get_string_attribute("oiio:ColorSpace", "").lower()
    if cs:
        return cs.startswith("lin") or cs in ("scene_linear", "acescg", "aces2065-1")
    return fmt_name in _LINEAR_FORMATS


# EXIF tags that tell the camera's focal length (fit/camera.py turns them into pixels).
EXIF_CAMERA_TAGS = ("FocalLengthIn35mmFilm", "FocalLength", "FocalPlaneXResolution", "FocalPlaneYResolution",
                    "FocalPlaneResolutionUnit", "PixelXDimension", "PixelYDimension")


def _exif_camera(spec) -> dict[str, float]:
    """The camera tags of EXIF EXIF_CAMERA_TAGS that are present, finite and positive."""
    out = {}
    for tag in EXIF_CAMERA_TAGS:
        value = spec.getattribute(f"Exif:{tag}")
        if isinstance(value, (tuple, list)):
            value = value[0] if value else None
        try:
            value = float(value)
        except (TypeError, ValueError):
            continue
        if np.isfinite(value) and value > 0:
            out[tag] = value
    return out


def read_image(path: str | os.PathLike, max_mp: float | None = None, work_mp: float | None = None) -> LoadedImage:
    """Read an image file. Raises ImageError (one line) for missing, corrupt, non-image or
    too large (> max_mp megapixels; default DEFAULT_MAX_MEGAPIXELS or $IDOL_MAX_IMAGE_MEGAPIXELS) files.
    work_mp: images over this many megapixels are returned downscaled to it (area filter,
    meta["downscaled_from"] = the stored size); 8-bit files are decoded as 8-bit and converted
    once, so a large (or hostile: a few kB of PNG for 50 MP) image costs little memory."""
    import OpenImageIO as oiio

    p = Path(path)
    if not p.exists():
        raise ImageError(f"image not found: {p}")
    if not p.is_file():
        raise ImageError(f"not a file: {p}")
    if p.stat().st_size == 0:
        raise ImageError(f"empty file: {p}")
    limit = max_megapixels() if max_mp is None else float(max_mp)
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # give straight alpha where the format stores it so
    inp = oiio.ImageInput.open(str(p), config)
    if inp is None:
        msg = oiio.geterror().strip().splitlines()
        raise ImageError(f"cannot read {p.name} as an image ({msg[0] if msg else 'unknown format'})")
    try:
        spec = inp.spec()
        w, h, nch = spec.width, spec.height, spec.nchannels
        if w <= 0 or h <= 0 or nch <= 0:
            raise ImageError(f"{p.name}: empty image ({w}x{h}, {nch} channels)")
        if w * h > limit * 1e6:
            raise ImageError(
                f"{p.name} is {w}x{h} = {w * h / 1e6:.1f} megapixels, over the {limit:g} MP limit "
                f"(downscale it or set {MAX_MEGAPIXELS_ENV})"
            )
        fmt_name = inp.format_name()
        eight_bit = spec.format == oiio.TypeDesc(oiio.UINT8)  # decoded as bytes (4x less memory than float)
        data = inp.read_image(0, 0, 0, nch, oiio.UINT8 if eight_bit else oiio.FLOAT)
        if data is None or inp.has_error:
            msg = inp.geterror().strip().splitlines()
            raise ImageError(f"{p.name}: corrupt or truncated image ({msg[0] if msg else 'read failed'})")
        orientation = spec.get_int_attribute("Orientation", 1)
        unassociated = spec.get_int_attribute("oiio:UnassociatedAlpha", 0) == 1
        alpha_idx = spec.alpha_channel
        names = [n.upper() for n in spec.channelnames]
        linear = _is_linear(spec, fmt_name)
        exif = _exif_camera(spec)
    finally:
        inp.close()

    data = np.asarray(data).reshape(h, w, nch)
    meta_extra = {}
    if work_mp is not None and w * h > work_mp * 1e6:
        import cv2

        k = (work_mp * 1e6 / (w * h)) ** 0.5
        size = (max(1, int(w * k)), max(1, int(h * k)))
        data = cv2.resize(np.ascontiguousarray(data), size, interpolation=cv2.INTER_AREA).reshape(size[1], size[0], nch)
        meta_extra["downscaled_from"] = (w, h)
    if eight_bit:
        data = np.divide(data, np.float32(255.0), dtype=np.float32)
    else:
        data = np.nan_to_num(np.asarray(data, dtype=np.float32), nan=0.0, posinf=1.0, neginf=0.0, copy=False)
    if alpha_idx < 0 and nch in (2, 4):
        alpha_idx = nch - 1
    alpha = data[..., alpha_idx].copy() if 0 <= alpha_idx < nch else None
    colour = [i for i in range(nch) if i != alpha_idx]
    if all(c in names for c in "RGB"):
        colour = [names.index(c) for c in "RGB"]
    if colour[:3] == [0, 1, 2] and nch == 3:
        rgb = data  # already RGB: no copy
    else:
        rgb = data[..., colour[:3]] if len(colour) >= 3 else np.repeat(data[..., colour[:1]], 3, axis=-1)
    del data
    if alpha is not None:
        alpha = np.clip(alpha, 0.0, 1.0)
        if not unassociated:  # premultiplied storage (EXR, most TIFFs): un-premultiply
            rgb = np.where(alpha[..., None] > 1e-6, rgb / np.maximum(alpha[..., None], 1e-6), 0.0)
    if linear:
        rgb = linear_to_srgb(rgb)
    rgb = np.ascontiguousarray(apply_orientation(np.clip(rgb, 0.0, 1.0, out=rgb if rgb.dtype == np.float32 else None),
                                                 orientation), dtype=np.float32)
    if alpha is not None:
        alpha = np.ascontiguousarray(apply_orientation(alpha, orientation), dtype=np.float32)
        if alpha.min() >= 1.0 - 1e-6:
            alpha = None  # an all-opaque alpha carries no information
    meta = {"format": fmt_name, "stored_size": (w, h), "linear_source": linear, "exif_camera": exif, **meta_extra}
    return LoadedImage(rgb=rgb, alpha=alpha, path=str(p), orientation=orientation, meta=meta)


def as_rgb(image: np.ndarray) -> np.ndarray:
    """Any [H, W], [H, W, 1|3|4] uint8/uint16/float array -> float32 RGB [H, W, 3] in [0, 1]."""
    a = np.asarray(image)
    if a.dtype == np.uint8:
        a = a.astype(np.float32) / 255.0
    elif a.dtype == np.uint16:
        a = a.astype(np.float32) / 65535.0
    else:
        a = a.astype(np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or min(a.shape[:2]) < 1:
        raise ImageError(f"expected an [H, W, 3] image array, got shape {tuple(np.shape(image))}")
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.clip(a[..., :3], 0.0, 1.0)


def to_uint8(img: np.ndarray) -> np.ndarray:
    return (np.clip(np.asarray(img, dtype=np.float32), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_image(path: str | os.PathLike, rgb: np.ndarray, alpha: np.ndarray | None = None, quality: int = 95) -> Path:
    """Write float RGB [H, W, 3] in [0, 1] (+ optional straight alpha [H, W]) atomically.
    The format follows the extension (.png, .jpg/.jpeg, .exr, .tif, .webp...). JPEG drops alpha.
    EXR is written linear (sRGB decoded)."""
    import OpenImageIO as oiio

    p = Path(path)
    ext = p.suffix.lower()
    rgb = as_rgb(rgb)
    h, w = rgb.shape[:2]
    if ext in (".jpg", ".jpeg"):
        alpha = None
    float_out = ext in (".exr", ".hdr")
    pix = srgb_to_linear(rgb) if float_out else rgb
    if alpha is not None:
        alpha = np.clip(np.asarray(alpha, dtype=np.float32).reshape(h, w), 0.0, 1.0)
        pix = pix * alpha[..., None] if float_out else pix  # EXR stores premultiplied colour
        pix = np.concatenate([pix, alpha[..., None]], axis=-1)
    nch = pix.shape[2]
    spec = oiio.ImageSpec(w, h, nch, oiio.HALF if float_out else oiio.UINT8)
    if alpha is not None:
        spec.channelnames = ("R", "G", "B", "A")
        spec.alpha_channel = 3
        if not float_out:
            spec.attribute("oiio:UnassociatedAlpha", 1)  # our colours are straight, store them as they are
    if ext in (".jpg", ".jpeg", ".webp"):
        spec.attribute("Compression", f"jpeg:{int(quality)}" if ext != ".webp" else f"webp:{int(quality)}")
    with atomic_path(p, suffix=ext) as tmp_path:
        tmp = str(tmp_path)
        out = oiio.ImageOutput.create(tmp)
        if out is None:
            raise ImageError(f"cannot write {ext or 'extension-less'} images ({oiio.geterror().strip()})")
        ok = out.open(tmp, spec)
        ok = ok and out.write_image(np.ascontiguousarray(pix if float_out else to_uint8(pix)))
        err = out.geterror() if not ok else ""
        out.close()
        if not ok:
            raise ImageError(f"writing {p.name} failed: {err.strip()}")
    return p
