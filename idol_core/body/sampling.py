"""Surface points sampled by UV: a jittered regular grid over the body's UV map, each
grid point inside a UV triangle becomes a surface point (host face + barycentric
coordinates). Density follows the UV layout, as IDOL's UV-space Gaussians do."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import BodyModelData


@dataclass
class SurfaceSamples:
    face: np.ndarray  # [N] int64 host face
    bary: np.ndarray  # [N, 3] barycentric coordinates in the host face (sum 1, >= 0)
    uv: np.ndarray  # [N, 2] UV coordinate of each point

    def __len__(self) -> int:
        return len(self.face)

    def points(self, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """vertices [..., V, 3] -> surface points [..., N, 3]."""
        tri = vertices[..., faces[self.face], :]  # [..., N, 3, 3]
        return np.einsum("...nkc,nk->...nc", tri, self.bary)

    def interpolate(self, per_vertex: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Barycentric interpolation of any per-vertex array [V, C] -> [N, C]."""
        return np.einsum("nkc,nk->nc", per_vertex[faces[self.face]], self.bary)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals [V, 3] of a mesh (verts [V, 3], faces [F, 3])."""
    v = np.asarray(verts, np.float64)
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _rasterize_uv(uv_tri: np.ndarray, res: int, jitter: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each UV triangle [F, 3, 2] find the jittered grid points inside it.
    Returns (face [M], bary [M, 3], uv [M, 2]); a grid point is claimed once."""
    lo = np.clip(np.floor(uv_tri.min(1) * res).astype(np.int64), 0, res - 1)
    hi = np.clip(np.floor(uv_tri.max(1) * res).astype(np.int64), 0, res - 1)
    nx, ny = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
    counts = nx * ny
    face = np.repeat(np.arange(len(uv_tri)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    ix = lo[face, 0] + local % nx[face]
    iy = lo[face, 1] + local // nx[face]
    cell = iy * res + ix
    p = (np.stack([ix, iy], -1) + jitter[cell]) / res  # [M, 2]
    a, b, c = uv_tri[face, 0], uv_tri[face, 1], uv_tri[face, 2]
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    ok = np.abs(den) > 1e-14
    den = np.where(ok, den, 1.0)
    w1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    w2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    w0 = 1.0 - w1 - w2
    inside = ok & (w0 >= -1e-9) & (w1 >= -1e-9) & (w2 >= -1e-9)
    face, cell, p = face[inside], cell[inside], p[inside]
    bary = np.clip(np.stack([w0, w1, w2], -1)[inside], 0.0, 1.0)
    bary /= bary.sum(1, keepdims=True)
    _, first = np.unique(cell, return_index=True)  # points on shared edges: keep one
    return face[first], bary[first], p[first]


def sample_surface_by_uv(body: BodyModelData, n: int, seed: int = 0) -> SurfaceSamples:
    """Exactly n surface points, deterministic for (body, n, seed)."""
    if n <= 0:
        raise ValueError(f"number of points must be positive, got {n}")
    rng = np.random.default_rng(seed)
    uv_tri = body.uv[body.faces_uv]  # [F, 3, 2]
    e1, e2 = uv_tri[:, 1] - uv_tri[:, 0], uv_tri[:, 2] - uv_tri[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()  # (np.cross of 2-vectors: deprecated in numpy 2)
    res = max(8, int(np.ceil(np.sqrt(n / max(uv_area, 1e-9)) * 1.05)))
    for _ in range(8):
        jitter = rng.random((res * res, 2))
        face, bary, uv = _rasterize_uv(uv_tri, res, jitter)
        if len(face) >= n:
            keep = np.sort(rng.choice(len(face), n, replace=False))
            return SurfaceSamples(face=face[keep].astype(np.int64), bary=bary[keep], uv=uv[keep])
        res = int(np.ceil(res * np.sqrt(n / max(len(face), 1)) * 1.05)) + 1
    raise RuntimeError(f"could not place {n} points on the UV map of '{body.name}'")
