"""Pictures of training and eval: the loss curve (from log.jsonl) and the eval grid."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence, Union

import numpy as np


def read_log(path: Union[str, Path]) -> list[dict]:
    """log.jsonl -> records; a resumed run's repeated steps keep their latest record."""
    by_step: dict[int, dict] = {}
    for line in Path(path).read_text().splitlines():
        if line.strip():
            try:
                r = json.loads(line)
            except ValueError:  # a line cut by a kill
                continue
            by_step[int(r["step"])] = r
    return [by_step[k] for k in sorted(by_step)]


def plot_losses(log_path: Union[str, Path], out_png: Union[str, Path], smooth: int = 20) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = read_log(log_path)
    keys = [k for k in ("total", "mse", "lpips", "offset", "ssim") if any(k in r for r in recs)]
    fig, axes = plt.subplots(1, len(keys) + 1, figsize=(3.2 * (len(keys) + 1), 2.8))
    for ax, k in zip(axes, keys):
        pts = [(r["step"], r[k]) for r in recs if k in r]
        s, v = np.array(pts).T if pts else (np.zeros(0), np.zeros(0))
        ax.plot(s, v, lw=0.5, alpha=0.4, color="C0")
        if len(v) >= smooth:
            kern = np.ones(smooth) / smooth
            ax.plot(s[smooth - 1:], np.convolve(v, kern, mode="valid"), lw=1.5, color="C1")
        ax.set_title(k)
        ax.set_xlabel("step")
        if k != "offset":
            ax.set_yscale("log")
    ax = axes[-1]
    ax.plot([r["step"] for r in recs], [r["lr"] for r in recs], color="C2")
    ax.set_title("learning rate")
    ax.set_xlabel("step")
    fig.tight_layout()
    out_png = Path(out_png)
    tmp = out_png.with_name(f".{out_png.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out_png)
    return out_png


def grid_image(rows: Sequence[Sequence[np.ndarray]], gap: int = 4) -> np.ndarray:
    """rows of [H, W, 3] float tiles (each row may differ in count; tiles share one size) ->
    one image on white."""
    h, w = rows[0][0].shape[:2]
    ncol = max(len(r) for r in rows)
    out = np.ones((len(rows) * (h + gap) - gap, ncol * (w + gap) - gap, 3), np.float32)
    for i, r in enumerate(rows):
        for j, t in enumerate(r):
            out[i * (h + gap):i * (h + gap) + h, j * (w + gap):j * (w + gap) + w] = np.clip(t[:h, :w, :3], 0, 1)
    return out


def label_grid(img: np.ndarray, col_labels: Sequence[str], row_labels: Sequence[str], tile_w: int, tile_h: int,
               gap: int = 4, out_path: Union[str, Path, None] = None, dpi: int = 100) -> None:
    """Save `img` with column / row captions (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hh, ww = img.shape[:2]
    fig = plt.figure(figsize=((ww + 90) / dpi, (hh + 30) / dpi), dpi=dpi)
    ax = fig.add_axes([90 / (ww + 90), 0, ww / (ww + 90), hh / (hh + 30)])
    ax.imshow(img, interpolation="nearest")
    ax.set_axis_off()
    for j, t in enumerate(col_labels):
        fig.text((90 + j * (tile_w + gap) + tile_w / 2) / (ww + 90), 1 - 15 / (hh + 30), t, ha="center",
                 va="center", fontsize=7)
    for i, t in enumerate(row_labels):
        fig.text(2 / (ww + 90), 1 - (30 + i * (tile_h + gap) + tile_h / 2) / (hh + 30), t, ha="left",
                 va="center", fontsize=7)
    fig.savefig(out_path, dpi=dpi)
    plt.close(fig)
