"""Frame sources of an agent: a video file, an RTSP stream or a camera through OpenCV, or the
replay of a MOTChallenge det file.

Each source yields ``Frame(index, t, detections | image)`` in order; ``t`` is data time (s).
- ``DetectionReplay(det_path, frame_times_path)``: one frame per row of ``frame_times.csv``
  (``frame,t``, as ``sim_fleet.drones.noise.write_drone_output`` writes it), with the det rows
  of that frame in file order, so the local stage sees what the in-process run sees. A det line that
  does not parse, or names a frame outside the times, is skipped and counted in ``bad_lines``.
- ``VideoSource(src, frame_times=None)``: ``src`` is a file, an ``rtsp://`` (or other) URL, or
  a camera index (``"0"``). A file's frame ``k`` is at ``(k - 1) / fps``, or at row ``k`` of a
  ``frame_times`` CSV (a recording with its clock); a live stream's frame at the unix time it
  was read (``clock()``). A frame that cannot be read is skipped and counted in
  ``bad_frames``; after ``max_consecutive_failures`` in a row the source ends.

``FrameSourceError`` says why a source cannot be opened, naming it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.detections import Detections

_MIN_COLUMNS, _MAX_COLUMNS = 7, 10  # a detection needs its confidence, column 7
_UNUSED_CLASS = -1  # a det file with fewer than 8 columns has no class
_CLASS_LIMIT = 2**31  # class ids are small integers; anything else is not a class


class FrameSourceError(Exception):
    """A frame source cannot be opened or read; the message names it."""


@dataclass(frozen=True, eq=False)
class Frame:
    """Frame ``index`` (from 1) at data time ``t`` (s): detections (replay) or an image (BGR)."""

    index: int
    t: float
    detections: Detections | None = None
    image: np.ndarray | None = None


def read_frame_times(path: str | Path) -> np.ndarray:
    """``frame,t`` rows (frames 1..n in order, strictly increasing finite times) -> times."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise FrameSourceError(f"{path}: cannot read frame times: {e.strerror or e}") from e
    except UnicodeDecodeError as e:
        raise FrameSourceError(f"{path}: frame times are not UTF-8 text: {e.reason} at byte "
                               f"{e.start}") from None
    times: list[float] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        try:
            frame, t = int(parts[0]), float(parts[1])
        except (ValueError, IndexError):
            raise FrameSourceError(f"{path}:{lineno}: expected 'frame,t', got {line!r}") from None
        if frame != len(times) + 1 or not math.isfinite(t) or (times and t <= times[-1]):
            raise FrameSourceError(f"{path}:{lineno}: frames must count 1, 2, ... with strictly "
                                   f"increasing finite times, got {line!r}")
        times.append(t)
    if not times:
        raise FrameSourceError(f"{path}: no frame times")
    return np.array(times)


def _det_row(line: str) -> tuple[int, list[float]] | None:
    """``(frame, [x, y, w, h, conf, class])`` of a det line, None if it is not a valid one."""
    parts = [p.strip() for p in line.split(",")] if "," in line else line.split()
    if not _MIN_COLUMNS <= len(parts) <= _MAX_COLUMNS:
        return None
    try:
        values = [float(p) for p in parts]
    except ValueError:
        return None
    if not all(math.isfinite(v) for v in values) or values[0] != int(values[0]):
        return None
    x, y, w, h = values[2:6]
    if w < 0 or h < 0 or not (math.isfinite(x + w) and math.isfinite(y + h)):
        return None
    cls = values[7] if len(values) > 7 else _UNUSED_CLASS
    if cls != int(cls) or not -_CLASS_LIMIT <= cls < _CLASS_LIMIT:
        return None
    return int(values[0]), [*values[2:7], cls]


