"""A fleet run's results: what the agents wrote, read back, and what it is compared with.

``gather`` / ``read_output`` read each agent's assignments and summaries, ``fleet_tracks`` /
``read_tracks`` its local tracks (every epoch, a restarted agent's track ``k`` scored as
``epoch * EPOCH_TRACK_STRIDE + k``), ``fleet_stage`` pairs them with the ground truth for the
eval harness, ``frames_detections`` gives the in-process reference the detections of the
agents' own videos, and ``parity`` compares two runs' global IDs.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from handover.camera import CameraSpec
from handover.records import Assignment
from sim_fleet.evaluation.harness import LocalStage
from sim_fleet.fleet.launcher import EPOCH_TRACK_STRIDE, Fleet
from sim_fleet.fleet.relief_runs import RELIEF_EPOCH
from sim_fleet.evaluation.local_tracking import DroneTracks
from sim_fleet.evaluation.motformat import MotTable
from sim_fleet.evaluation.truth_matching import TrackTruth, match_tracks_to_truth
from sim_fleet.world import World


@dataclass
class FleetOutput:
    """What the agents wrote: assignments per agent and epoch, and their summaries."""

    assignments: dict[str, dict[int, list[Assignment]]]
    summaries: dict[str, list[dict]]

    def gids(self, epoch: int = 0) -> dict[str, dict[int, str]]:
        """``gids[agent][local_id]`` of one epoch (the last assignment of each track)."""
        out: dict[str, dict[int, str]] = {}
        for agent, epochs in self.assignments.items():
            out[agent] = {a.local_id: a.gid for a in epochs.get(epoch, [])}
        return out

    def epoch_assignments(self, epoch: int = 0) -> dict[str, list[Assignment]]:
        return {agent: list(epochs.get(epoch, [])) for agent, epochs in self.assignments.items()}

    def all_assignments(self) -> dict[str, list[Assignment]]:
        """Every epoch's assignments, local ids shifted by ``epoch * EPOCH_TRACK_STRIDE``."""
        return {agent: [replace(a, local_id=e * EPOCH_TRACK_STRIDE + a.local_id)
                        for e, items in sorted(epochs.items()) for a in items]
                for agent, epochs in self.assignments.items()}

    def all_gids(self) -> dict[str, dict[int, str]]:
        return {agent: {a.local_id: a.gid for a in items}
                for agent, items in self.all_assignments().items()}


