"""MP4 files of rendered frames (one per drone), through OpenCV's ``VideoWriter``.

The codec is MPEG-4 Part 2 (fourcc ``mp4v``), which the opencv-python wheels' bundled FFmpeg
encodes; their H.264 encoder (``avc1``) is not built in, so it is not tried. The encoder
needs an even width and height (it silently crops odd ones), so odd sizes are refused.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

FOURCC = "mp4v"


class VideoWriteError(OSError):
    """The MP4 file could not be opened or written; the message names the path."""


def write_mp4(frames: Iterable[np.ndarray], path: Path, fps: float) -> int:
    """Write RGB uint8 frames ``(H, W, 3)``, all of one size, to ``path``; return their count.

    Raises ``ValueError`` for a bad ``fps``, no frames, an odd size, or a frame of another
    size or type, and ``VideoWriteError`` when the writer cannot open ``path``.
    """
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"video fps must be a positive finite number, got {fps!r}")
    path = Path(path)
    writer = None
    size = None
    count = 0
    try:
        for frame in frames:
            frame = np.asarray(frame)
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise ValueError(f"video {path}: frame {count} must be (H, W, 3) uint8 RGB, "
                                 f"got {frame.shape} {frame.dtype}")
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                if size[0] % 2 or size[1] % 2:
                    raise ValueError(f"video {path}: {FOURCC} needs an even width and height, "
                                     f"got {size[0]}x{size[1]}")
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC),
                                         float(fps), size)
                if not writer.isOpened():
                    raise VideoWriteError(f"cannot open video writer for {path} "
                                          f"(fourcc {FOURCC}, {size[0]}x{size[1]}, {fps} fps)")
            elif (frame.shape[1], frame.shape[0]) != size:
                raise ValueError(f"video {path}: frame {count} is {frame.shape[1]}x"
                                 f"{frame.shape[0]}, the first was {size[0]}x{size[1]}")
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            count += 1
    finally:
        if writer is not None:
            writer.release()
    if count == 0:
        raise ValueError(f"video {path}: no frames to write")
    if not path.is_file() or path.stat().st_size == 0:
        raise VideoWriteError(f"video writer produced no file at {path}")
    return count