class DetectionReplay:
    """A MOT det file replayed frame by frame against its ``frame_times.csv``."""

    def __init__(self, det_path: str | Path, frame_times_path: str | Path | None = None) -> None:
        """``frame_times_path`` defaults to ``frame_times.csv`` next to the ``det/`` folder."""
        self.det_path = Path(det_path)
        if not self.det_path.is_file():
            raise FrameSourceError(f"{self.det_path}: no such det file")
        times_path = (Path(frame_times_path) if frame_times_path is not None
                      else self.det_path.parent.parent / "frame_times.csv")
        self.frame_times = read_frame_times(times_path)
        self.bad_lines = 0
        self.bad_frames = 0
        self._rows: dict[int, list[list[float]]] = {}
        try:
            with open(self.det_path, encoding="utf-8", errors="replace") as f:
                for line in f:
                    if line.strip():
                        self._add(line)
        except OSError as e:
            raise FrameSourceError(f"{self.det_path}: cannot read detections: "
                                   f"{e.strerror or e}") from e

    def _add(self, line: str) -> None:
        row = _det_row(line)
        if row is None or not 1 <= row[0] <= len(self.frame_times):
            self.bad_lines += 1
            return
        self._rows.setdefault(row[0], []).append(row[1])

    @property
    def frame_rate_hz(self) -> float:
        """The rate of the replay: the median frame step, rounded to whole frames per second."""
        steps = np.diff(self.frame_times)
        return float(round(1.0 / float(np.median(steps)))) if len(steps) else 1.0

    def __iter__(self) -> Iterator[Frame]:
        for index, t in enumerate(self.frame_times.tolist(), start=1):
            rows = np.array(self._rows.get(index, []), dtype=float).reshape(-1, 6)
            detections = Detections.from_xywh(rows[:, :4], np.clip(rows[:, 4], 0.0, 1.0),
                                              rows[:, 5].astype(np.int64))
            yield Frame(index, float(t), detections=detections)

    def close(self) -> None:
        """Nothing stays open."""


class VideoSource:
    """Frames of a video file, an RTSP stream or a camera, through OpenCV."""

    def __init__(self, src: str, *, frame_times: str | Path | None = None,
                 clock: Callable[[], float] = time.time,
                 max_consecutive_failures: int = 50) -> None:
        import cv2  # only the video path needs OpenCV

        self.src = src
        self.live = self.is_live(src)
        if frame_times is not None and self.live:
            raise FrameSourceError(f"{src}: a live source is stamped on arrival; frame times "
                                   f"apply to video files only")
        self._times = read_frame_times(frame_times) if frame_times is not None else None
        self.bad_frames = 0
        self._clock = clock
        self._max_failures = max_consecutive_failures
        self._cv2 = cv2
        self._cap = cv2.VideoCapture(int(src) if src.isdigit() else src)
        if not self._cap.isOpened():
            raise FrameSourceError(f"{src}: cannot open video source")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.frame_rate_hz = fps if math.isfinite(fps) and fps > 0 else 30.0
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self._frame_count = None if self.live or count <= 0 else count
        if self._times is not None:
            self._frame_count = min(self._frame_count or len(self._times), len(self._times))

    @staticmethod
    def is_live(src: str) -> bool:
        """A camera index or a stream URL: frames come in real time, stamped on arrival."""
        return src.isdigit() or "://" in src

    def __iter__(self) -> Iterator[Frame]:
        index, failures = 0, 0
        while failures < self._max_failures:
            index += 1
            if self._frame_count is not None and index > self._frame_count:
                return
            ok, image = self._cap.read()
            if not ok or image is None or image.ndim != 3:
                if self._frame_count is None and not self.live:
                    return  # a file of unknown length: the end
                self.bad_frames += 1
                failures += 1
                continue
            failures = 0
            if self.live:
                t = self._clock()
            elif self._times is not None:
                t = float(self._times[index - 1])
            else:
                t = (index - 1) / self.frame_rate_hz
            yield Frame(index, t, image=image)

    def close(self) -> None:
        self._cap.release()


FrameSource = DetectionReplay | VideoSource
