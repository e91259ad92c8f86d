"""Run one idol_core job in a worker thread while Blender's UI stays live.

The job gets a `progress(stage, fraction)` callback; cancelling makes the next progress
call raise JobCancelled inside the worker. bpy is never touched from the worker: the
operator's modal() polls `state()` on a timer and builds the scene on the main thread."""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Callable, Generator


class JobCancelled(Exception):
    pass


@dataclass(frozen=True)
class JobState:
    stage: str
    fraction: float
    done: bool
    result: Any = None
    error: BaseException | None = None
    cancelled: bool = False


class BackgroundJob:
    def __init__(self, fn: Callable[[Callable[[str, float], None]], Any], name: str = "idol-job"):
        self._fn = fn
        self._lock = threading.Lock()
        self._stage, self._fraction = "starting", 0.0
        self._result: Any = None
        self._error: BaseException | None = None
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)

    def _progress(self, stage: str, fraction: float) -> None:
        if self._cancel.is_set():
            raise JobCancelled()
        with self._lock:
            self._stage, self._fraction = stage, max(0.0, min(1.0, float(fraction)))

    def _main(self) -> None:
        try:
            result = self._fn(self._progress)
            with self._lock:
                self._result = result
        except BaseException as ex:  # reported by the operator on the main thread
            with self._lock:
                self._error = ex

    def start(self) -> "BackgroundJob":
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def state(self) -> JobState:
        with self._lock:
            done = not self._thread.is_alive() and self._thread.ident is not None
            cancelled = isinstance(self._error, JobCancelled)
            return JobState(self._stage, self._fraction, done, self._result, None if cancelled else self._error, cancelled)


def run_to_end(gen: Generator[Any, None, Any], each: Callable[[Any], None] | None = None) -> Any:
    """Run a step generator (the iter_* functions the modal operators advance a bit per timer
    tick) to the end on this thread: `each(item)` for every yielded item, then its return value."""
    while True:
        try:
            item = next(gen)
        except StopIteration as stop:
            return stop.value
        if each is not None:
            each(item)
