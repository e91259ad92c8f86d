"""Clothing and hair layer (SMPL+D): a per-vertex outward offset d_v >= 0 along the vertex
normals of the fitted body, fitted to the person mask AFTER the body (whose parameters stay
exactly as `fit_smplify` left them).

The naked body should lie inside the mask (loose clothes and hair are mask it must not fill,
docs/FIT.md); the clothed surface should match it, so both halves of the silhouette chamfer
(silhouette.py) apply at full strength: clothed vertices outside the mask pay their distance,
mask boundary pixels pay the distance to the nearest clothed vertex (with a long Geman-McClure
scale). Priors: a mesh-Laplacian smoothness term on d, small L2 and L1 magnitude terms (the L1
keeps d at exactly 0 where only pixel-level pulls act), a cap (0.15 m) and a per-vertex damping factor that is 0 on the hands and the face (skin is visible there;
the scalp, where hair is, is free).

Parameterisation: d = damp * min(S^k x, cap) with x >= 0 (projected Adam) and S the mesh's
neighbour-averaging operator, so every step moves a smooth patch, not single vertices.

The offsets are scalars: the fit applies them along the posed (photo) body's vertex normals;
`reconstruct` applies them (less a 2 cm margin, avatar/photo.py) along the canonical
template's vertex normals.
"""
from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..body import joints as J
from ..body.model import BodyModelData
from ..body.sampling import vertex_normals
from . import render
from .silhouette import SilhouetteTarget


@dataclass
class ClothingConfig:
    iters: int = 30  # Adam steps
    lr: float = 0.005  # metres per step (Adam, cosine decay)
    cap: float = 0.15  # metres: no offset beyond this
    smooth_steps: int = 6  # k in d = S^k x
    w_outside: float = 2.0  # clothed vertices outside the mask
    w_cover: float = 1.0  # mask boundary pixels far from the clothed surface
    cover_sigma: float = 0.08  # Geman-McClure scale of the coverage distances, fraction of person size
    w_laplacian: float = 0.05  # |d - S d|^2 relative to (1 cm)^2
    w_magnitude: float = 0.02  # |d|^2 relative to (10 cm)^2
    w_sparse: float = 0.05  # |d| relative to 1 cm: small pulls (sampling gaps, pixels) leave d at 0
    sil_grid: int = 256  # long side of the mask distance-transform grid (as the body fit)
    grazing: float = 0.5  # silhouette terms on vertices whose normal is this close to perpendicular to the view (|cos|)
    max_points: int = 3000  # ... at most this many of them (evenly spaced)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def damping(body: BodyModelData) -> np.ndarray:
    """[V] in [0, 1]: 0 on the hands (hand + wrist skinning weight) and on the face (the head's
    front, below the brows), 1 elsewhere, smooth in between."""
    w = np.asarray(body.lbs_weights, np.float64)
    ji = J.JOINT_INDEX
    hand = w[:, list(J.HAND_JOINTS) + [ji["left_wrist"], ji["right_wrist"]]].sum(1)
    head = w[:, [ji[n] for n in ("head", "jaw", "left_eye_smplhf", "right_eye_smplhf")]].sum(1)
    v = np.asarray(body.v_template, np.float64)
    jt = np.asarray(body.j_regressor, np.float64) @ v
    hj = jt[ji["head"]]
    brow = 0.5 * (jt[ji["left_eye_smplhf"]][1] + jt[ji["right_eye_smplhf"]][1]) + 0.03
    if not (0.0 < brow - hj[1] < 0.2):  # a body without sensible eye joints
        brow = hj[1] + 0.07
    front = _smoothstep((v[:, 2] - (hj[2] + 0.02)) / 0.03)
    below = _smoothstep((brow - v[:, 1]) / 0.02)
    face = _smoothstep(head / 0.8) * front * below
    return np.clip(1.0 - _smoothstep(hand / 0.8) - face, 0.0, 1.0)


