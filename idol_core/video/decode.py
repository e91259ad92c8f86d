"""Reading video with PyAV (FFmpeg; any container / codec FFmpeg decodes): the clip's facts
first (size, rate, length, checked against idol_core.limits), then RGB frames resampled to a
target rate over [start, end) seconds. Every failure is one VideoError line."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import IdolError
from ..limits import MAX_FRAMES, MAX_RENDER_PIXELS, MAX_RENDER_SIDE, check_fps, check_frames


class VideoError(IdolError, ValueError):
    """A video that cannot be read, has no video stream or asks for too much."""


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    width: int
    height: int
    fps: float  # the stream's average frame rate
    duration: float  # seconds (from the container or frames / fps; nan when unknown)
    codec: str
    rotation: int = 0  # display rotation (degrees, multiple of 90) applied to the frames


@dataclass(frozen=True)
class Frame:
    index: int  # output frame number (0-based, at the output rate)
    time: float  # seconds from the clip's start
    rgb: np.ndarray  # [H, W, 3] uint8


def _open(path: Path):
    import av

    if not path.is_file():
        raise VideoError(f"{path}: {'a folder, not a' if path.is_dir() else 'no such'} video file")
    try:
        container = av.open(str(path), mode="r")
    except (av.FFmpegError, OSError, UnicodeDecodeError, ValueError) as e:
        raise VideoError(f"{path.name}: not a readable video ({' '.join(str(e).split())[:120]})") from None
    if not container.streams.video:
        container.close()
        raise VideoError(f"{path.name}: the file has no video stream")
    fmt = container.format.name or ""
    if "image2" in fmt or fmt.endswith("_pipe"):  # jpg / png / webp...: FFmpeg reads them as one-frame clips
        container.close()
        raise VideoError(f"{path.name}: a still image ({fmt}), not a video")
    return container


def _rotation(stream) -> int:
    """The display rotation from the stream's `rotate` tag (phone clips), a multiple of 90."""
    try:
        return int(round(float(stream.metadata.get("rotate", 0)) / 90.0)) * 90 % 360
    except (TypeError, ValueError):
        return 0


def probe_video(path: str | Path) -> VideoInfo:
    """The clip's size, frame rate and length; VideoError for unreadable files, files without
    a video stream, sizes over the render caps or no frame rate."""
    path = Path(path)
    container = _open(path)
    try:
        s = container.streams.video[0]
        w, h = int(s.codec_context.width or 0), int(s.codec_context.height or 0)
        if w < 1 or h < 1:
            raise VideoError(f"{path.name}: the video stream has no frame size")
        if w > MAX_RENDER_SIDE or h > MAX_RENDER_SIDE or w * h > MAX_RENDER_PIXELS:
            raise VideoError(f"{path.name}: {w}x{h} frames are over the cap of {MAX_RENDER_SIDE} px per side / "
                             f"{MAX_RENDER_PIXELS / 1e6:.0f} MP")
        rate = s.average_rate or s.guessed_rate or s.base_rate
        fps = float(rate) if rate else float("nan")
        if not math.isfinite(fps) or fps <= 0:
            raise VideoError(f"{path.name}: the video stream has no frame rate")
        if s.duration is not None and s.time_base:
            duration = float(s.duration * s.time_base)
        elif container.duration:
            duration = container.duration / 1e6
        elif s.frames:
            duration = s.frames / fps
        else:
            duration = float("nan")
        return VideoInfo(path, w, h, fps, duration, s.codec_context.name or "?", _rotation(s))
    finally:
        container.close()


def planned_frames(info: VideoInfo, fps: float, start: float = 0.0, end: float | None = None) -> int:
    """How many output frames [start, end) at fps holds (from the container's length)."""
    stop = info.duration if end is None else (min(end, info.duration) if math.isfinite(info.duration) else end)
    if stop is None or not math.isfinite(stop):
        return 0
    return max(0, int(math.floor((stop - start) * fps - 1e-6)) + 1)


