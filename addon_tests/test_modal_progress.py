"""The modal plumbing the long operators share (operators/modal.py), driven with a recording
stand-in for Blender's window manager: the real modal path needs a window, which headless
Blender does not have."""
from __future__ import annotations

from types import SimpleNamespace

from idol_blender.operators.modal import ModalProgress, SceneJobs, StepProgress
from recording import Recorder


def _context():
    wm, ws, area = Recorder(), Recorder(), Recorder()
    area.type = 'VIEW_3D'
    return SimpleNamespace(window_manager=wm, workspace=ws, window="win", screen=SimpleNamespace(areas=[area])), wm, ws, area


def test_begin_status_end_in_order_and_end_is_idempotent():
    ctx, wm, ws, area = _context()
    op = ModalProgress()
    op._modal_begin(ctx, 0.2)
    assert [c[0] for c in wm.calls] == ["event_timer_add", "progress_begin", "modal_handler_add"]
    assert wm.calls[0][1] == (0.2,) and wm.calls[0][2] == {"window": "win"} and op._timer is not None
    op._modal_status(ctx, 1.7, "IDOL: fitting (50 %)")
    assert wm.calls[-1] == ("progress_update", (100,), {})  # clamped
    assert ws.calls[-1] == ("status_text_set", ("IDOL: fitting (50 %)",), {})
    assert area.calls[-1][0] == "tag_redraw"
    op._modal_end(ctx)
    op._modal_end(ctx)  # cancel() after a finished job: nothing more
    names = [c[0] for c in wm.calls]
    assert names.count("event_timer_remove") == 1 and names.count("progress_end") == 1
    assert ws.calls[-1] == ("status_text_set", (None,), {}) and op._timer is None


def test_status_without_workspace_or_screen():
    op = ModalProgress()
    ctx = SimpleNamespace(window_manager=Recorder(), workspace=None, screen=None, window=None)
    op._modal_status(ctx, 0.5, "x")  # e.g. while Blender closes the file: no status line, no redraw
    assert ctx.window_manager.calls == [("progress_update", (50,), {})]
    op._modal_end(ctx)  # never begun: nothing to remove
    assert ctx.window_manager.calls == [("progress_update", (50,), {})] and op._timer is None
    op._timer = "timer-1"  # begun, then the workspace went away: the timer and the progress still end
    op._modal_end(ctx)
    assert [c[0] for c in ctx.window_manager.calls[1:]] == ["event_timer_remove", "progress_end"]
    assert op._timer is None


def test_scene_jobs_cancel_stops_that_scenes_job_only():
    """One registry shape for the three long operators: the Cancel operators (CancelJob) call
    SceneJobs.cancel, which asks the scene's own job to stop (the bake's StepProgress here)."""
    jobs: SceneJobs[StepProgress] = SceneJobs()
    a, b = jobs.start(SimpleNamespace(name="A"), StepProgress()), StepProgress()
    jobs.start(SimpleNamespace(name="B"), b)
    jobs.cancel(SimpleNamespace(name="A"))
    assert a.cancelled and not b.cancelled
    jobs.end(SimpleNamespace(name="A"))
    jobs.cancel(SimpleNamespace(name="A"))  # nothing running there: nothing happens
    assert jobs.get(SimpleNamespace(name="A")) is None and jobs.get(SimpleNamespace(name="B")) is b
