"""idol_core: one photo -> animatable 3D Gaussian avatar (IDOL, CVPR 2025). Never imports bpy."""

__version__ = "0.1.0"
