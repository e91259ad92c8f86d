"""The Retarget panel's Video source: idol_core.video.extract_motion in a worker thread
(background.BackgroundJob: bpy is never touched there), written to a cached IDOL motion JSON
that the file path of iter_retarget then bakes. The cache (the system temp folder, keyed on
the video's path, size, mtime and the options) makes a second Bake of the same clip instant."""
from __future__ import annotations

import hashlib
import os
import tempfile
import time
from pathlib import Path
from typing import Generator

from ..errors import AddonError

POLL_S = 0.02  # the generator's wait between looks at the worker


def cache_path(video: str, person: int = 0, start: float = 0.0, end: float | None = None) -> Path:
    """Where the motion JSON of this video + options is cached."""
    p = os.path.abspath(video)
    st = os.stat(p)
    key = f"{p}|{st.st_size}|{st.st_mtime_ns}|{person}|{start:g}|{end}"
    digest = hashlib.sha1(key.encode("utf-8")).hexdigest()[:12]
    return Path(tempfile.gettempdir()) / "idol_video_motion" / f"{Path(p).stem}_{digest}.json"


def iter_video_motion(video: str, person: int = 0, start: float = 0.0,
                      end: float | None = None) -> Generator[tuple[str, float], None, str]:
    """Yields (stage, fraction) while the worker extracts the motion; returns the JSON path.
    Closing the generator (cancel) stops the worker at its next progress report."""
    from ..background import BackgroundJob

    if not video or not os.path.isfile(video):
        raise AddonError(f"video file not found: {video}")
    out = cache_path(video, person, start, end)
    if out.is_file():
        yield "motion from the video (cached)", 1.0
        return str(out)

    def work(progress):
        from idol_core.body import load_body
        from idol_core.fit.api import FIT_THREADS
        from idol_core.video import VideoMotionOptions, extract_motion, save_motion_json

        # fit threads: the add-on's explicit choice, as for Reconstruct (idol_core never sets them itself)
        opt = VideoMotionOptions(person=person, start=start, end=end, threads=FIT_THREADS)
        m = extract_motion(video, load_body("free"), opt, progress)
        save_motion_json(m, out)  # atomic: a cancelled or failed run leaves no file
        return str(out)

    job = BackgroundJob(work, name="idol-video-motion").start()
    try:
        while True:
            st = job.state()
            if st.done:
                if st.cancelled:
                    raise AddonError("video motion cancelled")
                if st.error is not None:
                    from idol_core.errors import IdolError

                    if isinstance(st.error, IdolError):  # a bad video, nobody in it: the user's one line
                        raise AddonError(str(st.error))
                    raise st.error
                return st.result
            yield f"video: {st.stage}", st.fraction
            time.sleep(POLL_S)
    finally:
        if not job.state().done:
            job.cancel()
            job.join(10.0)
