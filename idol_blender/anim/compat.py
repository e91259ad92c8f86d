"""Action F-curve access across Blender versions (bpy).

Blender 4.2/4.3 keep an Action's F-curves in `action.fcurves` / `action.groups`.
Blender 4.4 introduced layered ("slotted") actions and 5.0 removed the legacy list: the
F-curves live in a channelbag, `action.layers[i].strips[j].channelbag(slot)`, one per slot
(the animated ID). `ActionChannels` hides the difference for writing a new action.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import bpy


def uses_channelbags(action=None) -> bool:
    """True where actions are layered (slots + channelbags: Blender 4.4+, required on 5.0)."""
    rna = bpy.types.Action.bl_rna.properties
    return "slots" in rna and "layers" in rna


@dataclass
class ActionChannels:
    """Where a new action's F-curves and groups are created, and the slot (None on 4.2)."""

    action: Any
    fcurves: Any
    groups: Any
    slot: Any = None

    def new_fcurve(self, data_path: str, index: int, group: str):
        if self.slot is None:  # 4.2 / 4.3: action.fcurves.new(data_path, index, action_group)
            return self.fcurves.new(data_path, index=index, action_group=group)
        if _takes(self.fcurves, "new", "group_name"):  # 5.0+: the channelbag makes the group
            return self.fcurves.new(data_path, index=index, group_name=group)
        # 4.4 / 4.5: channelbag.fcurves.new(data_path, index) only; the group is set afterwards
        fc = self.fcurves.new(data_path, index=index)
        fc.group = self.groups.get(group) or self.groups.new(group)
        return fc


def _takes(collection, function: str, parameter: str) -> bool:
    """Whether the RNA function `collection.<function>` has `parameter` (API differences by version)."""
    fn = collection.bl_rna.functions.get(function)
    return fn is not None and parameter in fn.parameters


def new_action(name: str, id_owner) -> ActionChannels:
    """A new, empty action meant for `id_owner` (an Object), with the container for its
    F-curves: a slot + layer + keyframe strip + channelbag on 4.4+, the action itself on 4.2."""
    action = bpy.data.actions.new(name)
    if not uses_channelbags():
        return ActionChannels(action, action.fcurves, action.groups)
    slot = action.slots.new(id_type=id_owner.id_type, name=id_owner.name)
    bag = _ensure_channelbag(action, slot)
    return ActionChannels(action, bag.fcurves, bag.groups, slot)


def _ensure_channelbag(action, slot):
    try:
        from bpy_extras.anim_utils import action_ensure_channelbag_for_slot
    except ImportError:  # 4.4 without the helper
        action_ensure_channelbag_for_slot = None
    if action_ensure_channelbag_for_slot is not None:
        return action_ensure_channelbag_for_slot(action, slot)
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type='KEYFRAME')
    bag = strip.channelbag(slot) if hasattr(strip, "channelbag") else None
    return bag if bag is not None else strip.channelbags.new(slot)


def action_fcurves(action, id_owner=None) -> list:
    """All F-curves of `action` (for `id_owner`'s slot when layered; every slot's otherwise)."""
    if not uses_channelbags():
        return list(action.fcurves)
    slots = [action.slots[id_owner.animation_data.action_slot.identifier]] if (
        id_owner is not None and id_owner.animation_data and id_owner.animation_data.action == action
        and id_owner.animation_data.action_slot is not None) else list(action.slots)
    out = []
    for layer in action.layers:
        for strip in layer.strips:
            for slot in slots:
                bag = strip.channelbag(slot)
                if bag is not None:
                    out += list(bag.fcurves)
    return out


def assign_action(obj, channels: ActionChannels) -> None:
    """Make the action active on obj (and its slot on 4.4+)."""
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = channels.action
    slot = channels.slot
    if slot is not None:
        current = ad.action_slot
        # Assigning the slot that is already active crashes bpy 5.0.1: only set a different one.
        if current is None or current.handle != slot.handle:
            ad.action_slot = slot
