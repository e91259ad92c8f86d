"""Add-on preferences (Edit > Preferences > Add-ons > IDOL Avatars) and their plain view.

Code reads preferences through `addon_settings(context)`, a frozen dataclass that falls
back to the defaults when the add-on is not enabled (e.g. the headless runner).
"""
from dataclasses import dataclass
from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import deps

EMBEDDED_DEFAULT_LABEL = "Embedded default (tiny network)"
DEFAULT_NUM_GAUSSIANS_CPU = 50_000

DEVICE_ITEMS = (
    ('cpu', "CPU", "Run the network and the fitting on the CPU (works everywhere)"),
    ('cuda', "CUDA", "Run on an NVIDIA GPU (needs a CUDA build of torch)"),
)


@dataclass(frozen=True)
class AddonSettings:
    checkpoint: Path | None          # None = the embedded default model
    smplx_dir: Path | None           # None = the free default body
    device: str                      # "cpu" | "cuda"
    num_gaussians: int
    external_site_packages: Path | None
    use_pytorch_cpu_index: bool
    pip_extra_args: tuple[str, ...]


DEFAULTS = AddonSettings(None, None, "cpu", DEFAULT_NUM_GAUSSIANS_CPU, None, True, ())


def _path_or_none(text: str) -> Path | None:
    return Path(bpy.path.abspath(text)) if text.strip() else None


def _on_external_site_changed(self, context) -> None:
    deps.set_external_site_dir(_path_or_none(self.external_site_packages))


class IDOL_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    checkpoint_path: StringProperty(
        name="Model",
        description="IDOL checkpoint (.safetensors). Empty = the embedded default model",
        subtype='FILE_PATH',
        default="",
    )
    smplx_dir: StringProperty(
        name="SMPL-X Models",
        description="Optional folder with the SMPL-X model files you downloaded "
                    "(SMPLX_NEUTRAL.npz ...). Empty = the free default body",
        subtype='DIR_PATH',
        default="",
    )
    device: EnumProperty(name="Device", items=DEVICE_ITEMS, default='cpu')
    num_gaussians: IntProperty(
        name="Gaussians",
        description="Number of Gaussians per avatar (more = finer, slower; 50,000 suits a CPU)",
        default=DEFAULT_NUM_GAUSSIANS_CPU, min=1_000, max=2_000_000, soft_max=500_000,
    )
    external_site_packages: StringProperty(
        name="External Python site-packages",
        description="A site-packages folder for this Blender's Python (3.11 in Blender 4.2-5.0, 3.13 in "
                    "5.1+) that already has torch & co (e.g. a venv's lib/python3.X/site-packages), "
                    "for a platform or Python without a pinned set. Added to the end of sys.path",
        subtype='DIR_PATH',
        default="",
        update=_on_external_site_changed,
    )
    use_pytorch_cpu_index: BoolProperty(
        name="CPU-only torch",
        description="Install torch's CPU build from the PyTorch CPU wheel index (" + deps.PYTORCH_CPU_INDEX +
                    ") in a pip run of its own, torch alone; everything else comes from PyPI alone. The Linux "
                    "sets pin that build (torch==...+cpu, a much smaller download than PyPI's CUDA build): "
                    "off, give --find-links or --index-url below",
        default=True,
    )
    pip_extra_args: StringProperty(
        name="Extra pip arguments",
        description="Added to the pip command, e.g. '--no-index --find-links /path/to/wheels' "
                    "for an offline wheel folder, or '--index-url <mirror>'",
        default="",
    )

    def draw(self, context) -> None:
        from .ui.dependencies import draw_dependencies

        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False

        col = layout.column(heading="Model")
        _prop_with_placeholder(col, self, "checkpoint_path", EMBEDDED_DEFAULT_LABEL)
        if not self.checkpoint_path:
            col.label(text=f"Using: {EMBEDDED_DEFAULT_LABEL}", icon='INFO')
        col.prop(self, "smplx_dir")
        col.prop(self, "device")
        col.prop(self, "num_gaussians")

        box = layout.box()
        box.label(text="Python Dependencies", icon='SCRIPTPLUGINS')
        draw_dependencies(box, context, detailed=True)
        box.prop(self, "external_site_packages")
        box.prop(self, "use_pytorch_cpu_index")
        box.prop(self, "pip_extra_args")


def _prop_with_placeholder(layout, data, name: str, placeholder: str) -> None:
    try:  # `placeholder=` is not in every 4.x release
        layout.prop(data, name, placeholder=placeholder)
    except TypeError:
        layout.prop(data, name)


def addon_preferences(context=None) -> "IDOL_AddonPreferences | None":
    """The registered preferences, or None when the add-on is not enabled."""
    prefs = (context or bpy.context).preferences
    addon = prefs.addons.get(__package__) if prefs is not None else None
    return addon.preferences if addon is not None else None


def addon_settings(context=None) -> AddonSettings:
    p = addon_preferences(context)
    if p is None:
        return DEFAULTS
    return AddonSettings(
        checkpoint=_path_or_none(p.checkpoint_path),
        smplx_dir=_path_or_none(p.smplx_dir),
        device=p.device,
        num_gaussians=int(p.num_gaussians),
        external_site_packages=_path_or_none(p.external_site_packages),
        use_pytorch_cpu_index=bool(p.use_pytorch_cpu_index),
        pip_extra_args=tuple(deps.split_args(p.pip_extra_args)),
    )

