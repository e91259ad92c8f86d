"""The modal half shared by the long-running operators (Reconstruct, Render Splats, Retarget
bake): a window timer that drives modal(), Blender's progress cursor, the status-bar line and
viewport redraws, all set up and torn down in one place; and the outcome line ("... done")
left in the status bar for OUTCOME_SECONDS after the job (Blender's own report banner is gone
before the first redraw when the end of a job is followed by seconds of main-thread work: the
undo push and the first draw of a large avatar)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Generic, Protocol, TypeVar

_TIMER_ATTR = "_timer"


class Cancellable(Protocol):
    def cancel(self) -> None: ...


T = TypeVar("T", bound=Cancellable)


@dataclass
class StepProgress:
    """The progress of a job stepped on the main thread (the retarget bake), cancellable like a
    background.BackgroundJob or a render loop."""

    stage: str = "starting"
    fraction: float = 0.0
    cancelled: bool = False

    def cancel(self) -> None:
        self.cancelled = True
OUTCOME_SECONDS = 10.0
_status_owner = [0]   # bumped by every status change of ours: a pending clear only clears its own line


class SceneJobs(Generic[T]):
    """The running job of one long-running operator kind, per scene (scene name -> job): one at a
    time per scene; the panels ask `get` for the progress, the Cancel operators (CancelJob) stop it."""

    def __init__(self) -> None:
        self._jobs: dict[str, T] = {}

    def get(self, scene) -> T | None:
        return self._jobs.get(scene.name)

    def start(self, scene, job: T) -> T:
        self._jobs[scene.name] = job
        return job

    def end(self, scene) -> None:
        self._jobs.pop(scene.name, None)

    def cancel(self, scene) -> None:
        """Ask the scene's running job, if any, to stop (its cancel(); it ends itself)."""
        job = self.get(scene)
        if job is not None:
            job.cancel()


class CancelJob:
    """Mixin for the Cancel operators (list it before bpy.types.Operator): `jobs` is the SceneJobs
    of the operator kind whose running job this stops."""

    jobs: ClassVar[SceneJobs]

    @classmethod
    def poll(cls, context):
        return context.scene is not None and cls.jobs.get(context.scene) is not None

    def execute(self, context):
        self.jobs.cancel(context.scene)
        return {'FINISHED'}


class ModalProgress:
    """Mixin for a bpy.types.Operator. `_modal_begin` in invoke/run, `_modal_status` on each
    TIMER event, `_modal_end` when the job ends (safe to call twice)."""

    _timer = None

    def _modal_begin(self, context, interval: float) -> None:
        _status_owner[0] += 1
        wm = context.window_manager
        self._timer = wm.event_timer_add(interval, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)

    def _modal_status(self, context, fraction: float, text: str) -> None:
        context.window_manager.progress_update(round(100 * max(0.0, min(1.0, fraction))))
        if context.workspace is not None:
            context.workspace.status_text_set(text)
        for area in (context.screen.areas if context.screen else ()):
            if area.type == 'VIEW_3D':
                area.tag_redraw()

    def _modal_end(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
            wm.progress_end()
            if context.workspace is not None:
                context.workspace.status_text_set(None)

    def _modal_outcome(self, context, text: str | None):
        """After `_modal_end`: show `text` (the job's one-line outcome, also reported) in the
        status bar for OUTCOME_SECONDS, then clear it unless something of ours replaced it.
        Returns the clear callback registered with bpy.app.timers (None when nothing shown)."""
        ws = context.workspace
        if not text or ws is None:
            return None
        _status_owner[0] += 1
        token = _status_owner[0]
        ws.status_text_set(text)

        def clear():
            if _status_owner[0] == token:
                try:
                    ws.status_text_set(None)
                except (ReferenceError, AttributeError, RuntimeError):  # the workspace went away
                    pass
            return None  # once

        import bpy

        bpy.app.timers.register(clear, first_interval=OUTCOME_SECONDS)
        return clear