def read_frames(path: str | Path, fps: float | None = None, start: float = 0.0, end: float | None = None,
                max_frames: int = MAX_FRAMES) -> Iterator[Frame]:
    """RGB frames at `fps` (default: the stream's own rate) over [start, end) seconds: output
    frame k is the last decoded frame at or before start + k / fps (nearest-earlier sampling,
    no blending). Stops with VideoError past max_frames (idol_core.limits.MAX_FRAMES) or on a
    stream that cannot be decoded; a clip with no frame in the range is a VideoError too."""
    import av

    path = Path(path)
    info = probe_video(path)
    out_fps = check_fps(fps if fps is not None else info.fps, "--fps")
    if start < 0 or (end is not None and end <= start):
        raise VideoError(f"{path.name}: the time range must have 0 <= start < end, got {start:g}..{end}")
    expected = planned_frames(info, out_fps, start, end)
    if expected:
        check_frames(expected, f"{path.name} at {out_fps:g} fps", max_frames)
    container = _open(path)
    made = 0
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        tb = stream.time_base
        t0 = float(stream.start_time * tb) if stream.start_time is not None and tb else 0.0
        if start > 0 and tb:
            container.seek(int((start + t0) / tb), stream=stream, backward=True, any_frame=False)
        eps = 0.25 / info.fps
        pending = None  # (time, av frame): the latest decoded frame, given to outputs before the next one
        rgb = None

        def due(before: float):  # output frames whose time comes before `before`
            nonlocal made, rgb
            while start + made / out_fps < before - eps and (end is None or start + made / out_fps < end - 1e-9):
                if made >= max_frames:
                    raise VideoError(f"{path.name}: more than {max_frames:,} frames at {out_fps:g} fps (the cap); "
                                     "use --start / --end or a lower --fps")
                if rgb is None:
                    rgb = _rgb(pending[1], info.rotation)
                yield Frame(made, made / out_fps, rgb)
                made += 1

        try:
            for vf in container.decode(stream):
                t = (float(vf.pts * tb) if vf.pts is not None and tb else (pending[0] + 1.0 / info.fps if pending else 0.0)) - t0
                if pending is not None:
                    yield from due(t)
                if end is not None and t >= end + eps:
                    pending = None
                    break
                pending, rgb = (t, vf), None
        except av.FFmpegError as e:
            if made == 0 and pending is None:
                raise VideoError(f"{path.name}: cannot decode the video stream ({' '.join(str(e).split())[:120]})") from None
            # a damaged tail: keep what decoded
        if pending is not None:  # the last frame lasts one frame period
            yield from due(pending[0] + 1.0 / info.fps)
    finally:
        container.close()
    if made == 0:
        raise VideoError(f"{path.name}: no video frames in {start:g}..{'end' if end is None else f'{end:g}'} s")


def _rgb(vf, rotation: int) -> np.ndarray:
    img = vf.to_ndarray(format="rgb24")
    if rotation:
        img = np.ascontiguousarray(np.rot90(img, rotation // 90))
    return img


def write_video(path: str | Path, frames, fps: float, codec: str = "libx264", crf: int = 18) -> Path:
    """Encode RGB uint8 frames [H, W, 3] (even sizes for yuv420p) to a video file, atomically
    (benchmarks and tests make their clips with it)."""
    import av
    from fractions import Fraction

    from ..io.atomic import write_atomic

    def write(tmp: Path) -> None:
        with av.open(str(tmp), mode="w", format=Path(path).suffix.lstrip(".") or "mp4") as out:
            stream = None
            for rgb in frames:
                rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
                if stream is None:
                    stream = out.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
                    stream.width, stream.height = rgb.shape[1], rgb.shape[0]
                    stream.pix_fmt = "yuv420p"
                    stream.options = {"crf": str(crf)} if codec == "libx264" else {}
                for packet in stream.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                    out.mux(packet)
            if stream is not None:
                for packet in stream.encode():
                    out.mux(packet)

    return write_atomic(path, write)
