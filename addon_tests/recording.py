"""A stand-in for Blender's window manager / workspace / area (headless Blender has no window):
every method call is recorded, so a test can read what the modal path asked of the UI."""
from __future__ import annotations


class Recorder:
    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        def record(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            return f"timer-{len(self.calls)}" if name == "event_timer_add" else None
        return record
