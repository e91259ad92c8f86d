"""The standard 3D Gaussian Splatting .ply layout (graphdeco / common viewers):
x y z, nx ny nz, f_dc_0..2 (SH degree 0), [f_rest_*], opacity (logit), scale_0..2 (log),
rot_0..3 (quaternion w x y z, not necessarily normalised). Binary little-endian float32."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import IdolError
from .atomic import atomic_path

SH_C0 = 0.28209479177387814  # Y_0^0: colour = SH_C0 * f_dc + 0.5


@dataclass
class PlyGaussians:
    """N Gaussians as numpy arrays: what a .ply holds, and the torch-free form of
    render.GaussianSet (the add-on's read-back from Blender is one too). io/ never imports
    torch, hence its own type; GaussianSet.from_arrays turns it into the renderer's."""

    means: np.ndarray  # [N, 3]
    quats: np.ndarray  # [N, 4] wxyz, unit
    scales: np.ndarray  # [N, 3] linear
    opacities: np.ndarray  # [N] in (0, 1)
    colors: np.ndarray  # [N, 3] RGB in [0, 1] (degree-0 SH)
    sh_rest: np.ndarray | None = None  # [N, K, 3] higher-order SH coefficients, if any

    def __len__(self) -> int:
        return len(self.means)

    @staticmethod
    def cat(parts: list["PlyGaussians"]) -> "PlyGaussians":
        """The sets one after another (all with higher-order SH or none)."""
        if not parts:
            raise ValueError("nothing to concatenate")
        if len({p.sh_rest is None for p in parts}) != 1:
            raise ValueError("PlyGaussians.cat: either all sets have sh_rest or none")
        f = lambda k: np.concatenate([getattr(p, k) for p in parts])  # noqa: E731
        rest = None if parts[0].sh_rest is None else f("sh_rest")
        return PlyGaussians(f("means"), f("quats"), f("scales"), f("opacities"), f("colors"), rest)


def _fields(n_rest: int) -> list[str]:
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(n_rest)]
    return names + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]


def write_ply(path: str | Path, g: PlyGaussians) -> None:
    n = len(g.means)
    assert g.means.shape == (n, 3) and g.quats.shape == (n, 4) and g.scales.shape == (n, 3)
    assert g.opacities.shape == (n,) and g.colors.shape == (n, 3)
    rest = np.zeros((n, 0)) if g.sh_rest is None else g.sh_rest.transpose(0, 2, 1).reshape(n, -1)  # channel-major
    eps = 1e-7
    op = np.clip(g.opacities, eps, 1 - eps)
    cols = [g.means, np.zeros((n, 3)), (g.colors - 0.5) / SH_C0, rest,
            np.log(op / (1 - op))[:, None], np.log(np.maximum(g.scales, 1e-12)), g.quats]
    data = np.concatenate(cols, axis=1).astype("<f4")
    names = _fields(rest.shape[1])
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n"
    header += "".join(f"property float {name}\n" for name in names) + "end_header\n"
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(np.ascontiguousarray(data).tobytes())


class PlyFormatError(IdolError, ValueError):
    pass


def read_ply(path: str | Path) -> PlyGaussians:
    """Reads the 3DGS layout written by us or by graphdeco-style tools (binary little-endian,
    float properties in any order)."""
    raw = Path(path).read_bytes()
    end = raw.find(b"end_header\n")
    if not raw.startswith(b"ply") or end < 0:
        raise PlyFormatError(f"{Path(path).name}: not a PLY file")
    lines = raw[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise PlyFormatError(f"{Path(path).name}: only binary_little_endian PLY is supported")
    n, props, in_vertex = 0, [], False
    for line in lines:
        parts = line.split()
        if parts[:2] == ["element", "vertex"]:
            n, in_vertex = int(parts[2]), True
        elif parts[:1] == ["element"]:
            in_vertex = False
        elif parts[:1] == ["property"] and in_vertex:
            if parts[1] not in ("float", "float32"):
                raise PlyFormatError(f"{Path(path).name}: property {parts[-1]} is {parts[1]}, expected float")
            props.append(parts[2])
    body = raw[end + len(b"end_header\n"):]
    if len(body) < n * 4 * len(props):
        raise PlyFormatError(f"{Path(path).name}: truncated ({len(body)} bytes for {n} vertices)")
    a = np.frombuffer(body, dtype="<f4", count=n * len(props)).reshape(n, len(props)).astype(np.float64)
    col = {name: a[:, i] for i, name in enumerate(props)}
    need = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    missing = [k for k in need if k not in col]
    if missing:
        raise PlyFormatError(f"{Path(path).name}: not a 3DGS ply (missing {', '.join(missing)})")
    stack = lambda *ks: np.stack([col[k] for k in ks], 1)  # noqa: E731
    quats = stack("rot_0", "rot_1", "rot_2", "rot_3")
    quats /= np.maximum(np.linalg.norm(quats, axis=1, keepdims=True), 1e-12)
    n_rest = sum(1 for k in col if k.startswith("f_rest_"))
    sh_rest = None
    if n_rest:
        sh_rest = np.stack([col[f"f_rest_{i}"] for i in range(n_rest)], 1).reshape(n, 3, n_rest // 3).transpose(0, 2, 1)
    return PlyGaussians(
        means=stack("x", "y", "z"),
        quats=quats,
        scales=np.exp(stack("scale_0", "scale_1", "scale_2")),
        opacities=1 / (1 + np.exp(-col["opacity"])),
        colors=stack("f_dc_0", "f_dc_1", "f_dc_2") * SH_C0 + 0.5,
        sh_rest=sh_rest,
    )
