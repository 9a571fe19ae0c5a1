"""MP4 files of rendered frames: the drones' videos and the dashboard's.

``write_mp4`` (the drones' videos, which the agents decode) goes through OpenCV's
``VideoWriter`` as MPEG-4 Part 2 (fourcc ``mp4v``), which the opencv-python wheels' bundled
FFmpeg encodes; their H.264 encoder (``avc1``) is not built in. ``write_h264`` (the dashboard,
for people) pipes the frames to the ffmpeg binary of the ``imageio-ffmpeg`` wheel, which has
libx264: H.264 High profile, yuv420p, the index at the front (``+faststart``), which browsers
play. Both need an even width and height (the encoders crop or refuse odd ones), so odd sizes
are refused.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path

import cv2
import numpy as np

FOURCC = "mp4v"
H264_CRF = 23  # libx264's default quality: the dashboard's text stays sharp


class VideoWriteError(OSError):
    """The MP4 file could not be opened or written; the message names the path."""


def write_mp4(frames: Iterable[np.ndarray], path: Path, fps: float) -> int:
    """Write RGB uint8 frames ``(H, W, 3)``, all of one size, to ``path``; return their count.

    Raises ``ValueError`` for a bad ``fps``, no frames, an odd size, or a frame of another
    size or type, and ``VideoWriteError`` when the writer cannot open ``path``.
    """
    def open_writer(size: tuple[int, int]) -> tuple[Callable, Callable]:
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC), float(fps), size)
        if not writer.isOpened():
            raise VideoWriteError(f"cannot open video writer for {path} "
                                  f"(fourcc {FOURCC}, {size[0]}x{size[1]}, {fps} fps)")
        return (lambda frame: writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))), writer.release

    return _write_frames(frames, Path(path), fps, FOURCC, open_writer)


def write_h264(frames: Iterable[np.ndarray], path: Path, fps: float) -> int:
    """``write_mp4``'s contract, as H.264 a browser plays (see the module doc)."""
    import imageio_ffmpeg

    def open_writer(size: tuple[int, int]) -> tuple[Callable, Callable]:
        writer = imageio_ffmpeg.write_frames(
            str(path), size, fps=float(fps), codec="libx264", pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p", quality=None, macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-crf", str(H264_CRF), "-profile:v", "high",
                           "-movflags", "+faststart"])
        writer.send(None)  # starts ffmpeg
        return (lambda frame: writer.send(np.ascontiguousarray(frame))), writer.close

    try:
        return _write_frames(frames, Path(path), fps, "H.264 in yuv420p", open_writer)
    except VideoWriteError:
        raise
    except OSError as e:  # ffmpeg could not start or write the file
        raise VideoWriteError(f"cannot write video {path}: {e}") from e


def _write_frames(frames: Iterable[np.ndarray], path: Path, fps: float, codec: str,
                  open_writer: Callable[[tuple[int, int]], tuple[Callable, Callable]]) -> int:
    """The frames checked one by one and handed to the writer ``open_writer(size)`` returns
    (``(write, close)``), opened at the first frame; the count written."""
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"video fps must be a positive finite number, got {fps!r}")
    write = close = size = None
    count = 0
    try:
        for frame in frames:
            frame = np.asarray(frame)
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise ValueError(f"video {path}: frame {count} must be (H, W, 3) uint8 RGB, "
                                 f"got {frame.shape} {frame.dtype}")
            if write is None:
                size = (frame.shape[1], frame.shape[0])
                if size[0] % 2 or size[1] % 2:
                    raise ValueError(f"video {path}: {codec} needs an even width and height, "
                                     f"got {size[0]}x{size[1]}")
                write, close = open_writer(size)
            elif (frame.shape[1], frame.shape[0]) != size:
                raise ValueError(f"video {path}: frame {count} is {frame.shape[1]}x"
                                 f"{frame.shape[0]}, the first was {size[0]}x{size[1]}")
            write(frame)
            count += 1
    finally:
        if close is not None:
            close()
    if count == 0:
        raise ValueError(f"video {path}: no frames to write")
    if not path.is_file() or path.stat().st_size == 0:
        raise VideoWriteError(f"video writer produced no file at {path}")
    return count
