"""The operator base every IDOL_OT_* builds on.

Pattern (one frozen dataclass per operator, made at the top of execute()):

    @dataclass(frozen=True)
    class ExportSettings:
        filepath: str
        frame: int

    class IDOL_OT_export(IDOLOperator, bpy.types.Operator):
        bl_idname = "idol.export"
        bl_label = "Export"
        settings_type = ExportSettings
        filepath: bpy.props.StringProperty(subtype='FILE_PATH')
        frame: bpy.props.IntProperty()

        def run(self, context, settings: ExportSettings) -> set[str]:
            ...                       # plain Python from here on: no self.<prop> reads
            return {'FINISHED'}

`execute()` calls `settings = self.to_settings(context)` and then `run()`. An
`idol_core.errors.IdolError` (the add-on's own `errors.AddonError` is one), or a type listed in
`expected_errors`, becomes one `self.report({'ERROR'}, line)`
and {'CANCELLED'}; any other exception is a bug: its traceback goes to the console/log,
the user sees one line. Never a traceback dump in a report.

Modules that declare bpy properties avoid `from __future__ import annotations` (Blender 5.0
evaluates string annotations; keep the property annotations plain objects to be safe on 4.2).
"""
from __future__ import annotations

import dataclasses
import logging
from typing import Any, ClassVar

from idol_core.errors import IdolError

from ..errors import one_line

log = logging.getLogger(__name__)

_PATH_SUBTYPES = {"FILE_PATH", "DIR_PATH", "FILE_NAME"}


def plain_value(value: Any, subtype: str = "NONE") -> Any:
    """A bpy property value as a plain, immutable Python value.

    Arrays -> tuples, enum flag sets -> frozensets, Blender-relative paths ("//x") -> absolute.
    ID pointers stay as they are (read what you need from them in to_settings()).
    """
    if isinstance(value, str):
        if subtype in _PATH_SUBTYPES and value:
            import bpy
            return bpy.path.abspath(value)
        return value
    if isinstance(value, (set, frozenset)):
        return frozenset(value)
    if hasattr(value, "__len__") and hasattr(value, "__getitem__") and not hasattr(value, "bl_rna"):
        return tuple(plain_value(v) for v in value)
    if hasattr(value, "to_tuple"):  # mathutils.Vector / Color / Euler
        return tuple(value)
    return value


class IDOLOperator:
    """Mixin for bpy.types.Operator subclasses (list it BEFORE bpy.types.Operator)."""

    # The frozen dataclass that run() receives; its field names match the operator's
    # properties unless to_settings() is overridden.
    settings_type: ClassVar[type | None] = None
    # Extra exception types reported as a one-line error instead of treated as bugs
    # (idol_core.errors.IdolError, AddonError included, always is).
    expected_errors: ClassVar[tuple[type[BaseException], ...]] = ()

    def to_settings(self, context: Any) -> Any:
        """bpy.props of this operator -> `settings_type` instance (frozen dataclass)."""
        cls = self.settings_type
        if cls is None:
            return None
        if not (dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen):
            raise TypeError(f"{type(self).__name__}.settings_type must be a frozen dataclass")
        rna_props = self.properties.bl_rna.properties  # type: ignore[attr-defined]
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name not in rna_props:
                raise TypeError(f"{type(self).__name__} has no property {f.name!r} "
                                f"for {cls.__name__}; override to_settings()")
            kwargs[f.name] = plain_value(getattr(self, f.name), rna_props[f.name].subtype)
        return cls(**kwargs)

    def run(self, context: Any, settings: Any) -> set[str]:
        raise NotImplementedError

    def execute(self, context: Any) -> set[str]:
        return self.guarded(context, lambda: self.run(context, self.to_settings(context)))

    def guarded(self, context: Any, fn: Any) -> set[str]:
        """Call fn() (returns an operator result set) with the error policy above.

        Use it in modal()/invoke() overrides too."""
        try:
            return fn()
        except Exception as ex:
            if isinstance(ex, (IdolError, *self.expected_errors)):
                self.report({'ERROR'}, one_line(ex))  # type: ignore[attr-defined]
                return {'CANCELLED'}
            # a bug: keep the traceback for the console, not the report
            log.exception("%s failed", getattr(self, "bl_idname", type(self).__name__))
            self.report({'ERROR'}, f"Unexpected error ({type(ex).__name__}): {one_line(ex)} "  # type: ignore[attr-defined]
                                   "- details in the system console")
            return {'CANCELLED'}
