"""The evaluation harness: one world, the same local tracks, every handover method, scored.

    world -> per-drone ByteTrack + kinematics -> method -> global IDs -> metrics

The per-drone detections are the noise model's (``--mode detections``) or a detector's on the
rendered frames (``--mode frames``, ``sim_fleet.render.frame_detections``); the rest is the same.
Every method gets the same detections and tracker. Only ``skyrelay`` continues broken tracks,
so only it gets tracks split where they may have changed vehicles (``LocalStage``'s
``split_tracks``); the others would pay for each split with a new ID, and get them whole.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import partial

from handover.records import Assignment
from handover.params import HandoverParams
from sim_fleet.evaluation.handover_metrics import global_mot, latency_summary, score_handovers
from sim_fleet.evaluation.inprocess import run_in_process
from sim_fleet.evaluation.parallel import run_jobs
from sim_fleet.evaluation.local_tracking import DroneTracks, track_drone
from sim_fleet.evaluation.motformat import MotTable
from sim_fleet.evaluation.online_ids import ShownIds, corrected_share
from sim_fleet.evaluation.truth_matching import TrackTruth, match_tracks_to_truth
from sim_fleet.world import World

ENGINE_MODES = ("fifo", "paper", "skyrelay")
METHODS = ("none", "fifo", "paper", "reid", "skyrelay")
HOTA_KEYS = ("HOTA", "DetA", "AssA", "LocA")  # TrackEval's names, means over alpha


@dataclass
class MethodResult:
    method: str
    gids: dict[str, dict[int, str]]
    assignments: dict[str, list[Assignment]]
    metrics: dict = field(default_factory=dict)
    watermark_lag_s: float | None = None  # engine methods: see ``SwarmRun``
    stage: LocalStage | None = None  # the local tracks it was run on (``evaluate``)


@dataclass
class LocalStage:
    tracks: dict[str, DroneTracks]
    truth: dict[str, TrackTruth]


def splits_tracks(world: World, method: str) -> bool:
    """Whether ``method`` continues broken local tracks, so can take split ones."""
    return method in ENGINE_MODES and replace(world.swarm.handover, mode=method).continues_tracks


def local_stage(world: World, detections: Mapping[str, MotTable] | None = None,
                split_tracks: bool = True) -> LocalStage:
    """ByteTrack and kinematics on every drone, over the noise model's detections or over
    ``detections`` per drone (frames mode: a detector's output on rendered frames); tracks
    split by the swarm file's identity rules. Ground positions come from the poses each drone
    believes (its telemetry's), not the true ones."""
    identity = world.swarm.handover.identity
    tracks, truth = {}, {}
    for agent, output in world.outputs.items():
        det = output.det if detections is None else detections[agent]
        tracks[agent] = track_drone(agent, output.camera, world.believed_poses[agent], det,
                                    world.frame_rate_hz, split_tracks=split_tracks,
                                    identity=identity)
        truth[agent] = match_tracks_to_truth(tracks[agent].seen(), output.gt, output.gt_to_vehicle,
                                             world.frame_times)
    return LocalStage(tracks, truth)


def run_method(world: World, stage: LocalStage, method: str,
               params: HandoverParams | None = None) -> MethodResult:
    if method == "none":
        gids = {a: {int(t): f"{a}-{int(t)}" for t in set(tr.track_id.tolist())}
                for a, tr in stage.tracks.items()}
        return MethodResult(method, gids, {a: [] for a in gids})
    if method == "reid":
        from sim_fleet.evaluation.reid import run_reid

        gids, assignments = run_reid(world, {a: tr.seen() for a, tr in stage.tracks.items()})
        return MethodResult(method, gids, assignments)
    if method not in ENGINE_MODES:
        raise ValueError(f"unknown method {method!r}; choose from {METHODS}")
    # TrackUpdates feed monitors, not IDs: the in-process reference leaves them out.
    params = params or replace(world.swarm.handover, mode=method, track_update_interval_s=0.0)
    observations = {a: tr.observations_by_time() for a, tr in stage.tracks.items()}
    run = run_in_process(world.swarm, params, [float(t) for t in world.frame_times],
                         lambda agent, t: observations[agent].get(t, []))
    return MethodResult(method, run.gids, run.assignments, watermark_lag_s=run.watermark_lag_s)


def score(world: World, stage: LocalStage, result: MethodResult) -> dict:
    report = score_handovers(world.swarm, stage.truth, result.gids, result.assignments,
                             world.truth)
    # Offline baselines decide with hindsight: no latency, nothing shown live, to speak of.
    online = result.method in ENGINE_MODES
    mot, hota, online_idf1 = global_mot(
        stage.tracks, {a: o.gt for a, o in world.outputs.items()},
        {a: o.gt_to_vehicle for a, o in world.outputs.items()}, result.gids, len(world.frame_times),
        ShownIds(result.assignments) if online else None, [float(t) for t in world.frame_times],
    )
    return {
        "hosr": report.hosr,
        "idf1": mot.idf1,
        "online_idf1": online_idf1 if online else math.nan,
        "corrected": corrected_share(result.assignments, result.gids) if online else math.nan,
        "mota": mot.mota,
        **{key.lower(): value for key, value in hota.means().items() if key in HOTA_KEYS},
        "handovers": report.handovers,
        "false_handovers": report.false_handovers,
        "missed_handovers": report.missed_handovers,
        "transits": report.transits,
        "id_switches": mot.num_switches,
        "latency": latency_summary(report.latencies_s if online else []),
        "per_edge": {
            name: {"transits": c.transits, "hosr": c.hosr, "missed": c.missed, "wrong": c.wrong}
            for name, c in report.per_edge.items()
        },
    }


def evaluate(world: World, methods: tuple[str, ...] = METHODS,
             progress: Callable[[str], None] | None = None,
             detections: Mapping[str, MotTable] | None = None,
             workers: int = 1) -> dict[str, MethodResult]:
    """Each method on its local stage (``splits_tracks``), each stage computed once.

    ``workers`` > 1: the stages, then the methods, run in that many forked processes (the
    results do not depend on it)."""
    splits = {method: splits_tracks(world, method) for method in methods}
    needed = sorted(set(splits.values()), reverse=True)
    if progress:
        for split in needed:
            progress(f"local tracking on every drone{'' if split else ', tracks whole'}")
    stages = dict(zip(needed, run_jobs(
        [partial(local_stage, world, detections, split) for split in needed], workers)))
    if progress:
        for method in methods:
            progress(f"method {method}")
    results = run_jobs([partial(_run_and_score, world, stages[splits[m]], m) for m in methods],
                       workers)
    for result in results:
        result.stage = stages[splits[result.method]]
    return {result.method: result for result in results}


def _run_and_score(world: World, stage: LocalStage, method: str) -> MethodResult:
    result = run_method(world, stage, method)
    result.metrics = score(world, stage, result)
    return result


def nan_to_none(value):
    """JSON has no NaN: rates over zero transits are written as null."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    return value
