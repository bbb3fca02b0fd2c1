"""An earlier Stylize's result: taken off the user's objects before the next export, put back if that run fails.

A second Stylize must start from the user's own action and shape keys (else the first result would be exported
as part of the character), but a run that then fails — drawover cannot fit the pose, a drawing is missing —
must leave the first result as it was. So the previous result is taken off and kept (its actions stay in
``bpy.data``, its shape keys' positions in memory) until the new one is on, then dropped.
"""

from __future__ import annotations

import bpy
import numpy as np

from .apply import GENERATED, SHAPE_KEYS, SOURCE_ACTION, SOURCE_SLOT


def _object_slot(action: bpy.types.Action, owner: bpy.types.Object):
    slots = [s for s in action.slots if s.target_id_type == "OBJECT"]
    return next((s for s in slots if s.name_display == owner.name), slots[0] if slots else None)


class Previous:
    """Take the add-on's earlier result off ``arm`` and ``meshes`` now; :meth:`restore` or :meth:`discard` later."""

    def __init__(self, arm: bpy.types.Object, meshes: list[bpy.types.Object]) -> None:
        self.arm = arm
        self.arm_action = None
        self.meshes: list[tuple[bpy.types.Object, list[tuple], tuple | None, dict]] = []
        ad = arm.animation_data
        if ad is not None and ad.action is not None and ad.action.get(GENERATED):
            source = bpy.data.actions.get(arm.get(SOURCE_ACTION, ""))
            if source is not None:
                self.arm_action = (ad.action, ad.action_slot)
                ad.action = source
                ad.action_slot = _object_slot(source, arm)
        for ob in meshes:
            keys = ob.data.shape_keys
            saved = []
            for name in list(ob.get(SHAPE_KEYS, [])):
                if keys is not None and name in keys.key_blocks:
                    kb = keys.key_blocks[name]
                    co = np.empty(len(kb.data) * 3, np.float32)
                    kb.data.foreach_get("co", co)
                    saved.append((name, co, kb.slider_min, kb.slider_max, kb.mute))
                    ob.shape_key_remove(kb)
                    keys = ob.data.shape_keys
            key_action = None
            kad = keys.animation_data if keys is not None else None
            if kad is not None and kad.action is not None and kad.action.get(GENERATED):
                key_action = (kad.action, kad.action_slot)
                kad.action = bpy.data.actions.get(ob.get(SOURCE_ACTION, ""))  # the user's, when there was one
                if kad.action is not None:
                    kad.action_slot = kad.action.slots.get(ob.get(SOURCE_SLOT, ""))
            props = {p: ob[p] for p in (SHAPE_KEYS, SOURCE_ACTION, SOURCE_SLOT) if p in ob}
            for p in props:
                del ob[p]
            self.meshes.append((ob, saved, key_action, props))

    def restore(self) -> None:
        """Put the earlier result back as it was (after a failed run has had its own partial result taken off)."""
        if self.arm_action is not None:
            ad = self.arm.animation_data
            ad.action, ad.action_slot = self.arm_action
        for ob, saved, key_action, props in self.meshes:
            for name, co, lo, hi, mute in saved:
                kb = ob.shape_key_add(name=name, from_mix=False)
                kb.data.foreach_set("co", co)
                kb.slider_min, kb.slider_max, kb.mute = lo, hi, mute
            if key_action is not None:
                kad = ob.data.shape_keys.animation_data_create()
                kad.action, kad.action_slot = key_action
            for p, v in props.items():
                ob[p] = v

    def discard(self) -> None:
        """Delete the earlier result's actions once nothing uses them (the new result is on)."""
        actions = [self.arm_action] + [m[2] for m in self.meshes]
        for pair in actions:
            if pair is not None and pair[0].users == 0:
                bpy.data.actions.remove(pair[0])
