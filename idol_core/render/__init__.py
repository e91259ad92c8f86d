"""Differentiable 3D Gaussian splatting renderer (graphdeco semantics). See docs/RENDERER.md.

Layers: `api.render` (public) -> `projection` (torch, autograd) -> rasterizers:
`fast_cpu` (C++ tiles, built on first use), `baseline` (pair list, pure torch),
`gsplat_backend` (CUDA), and `reference` (dense, for tests). Importing this package
compiles nothing and imports no optional dependency.
"""
from .api import BACKENDS, render
from .gsplat_backend import gsplat_available
from .types import Camera, GaussianSet, RenderOutput

__all__ = ["BACKENDS", "Camera", "GaussianSet", "RenderOutput", "gsplat_available", "render",
           "fast_kernel_available"]


def fast_kernel_available() -> bool:
    """True when the C++ rasterizer is (or can be) built and loaded; builds it if needed."""
    from ._build import kernel
    return kernel() is not None