class ClothingBody:
    """Per body model: the mesh smoothing operator and the damping factor (torch)."""

    def __init__(self, body: BodyModelData):
        import scipy.sparse as sp

        self.data = body
        f = np.asarray(body.faces, np.int64)
        n = body.num_vertices
        i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
        j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
        a = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
        a.data[:] = 1.0
        deg = np.asarray(a.sum(1)).ravel()
        s = (0.5 * sp.eye(n) + 0.5 * sp.diags(1.0 / np.maximum(deg, 1.0)) @ a).tocoo()
        self.smooth = s.tocsr().astype(np.float32)
        self.smooth_t = s.T.tocsr().astype(np.float32)
        self.damp = torch.tensor(damping(body), dtype=torch.float32)

    def offsets(self, x: Tensor, steps: int, cap: float) -> Tensor:
        """Free parameter x [V] (>= 0) -> offsets d [V] (metres)."""
        return self.damp * torch.clamp(_Smooth.apply(x, self, steps), max=cap)

    def laplacian(self, d: Tensor) -> Tensor:
        return d - _Smooth.apply(d, self, 1)


class _Smooth(torch.autograd.Function):
    """S^k x with scipy's sparse products (torch's sparse backward is ~30x slower here)."""

    @staticmethod
    def forward(ctx, x: Tensor, cb: "ClothingBody", steps: int) -> Tensor:
        ctx.cb, ctx.steps = cb, steps
        y = x.detach().numpy()
        for _ in range(steps):
            y = cb.smooth @ y
        return torch.from_numpy(np.ascontiguousarray(y, np.float32))

    @staticmethod
    def backward(ctx, g: Tensor):
        y = g.detach().numpy()
        for _ in range(ctx.steps):
            y = ctx.cb.smooth_t @ y
        return torch.from_numpy(np.ascontiguousarray(y, np.float32)), None, None


_CACHE: dict[int, tuple[weakref.ref, ClothingBody]] = {}


def clothing_body(body: BodyModelData) -> ClothingBody:
    hit = _CACHE.get(id(body))
    if hit is not None and hit[0]() is body:
        return hit[1]
    cb = ClothingBody(body)
    _CACHE[id(body)] = (weakref.ref(body), cb)
    return cb


def _gm(r2: Tensor, sigma: float) -> Tensor:
    s2 = sigma * sigma
    return s2 * r2 / (r2 + s2)


def fit_clothing(body: BodyModelData, verts: np.ndarray, k: np.ndarray, r: np.ndarray, t: np.ndarray,
                 mask: np.ndarray, config: ClothingConfig | None = None) -> tuple[np.ndarray, dict]:
    """Offsets [V] (metres, >= 0, along the normals of `verts`) for the posed body verts [V, 3]
    (world) seen by the camera (K [3, 3], world-to-camera R [3, 3], t [3]) against the person
    mask [H, W]. Returns (offsets, info: losses and seconds)."""
    return _fit(body, [(verts, k, r, t, mask)], config or ClothingConfig())


def fit_clothing_views(body: BodyModelData, views: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                       config: ClothingConfig | None = None) -> tuple[np.ndarray, dict]:
    """One clothing layer for several photos of one person (fit/multi.py): views = per photo
    (verts [V, 3] posed as in it, K, R, t, mask), as fit_clothing's arguments; the silhouette
    terms of every photo are summed (the priors once). Returns (offsets [V], info)."""
    return _fit(body, views, config or ClothingConfig())