def frames_detections(fleet: Fleet, on_frame: Callable[[int], None] | None = None
                      ) -> dict[str, MotTable] | None:
    """Frames mode: what the agents' detector finds in their MP4s, found here in process
    with the same settings (the reference run's input); None in detections mode.
    ``on_frame`` is called (from worker threads) after each frame of any drone."""
    c = fleet.config
    if c.mode != "frames":
        return None

    from perception.factory import looks_at_roads
    from sim_fleet.render.frame_detections import camera_gsds, frame_regions

    roads_only = looks_at_roads(c.detector)  # as each agent reads the same spec
    jobs = [(fleet.video(a), fleet.world.outputs[a].camera, camera_gsds(fleet.world, a),
             frame_regions(fleet.world, a, c.render_size, roads_only), c.detector,
             max(c.render_size), c.detector_threads, on_frame)
            for a in fleet.agents]
    # A thread per core: each drone's video is independent, ONNX Runtime and OpenCV release
    # the GIL, and each session has the agents' thread count, so the numbers are theirs.
    workers = max(1, min(len(jobs), (os.cpu_count() or 1) // c.detector_threads))
    with ThreadPoolExecutor(workers) as pool:
        return dict(zip(fleet.agents, pool.map(_video_detections, *zip(*jobs))))


def _video_detections(video: Path, camera: CameraSpec, gsds: list[float],
                      regions: list, spec: str, input_px: int, threads: int,
                      on_frame: Callable[[int], None] | None) -> MotTable:
    from perception.factory import make_detector
    from sim_fleet.render.frame_detections import video_detections

    detector = make_detector(spec, input_size_px=input_px, threads=threads)
    return video_detections(video, detector.detect, camera, gsds, regions, on_frame)


def gather(fleet: Fleet) -> FleetOutput:
    """What the agents wrote; a relief's assignments are its station's from epoch
    ``RELIEF_EPOCH`` on, and IDs it handed over its station's (its summaries stay its own)."""
    return with_reliefs_merged(read_output({a: run.out_dir for a, run in fleet.runs.items()}),
                               fleet.reliefs)


def with_reliefs_merged(output: FleetOutput, reliefs: Mapping[str, str]) -> FleetOutput:
    """``output`` with each relief's assignments as its station's, from epoch
    ``RELIEF_EPOCH`` on, and the IDs it handed over as its station's."""
    for relief, station in reliefs.items():
        output.assignments[station].update(
            {RELIEF_EPOCH + e: items for e, items in output.assignments.pop(relief).items()})
    if reliefs:
        for epochs in output.assignments.values():
            for items in epochs.values():
                items[:] = [replace(a, upstream=reliefs[a.upstream]) if a.upstream in reliefs
                            else a for a in items]
    return output


def read_output(out_dirs: Mapping[str, Path]) -> FleetOutput:
    """What agents wrote under their ``--out`` folders (a run's ``agents/<id>``)."""
    assignments: dict[str, dict[int, list[Assignment]]] = {}
    summaries: dict[str, list[dict]] = {}
    for agent, out_dir in out_dirs.items():
        by_epoch: dict[int, list[Assignment]] = {}
        path = out_dir / "assignments.jsonl"
        if path.exists():
            for line in path.read_text(encoding="utf-8").splitlines():
                try:
                    record = json.loads(line)
                except ValueError:
                    continue  # the last line of an agent killed mid-write
                epoch = record.pop("epoch")
                by_epoch.setdefault(epoch, []).append(Assignment(**record))
        assignments[agent] = by_epoch
        found = [json.loads(p.read_text(encoding="utf-8"))
                 for p in out_dir.glob("summary*.json")]
        summaries[agent] = sorted(found, key=lambda s: s["epoch"])
    return FleetOutput(assignments, summaries)


def fleet_tracks(fleet: Fleet) -> dict[str, DroneTracks]:
    """The local tracks the agents wrote (every epoch, ids shifted as in ``all_gids``; a
    relief's as its station's, from epoch ``RELIEF_EPOCH`` on)."""
    return {agent: station_tracks(fleet.runs[agent].out_dir, agent, {
        relief: fleet.runs[relief].out_dir for relief, station in fleet.reliefs.items()
        if station == agent}) for agent in fleet.agents}


def station_tracks(out_dir: Path, agent: str, reliefs: Mapping[str, Path]) -> DroneTracks:
    """A station's tracks: its drone's (``out_dir``), then those of the drones that relieved
    it (their ``--out`` folders) from epoch ``RELIEF_EPOCH`` on."""
    more = [(d / "tracks.csv", RELIEF_EPOCH) for d in reliefs.values()
            if (d / "tracks.csv").exists()]  # a relief that never started wrote nothing
    return read_tracks(out_dir / "tracks.csv", agent, more=more)


def read_tracks(path: Path, agent: str, more: Sequence[tuple[Path, int]] = ()) -> DroneTracks:
    """An agent's ``tracks.csv`` (every epoch, ids shifted as in ``all_gids``), followed by
    the rows of ``more`` files, each ``(path, epoch offset)``."""
    rows = []
    for file, offset in [(path, 0), *more]:
        with open(file, encoding="utf-8") as f:
            reader = csv.DictReader(f)
            # Older files end before ``provisional``, ``late`` or ``coasted``: their IDs were
            # all final, their rows all on time, or all sightings.
            fields = reader.fieldnames or ()
            last = next((name for name in ("provisional", "late", "coasted") if name in fields),
                        "moving")
            rows += [{**r, "epoch": str(int(r["epoch"]) + offset)} if offset else r
                     for r in reader if r.get(last) in ("0", "1")]  # whole rows
    col = {name: np.array([float(r.get(name, 0)) for r in rows]) for name in (
        "epoch", "frame", "t", "local_id", "x1", "y1", "x2", "y2", "x", "y", "speed_mps",
        "heading_rad", "moving", "coasted", "late")}
    ids = (col["epoch"] * EPOCH_TRACK_STRIDE + col["local_id"]).astype(np.int64)
    return DroneTracks(
        agent, col["frame"].astype(np.int64), col["t"], ids,
        np.column_stack([col["x1"], col["y1"], col["x2"], col["y2"]]).reshape(-1, 4),
        col["x"], col["y"], col["speed_mps"], col["heading_rad"], col["moving"] > 0,
        np.ones(len(ids), dtype=bool), col["coasted"] > 0, col["late"] > 0)


def fleet_stage(fleet: Fleet) -> LocalStage:
    """The agents' local tracks with the ground truth they followed, for ``harness.score``
    (with ``FleetOutput.all_gids``): honest however the agents' tracks differ from the
    in-process ones (restarts, skipped frames)."""
    return tracks_stage(fleet.world, fleet_tracks(fleet))


def tracks_stage(world: World, tracks: dict[str, DroneTracks]) -> LocalStage:
    """Agents' local tracks (``read_tracks``) with the ground truth of ``world`` they followed.
    A station's drone and its relief are matched to the truth apart: both track the same
    vehicles while one hands over to the other, and one frame's truth matches one track."""
    truth = {}
    for a, drone in tracks.items():
        seen = drone.seen()
        relief = seen.track_id >= RELIEF_EPOCH * EPOCH_TRACK_STRIDE
        parts = [match_tracks_to_truth(_rows(seen, keep), world.outputs[a].gt,
                                       world.outputs[a].gt_to_vehicle, world.frame_times)
                 for keep in (~relief, relief) if keep.any()]
        truth[a] = parts[0] if len(parts) == 1 else TrackTruth(
            {**parts[0].vehicle_of, **parts[1].vehicle_of}, {**parts[0].span, **parts[1].span},
            parts[0].vehicle_first_seen)  # of the truth alone, the same in both
    return LocalStage(tracks, truth)


def _rows(tracks: DroneTracks, keep: np.ndarray) -> DroneTracks:
    if keep.all():
        return tracks
    return DroneTracks(tracks.drone_id, *(getattr(tracks, f.name)[keep]
                                          for f in fields(DroneTracks)[1:]))


def parity(reference: Mapping[str, Mapping[int, str]], fleet: Mapping[str, Mapping[int, str]]
           ) -> float:
    """Share of (agent, local track) keys of either run whose global IDs are equal."""
    keys = {(a, i) for a, ids in reference.items() for i in ids} | {
        (a, i) for a, ids in fleet.items() for i in ids}
    if not keys:
        return 1.0
    same = sum(reference.get(a, {}).get(i) == fleet.get(a, {}).get(i) for a, i in keys)
    return same / len(keys)
