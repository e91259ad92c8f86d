"""Contact sheets: a grid of images (numpy), for people to look at a subject or a dataset."""
from __future__ import annotations

from typing import Sequence

import numpy as np


def _fit(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Nearest/box resize of [H, W, 3] into exactly h x w (aspect kept, padded white)."""
    ih, iw = img.shape[:2]
    s = min(h / ih, w / iw)
    nh, nw = max(1, int(round(ih * s))), max(1, int(round(iw * s)))
    if s < 1:  # box filter by an integer factor first, then nearest
        f = int(1 / s)
        if f > 1:
            img = img[: ih // f * f, : iw // f * f].reshape(ih // f, f, iw // f, f, -1).mean((1, 3))
            ih, iw = img.shape[:2]
    ys = np.minimum((np.arange(nh) + 0.5) * ih / nh, ih - 1).astype(int)
    xs = np.minimum((np.arange(nw) + 0.5) * iw / nw, iw - 1).astype(int)
    out = np.ones((h, w, 3), np.float32)
    y0, x0 = (h - nh) // 2, (w - nw) // 2
    out[y0:y0 + nh, x0:x0 + nw] = img[ys][:, xs, :3]
    return out


def grid(images: Sequence[np.ndarray], cols: int, cell: tuple[int, int] | None = None, gap: int = 2,
         frame: Sequence[int] = (), frame_colour=(0.85, 0.2, 0.2)) -> np.ndarray:
    """Images [H, W, 3] in [0, 1] -> one [rows * h, cols * w, 3] sheet (white gaps); cells listed
    in `frame` get a coloured border (e.g. the reference / front view)."""
    if not images:
        raise ValueError("grid needs at least one image")
    h, w = cell or images[0].shape[:2]
    rows = (len(images) + cols - 1) // cols
    sheet = np.ones((rows * (h + gap) + gap, cols * (w + gap) + gap, 3), np.float32)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        y, x = gap + r * (h + gap), gap + c * (w + gap)
        sheet[y:y + h, x:x + w] = _fit(np.asarray(im, np.float32), h, w)
        if i in frame:
            b = max(1, h // 100)
            col = np.asarray(frame_colour, np.float32)
            sheet[y:y + b, x:x + w] = col
            sheet[y + h - b:y + h, x:x + w] = col
            sheet[y:y + h, x:x + b] = col
            sheet[y:y + h, x + w - b:x + w] = col
    return sheet


def subject_sheet(reference: np.ndarray, views: Sequence[np.ndarray], cols: int = 9) -> np.ndarray:
    """The reference (framed) followed by all ring views, in rows of `cols`."""
    return grid([reference, *views], cols, frame=(0,))