def _view_term(body, cb, verts, k, r, t, mask, cfg: ClothingConfig):
    """The silhouette terms of one photo as a function of the offsets d [V] (None: no person)."""
    hard = np.asarray(mask) > 0.5
    rows, cols = np.nonzero(hard.any(1))[0], np.nonzero(hard.any(0))[0]
    if cols.size == 0:
        return None
    person_px = float(max(rows[-1] - rows[0], cols[-1] - cols[0], 8))
    target = SilhouetteTarget(mask, cfg.sil_grid)
    r_, t_ = np.asarray(r, np.float64), np.asarray(t, np.float64)
    cam_np = np.asarray(verts, np.float64) @ r_.T + t_
    n_np = vertex_normals(verts, body.faces) @ r_.T
    # only vertices near the silhouette's rim can move it: normal roughly perpendicular to the view ray
    cos = np.abs((n_np * cam_np).sum(1)) / np.maximum(np.linalg.norm(cam_np, axis=1), 1e-9)
    sel = np.nonzero((cos < cfg.grazing) & (cam_np[:, 2] > 1e-3))[0]
    if sel.size > cfg.max_points:
        sel = sel[np.linspace(0, sel.size - 1, cfg.max_points).astype(np.int64)]
    sel_t = torch.as_tensor(sel)
    cam = torch.tensor(cam_np[sel], dtype=torch.float32)
    ncam = torch.tensor(n_np[sel], dtype=torch.float32)
    fx, fy, cx, cy = float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])
    nb = max(int(target.boundary.shape[0]), 1)

    def term(d: Tensor) -> tuple[Tensor, Tensor]:
        uv = render.project_t(cam + d[sel_t, None] * ncam, torch.tensor(fx), torch.tensor(fy), cx, cy)
        outside, cover = target.distances(uv)
        e_out = cfg.w_outside * ((outside / person_px) ** 2).sum() / nb / 1e-4
        e_cov = cfg.w_cover * _gm((cover / person_px) ** 2, cfg.cover_sigma).sum() / nb / 1e-4
        return e_out, e_cov

    return term


def _fit(body, views, cfg: ClothingConfig) -> tuple[np.ndarray, dict]:
    t0 = time.perf_counter()
    cb = clothing_body(body)
    view_terms = [] if cfg.iters <= 0 else [_view_term(body, cb, *v, cfg) for v in views]
    view_terms = [f for f in view_terms if f is not None]
    if not view_terms:
        return np.zeros(body.num_vertices), {"seconds": 0.0}
    x = torch.zeros(body.num_vertices, requires_grad=True)
    m1 = torch.zeros_like(x)
    m2 = torch.zeros_like(x)
    terms = {}
    for it in range(cfg.iters):
        x.grad = None
        d = cb.offsets(x, cfg.smooth_steps, cfg.cap)
        e_out = e_cov = None
        for f in view_terms:
            o, c = f(d)
            e_out, e_cov = (o, c) if e_out is None else (e_out + o, e_cov + c)
        e_lap = cfg.w_laplacian * (cb.laplacian(d) ** 2).mean() / 1e-4
        e_mag = cfg.w_magnitude * (d ** 2).mean() / 1e-2
        e_l1 = cfg.w_sparse * d.mean() / 1e-2
        loss = e_out + e_cov + e_lap + e_mag + e_l1
        loss.backward()
        with torch.no_grad():  # Adam, projected onto x >= 0
            g = x.grad
            m1.mul_(0.9).add_(g, alpha=0.1)
            m2.mul_(0.999).addcmul_(g, g, value=0.001)
            c1, c2 = 1 - 0.9 ** (it + 1), 1 - 0.999 ** (it + 1)
            lr = cfg.lr * (0.1 + 0.45 * (1.0 + math.cos(math.pi * it / cfg.iters)))
            x.sub_(lr * (m1 / c1) / ((m2 / c2).sqrt() + 1e-8)).clamp_(min=0.0)
        terms = {"outside": e_out, "cover": e_cov, "laplacian": e_lap, "magnitude": e_mag}
    with torch.no_grad():
        d = cb.offsets(x, cfg.smooth_steps, cfg.cap).numpy().astype(np.float64)
    info = {f"clothing_{n}": float(v.detach()) for n, v in terms.items()}
    info["seconds"] = time.perf_counter() - t0
    return d, info


def clothed_vertices(verts: np.ndarray, faces: np.ndarray, offsets: np.ndarray | None) -> np.ndarray:
    """verts [V, 3] moved by offsets [V] along their vertex normals (no offsets: verts)."""
    if offsets is None:
        return np.asarray(verts, np.float64)
    return np.asarray(verts, np.float64) + np.asarray(offsets, np.float64)[:, None] * vertex_normals(verts, faces)
