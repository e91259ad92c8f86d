"""Operators (IDOL_OT_*). Each converts its bpy.props to a frozen dataclass via base.IDOLOperator."""
