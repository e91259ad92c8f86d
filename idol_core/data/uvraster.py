"""Rasterise a mesh's UV layout into a texture grid (numpy only).

Every covered texel gets the face it lies in and its barycentric coordinates, so any
per-vertex quantity (rest positions, skinning weights, region labels) can be looked up per
texel: that is how the synthetic garments are painted in UV space from 3-D rules.

Texel (row i, column j) of an S x S texture covers u in [j, j+1] / S and v in
[S-1-i, S-i] / S (row 0 at the top is v = 1, as image files store it; Blender's images
store row 0 at the bottom, the Blender side flips).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass
class UVRaster:
    size: int  # S: the texture is S x S
    rows: np.ndarray  # [N] int row of each covered texel (row 0 = top = v 1)
    cols: np.ndarray  # [N] int column
    face: np.ndarray  # [N] int face index
    bary: np.ndarray  # [N, 3] float32 barycentric weights of the face's corners

    @property
    def coverage(self) -> np.ndarray:
        """[S, S] bool: texels inside some UV triangle."""
        m = np.zeros((self.size, self.size), bool)
        m[self.rows, self.cols] = True
        return m

    def interpolate(self, per_vertex: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """[V, C] per-vertex values (indexed by `faces` [F, 3]) -> [N, C] per covered texel."""
        corners = per_vertex[faces[self.face]]  # [N, 3, C]
        return np.einsum("nk,nkc->nc", self.bary, corners)

    def to_image(self, values: np.ndarray, fill: float | np.ndarray = 0.0, dilation: int = 0) -> np.ndarray:
        """[N, C] per-texel values -> [S, S, C] image (uncovered texels = fill). dilation > 0
        also copies each covered texel's value into the uncovered texels up to that many texels
        away (so bilinear / mip lookups near UV seams do not pick up the fill)."""
        values = np.asarray(values)
        out = np.empty((self.size, self.size, values.shape[1]), values.dtype)
        out[...] = fill
        out[self.rows, self.cols] = values
        if dilation > 0:
            dst, src = self.dilation_map(dilation)
            out.reshape(-1, values.shape[1])[dst] = values[src]
        return out

    def dilation_map(self, iterations: int) -> tuple[np.ndarray, np.ndarray]:
        """(flat indices of uncovered texels within `iterations` texels of a covered one, the
        covered texel (index into rows / cols) each copies from). Memoised."""
        cache = self.__dict__.setdefault("_dilation", {})
        if iterations not in cache:
            cache[iterations] = _dilation_map(self, iterations)
        return cache[iterations]


def rasterize_uv(uv: np.ndarray, faces_uv: np.ndarray, size: int) -> UVRaster:
    """uv [T, 2] (v up, [0, 1]), faces_uv [F, 3] -> the texels whose centres lie inside each UV
    triangle (the first face wins where triangles overlap). Vectorised over all candidate texels
    of all triangles' bounding boxes."""
    uv = np.asarray(uv, np.float64)
    faces_uv = np.asarray(faces_uv, np.int64)
    s = int(size)
    # texel coordinates: x = u * S, y = (1 - v) * S; texel centres at integer + 0.5
    p = np.stack([uv[:, 0] * s, (1.0 - uv[:, 1]) * s], -1)
    tri = p[faces_uv]  # [F, 3, 2]
    lo = np.clip(np.floor(tri.min(1) - 0.5).astype(np.int64), 0, s - 1)
    hi = np.clip(np.ceil(tri.max(1) - 0.5).astype(np.int64), 0, s - 1)
    w = hi[:, 0] - lo[:, 0] + 1
    h = hi[:, 1] - lo[:, 1] + 1
    counts = w * h
    f = np.repeat(np.arange(len(faces_uv)), counts)
    start = np.repeat(np.cumsum(counts) - counts, counts)
    k = np.arange(counts.sum()) - start
    cx = lo[f, 0] + k % w[f]
    cy = lo[f, 1] + k // w[f]
    px, py = cx + 0.5, cy + 0.5
    a, b, c = tri[f, 0], tri[f, 1], tri[f, 2]
    v0x, v0y = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    v1x, v1y = c[:, 0] - a[:, 0], c[:, 1] - a[:, 1]
    v2x, v2y = px - a[:, 0], py - a[:, 1]
    den = v0x * v1y - v1x * v0y
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    l1 = (v2x * v1y - v1x * v2y) / den
    l2 = (v0x * v2y - v2x * v0y) / den
    l0 = 1.0 - l1 - l2
    eps = -1e-9
    inside = ok & (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
    f, cx, cy = f[inside], cx[inside], cy[inside]
    bary = np.stack([l0[inside], l1[inside], l2[inside]], -1)
    flat = cy * s + cx
    flat_u, first = np.unique(flat, return_index=True)
    return UVRaster(size=s, rows=(flat_u // s).astype(np.int64), cols=(flat_u % s).astype(np.int64),
                    face=f[first], bary=np.clip(bary[first], 0.0, 1.0).astype(np.float32))


@lru_cache(maxsize=4)
def _cached(key: tuple, uv_bytes: bytes, fuv_bytes: bytes, t: int, size: int) -> UVRaster:
    uv = np.frombuffer(uv_bytes, np.float64).reshape(t, 2)
    fuv = np.frombuffer(fuv_bytes, np.int64).reshape(-1, 3)
    return rasterize_uv(uv, fuv, size)


def rasterize_uv_cached(uv: np.ndarray, faces_uv: np.ndarray, size: int) -> UVRaster:
    """rasterize_uv, memoised on the layout's bytes (a dataset run paints many subjects on one body)."""
    uv = np.ascontiguousarray(uv, np.float64)
    fuv = np.ascontiguousarray(faces_uv, np.int64)
    return _cached((uv.shape, fuv.shape), uv.tobytes(), fuv.tobytes(), uv.shape[0], int(size))


def _dilation_map(r: UVRaster, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    s = r.size
    src = np.full((s, s), -1, np.int64)
    src[r.rows, r.cols] = np.arange(len(r.rows))
    for _ in range(int(iterations)):
        grown = src.copy()
        for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)):
            sh = np.full_like(src, -1)
            ys = slice(max(dy, 0), s + min(dy, 0))
            yd = slice(max(-dy, 0), s + min(-dy, 0))
            xs = slice(max(dx, 0), s + min(dx, 0))
            xd = slice(max(-dx, 0), s + min(-dx, 0))
            sh[yd, xd] = src[ys, xs]
            take = (grown < 0) & (sh >= 0)
            grown[take] = sh[take]
        src = grown
    covered = np.zeros((s, s), bool)
    covered[r.rows, r.cols] = True
    dst = np.flatnonzero((src.reshape(-1) >= 0) & ~covered.reshape(-1))
    return dst, src.reshape(-1)[dst]
