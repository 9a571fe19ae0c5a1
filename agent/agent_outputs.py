"""What an agent writes for whoever gathers its run (the launcher, ``skyrelay export``):

    <out>/tracks.csv          one row per confirmed local track and frame (TRACK_COLUMNS);
                              gid: the ID it showed then, provisional 1 while its entry waited
                              for the decision (``HandoverEngine.shown_gid``);
                              coasted 1: not seen, its predicted box (``LocalTracks.coasted``);
                              late 1: a new track's first box, written after the next frame's
                              rows, once that frame confirmed it (``LocalTracks.born``)
    <out>/assignments.jsonl   one global-ID assignment a line, with the agent's epoch
    <out>/summary[.N].json    the counters of epoch N (0: no suffix)

Every row is flushed as it is written, so a killed agent keeps what it wrote; a restarted
one appends under its new epoch.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TextIO

from perception.local_stage import LocalTracks

TRACK_COLUMNS = ("epoch", "frame", "t", "local_id", "gid", "x1", "y1", "x2", "y2", "x", "y",
                 "speed_mps", "heading_rad", "moving", "coasted", "late", "provisional")


class AgentOutputs:
    """The files the launcher gathers: tracks, assignments, summary."""

    def __init__(self, out_dir: Path, epoch: int) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        self.dir = out_dir
        self.epoch = epoch
        tracks_path = out_dir / "tracks.csv"
        new = not tracks_path.exists()
        self._tracks: TextIO = open(tracks_path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        self._rows = csv.writer(self._tracks)
        if new:
            self._rows.writerow(TRACK_COLUMNS)
        self._assignments: TextIO = open(out_dir / "assignments.jsonl", "a", encoding="utf-8")  # noqa: SIM115
        self._frame_before: tuple[int, float] | None = None  # (frame, t) last written

    def tracks(self, frame: int, t: float, tracks: LocalTracks,
               shown_gid: Callable[[int], tuple[str | None, bool]]) -> None:
        """Write one frame's rows, each with the ID its track shows now and whether that is
        provisional; the tracks born late belong to the frame written before."""
        parts = [((frame, t), 0, 0, tracks.observations, tracks.xyxy),
                 ((frame, t), 1, 0, tracks.coasted, tracks.coasted_xyxy)]
        if self._frame_before is not None:
            parts.append((self._frame_before, 0, 1, tracks.born, tracks.born_xyxy))
        for (row_frame, row_t), coasted, late, rows, boxes in parts:
            for o, box in zip(rows, boxes.tolist()):
                gid, provisional = shown_gid(o.local_id)
                self._rows.writerow((
                    self.epoch, row_frame, repr(row_t), o.local_id, gid or "",
                    *(f"{v:.2f}" for v in box), f"{o.x:.3f}", f"{o.y:.3f}", f"{o.speed:.3f}",
                    f"{o.heading:.4f}", int(o.moving), coasted, late, int(provisional)))
        self._tracks.flush()  # a killed agent keeps what it wrote
        self._frame_before = frame, t

    def assignment(self, a) -> None:
        self._assignments.write(json.dumps({"epoch": self.epoch, **asdict(a)}) + "\n")
        self._assignments.flush()

    def summary(self, summary: dict) -> None:
        self._tracks.flush()
        self._assignments.flush()
        path = self.dir / ("summary.json" if self.epoch == 0 else f"summary.{self.epoch}.json")
        path.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")

    def close(self) -> None:
        self._tracks.close()
        self._assignments.close()
