"""Handover metrics from ground truth: HOSR, false and missed handovers, latency, global MOT.

A transit is a vehicle that drove from drone A into drone B across edge A -> B (seen by A's
ground truth first, and inside both footprints in one of the edge's zones) and that both
drones tracked with a confirmed local track. It succeeds when B's first track of the vehicle
carries a global ID that A gave this vehicle: usually that of the A track that had it when
B's track began; where A broke its track of the vehicle and minted a new ID, the older one
passed on is the vehicle's too (the ID it came with from further upstream), and counts. An
ID A gave another vehicle is a false handover, none at all a missed one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.optimize import linear_sum_assignment

from handover.records import Assignment
from handover.topology import Swarm
from sim_fleet.evaluation.local_tracking import DroneTracks
from sim_fleet.evaluation.hota import HotaAccumulator, box_iou
from sim_fleet.evaluation.mot_distances import iou_distance
from sim_fleet.evaluation.mot_metrics import MotAccumulator, summarize
from sim_fleet.evaluation.online_ids import ShownIds
from sim_fleet.evaluation.motformat import MotTable
from sim_fleet.traffic.trajectories import TrajectoryTable
from sim_fleet.evaluation.truth_matching import TrackTruth


EVAL_MIN_VISIBILITY = 0.5  # ground truth less visible than this is "don't care" in MOT scores


@dataclass
class EdgeCounts:
    transits: int = 0
    successes: int = 0
    missed: int = 0  # B minted a new ID
    wrong: int = 0  # B took another vehicle's ID

    @property
    def hosr(self) -> float:
        return self.successes / self.transits if self.transits else math.nan


@dataclass
class HandoverReport:
    per_edge: dict[str, EdgeCounts] = field(default_factory=dict)
    false_handovers: int = 0  # IDs passed to the wrong vehicle (or to a false track)
    handovers: int = 0  # IDs taken from upstream
    latencies_s: list[float] = field(default_factory=list)

    @property
    def transits(self) -> int:
        return sum(c.transits for c in self.per_edge.values())

    @property
    def hosr(self) -> float:
        total = self.transits
        return sum(c.successes for c in self.per_edge.values()) / total if total else math.nan

    @property
    def missed_handovers(self) -> int:
        return sum(c.missed for c in self.per_edge.values())


def _vehicles_crossing(swarm: Swarm, table: TrajectoryTable) -> dict[tuple[str, str], set[int]]:
    """Per edge, the vehicles the ground truth shows driving from the source's view into the
    target's: inside the source's nominal footprint and not the target's before they were
    first inside the target's, then inside both (their true overlap, not the calibrated
    polygon) in one of the edge's zones. A vehicle already in both views when the recording
    begins, or first appearing there, crossed nothing."""
    where = swarm.map.locate(np.column_stack([table.x, table.y]), table.heading,
                             np.ones(len(table), dtype=bool))  # the truth's heading is exact
    ids = np.array([*swarm.zones.ids, None], dtype=object)
    zones = ids[where.zone]  # -1 (no zone) picks the None at the end
    inside = {a: shapely.contains_xy(swarm.footprint(a), table.x, table.y) for a in swarm.agents}
    crossing = {}
    for edge in swarm.edges:
        in_source, in_target = inside[edge.source], inside[edge.target]
        rows = in_source & in_target & np.isin(zones, edge.zones)
        first_in_target = _first_time(table.vehicle_id, table.t, in_target)
        before = table.t < np.array([first_in_target.get(v, -math.inf)
                                     for v in table.vehicle_id.tolist()])
        came_from_source = set(table.vehicle_id[in_source & ~in_target & before].tolist())
        crossing[edge.source, edge.target] = (set(np.unique(table.vehicle_id[rows]).tolist())
                                              & came_from_source)
    return crossing


def _first_time(vehicle: np.ndarray, t: np.ndarray, mask: np.ndarray) -> dict[int, float]:
    """Per vehicle, the first time of its rows where ``mask`` holds."""
    first: dict[int, float] = {}
    for v, tv in zip(vehicle[mask].tolist(), t[mask].tolist()):
        if tv < first.get(v, math.inf):
            first[v] = tv
    return first


@dataclass(frozen=True)
class Transit:
    """One vehicle across one edge: B's first track of it began at ``t_entry`` (data s).

    ``gid_up`` is the ID of A's track that had the vehicle then; ``gids_up`` every ID A gave
    the vehicle (A may have broken its track and minted another). The handover succeeded
    when B's track took one of those: the vehicle's own upstream ID, older or newer.
    """

    edge: str
    vehicle: int
    t_entry: float
    gid_up: str | None
    gid_down: str | None
    assignment: Assignment | None
    gids_up: frozenset[str] = frozenset()

    @property
    def success(self) -> bool:
        return self.gid_down is not None and self.gid_down in self.gids_up


def transits(
    swarm: Swarm,
    truth: dict[str, TrackTruth],
    gids: dict[str, dict[int, str]],
    assignments: dict[str, list[Assignment]],
    truth_table: TrajectoryTable,
) -> list[Transit]:
    """Every transit, counted only for vehicles that drove through the edge's overlap in its
    zones."""
    out = []
    crossing = _vehicles_crossing(swarm, truth_table)
    by_track = {a: {x.local_id: x for x in items} for a, items in assignments.items()}
    for edge in swarm.edges:
        up, down = truth[edge.source], truth[edge.target]
        for vehicle, t_up in up.vehicle_first_seen.items():
            t_down = down.vehicle_first_seen.get(vehicle)
            up_tracks, down_tracks = up.tracks_of(vehicle), down.tracks_of(vehicle)
            if t_down is None or t_down <= t_up or not up_tracks or not down_tracks:
                continue
            if vehicle not in crossing[edge.source, edge.target]:
                continue  # it never drove through this edge's overlap in the edge's direction
            # Shown beside B's ID: the upstream track that had the vehicle when B's began.
            t_entry = down.span[down_tracks[0]][0]
            began = [tid for tid in up_tracks if up.span[tid][0] <= t_entry]
            out.append(Transit(
                f"{edge.source}->{edge.target}", vehicle, t_entry,
                gids[edge.source].get(began[-1] if began else up_tracks[0]),
                gids[edge.target].get(down_tracks[0]), by_track[edge.target].get(down_tracks[0]),
                frozenset(g for tid in up_tracks if (g := gids[edge.source].get(tid)))))
    return out


def score_handovers(
    swarm: Swarm,
    truth: dict[str, TrackTruth],
    gids: dict[str, dict[int, str]],
    assignments: dict[str, list[Assignment]],
    truth_table: TrajectoryTable,
) -> HandoverReport:
    """Transits count only vehicles that drove through the edge's overlap in its zones."""
    report = HandoverReport()
    for edge in swarm.edges:
        report.per_edge.setdefault(f"{edge.source}->{edge.target}", EdgeCounts())
    for transit in transits(swarm, truth, gids, assignments, truth_table):
        counts = report.per_edge[transit.edge]
        counts.transits += 1
        assignment = transit.assignment
        if transit.success:
            counts.successes += 1
            if assignment is not None:
                report.latencies_s.append(assignment.t_decided - assignment.t_entry)
        elif assignment is None or assignment.upstream is None:
            counts.missed += 1
        else:
            counts.wrong += 1
    owners = {
        agent: {
            gids[agent][tid]: v for tid, v in truth[agent].vehicle_of.items() if tid in gids[agent]
        }
        for agent in truth
    }
    for agent, items in assignments.items():
        for a in items:
            if a.upstream is None:
                continue
            report.handovers += 1
            owner = owners[a.upstream].get(a.gid)
            if owner is None or truth[agent].vehicle_of.get(a.local_id) != owner:
                report.false_handovers += 1
    return report


def global_mot(
    tracks: dict[str, DroneTracks],
    gts: dict[str, MotTable],
    gt_to_vehicle: dict[str, dict[int, int]],
    gids: dict[str, dict[int, str]],
    n_frames: int,
    shown: ShownIds | None = None,
    frame_times: Sequence[float] = (),
):
    """IDF1 and CLEAR MOT (a ``MotSummary``) and HOTA (a ``HotaSummary``) over all drones at
    once, global IDs against vehicle IDs; with ``shown`` (and the ``frame_times``, frame
    ``k`` at ``frame_times[k - 1]``) also the online IDF1: each frame scored with the ID it
    showed when it was output (``online_ids``; a late first box with the next frame), in a
    third value (else None).

    Frames are taken drone by drone (all of uav1's, then uav2's, ...), so a vehicle's ID
    change from one drone to the next counts as one ID switch, however long it stays in an
    overlap where both drones see it. IDF1 does not depend on the order.

    Ground-truth boxes less than ``EVAL_MIN_VISIBILITY`` visible (cut by the frame edge or
    under a canopy) are "don't care", as MOTChallenge treats distractors: they are no misses,
    and a prediction that covers one is no false positive (for HOTA too: TrackEval drops
    the predictions matched to distractors the same way).
    """
    acc, hota = MotAccumulator(), HotaAccumulator()
    online = MotAccumulator() if shown is not None else None
    agents = sorted(tracks)
    split_gt = {a: _split(gts[a].frame, n_frames) for a in agents}
    split_tr = {a: _split(tracks[a].frame, n_frames) for a in agents}
    gt_xywh = {a: gts[a].xywh() for a in agents}
    pred_xywh_all = {a: np.hstack([t.xyxy[:, :2], t.xyxy[:, 2:] - t.xyxy[:, :2]])
                     for a, t in tracks.items()}
    for agent in agents:
        for k in range(1, n_frames + 1):
            g, p = split_gt[agent][k], split_tr[agent][k]
            gt, tr = gts[agent], tracks[agent]
            gt_ids = [gt_to_vehicle[agent][int(i)] for i in gt.id[g]]
            pred_ids = _unique_in_frame(
                [gids[agent].get(int(i), f"{agent}-unassigned-{int(i)}") for i in tr.track_id[p]]
            )
            dist = iou_distance(gt_xywh[agent][g], pred_xywh_all[agent][p], 0.5)
            care = gt.visibility[g] >= EVAL_MIN_VISIBILITY
            keep = ~_covers(dist[~care])
            cared = [i for i, c in zip(gt_ids, care) if c]
            kept = [i for i, k in zip(pred_ids, keep) if k]
            acc.update(cared, kept, dist[care][:, keep], frame=(agent, k))
            hota.update(cared, kept, box_iou(gt_xywh[agent][g][care],
                                             pred_xywh_all[agent][p][keep]))
            if online is not None:
                # A late first box is output with the next frame's rows, and its ID then.
                t_now, t_next = frame_times[k - 1], frame_times[min(k, n_frames - 1)]
                live = _unique_in_frame([
                    shown.at(agent, int(i), t_next if late else t_now)
                    or f"{agent}-unassigned-{int(i)}"
                    for i, late in zip(tr.track_id[p].tolist(), tr.late[p].tolist())])
                online.update(cared, [i for i, kept_it in zip(live, keep) if kept_it],
                              dist[care][:, keep], frame=(agent, k))
    return summarize(acc), hota.summarize(), None if online is None else summarize(online).idf1


def _covers(dist: np.ndarray) -> np.ndarray:
    """Which predictions (columns) are matched one-to-one to the given gt rows."""
    covered = np.zeros(dist.shape[1], dtype=bool)
    if dist.size:
        rows, cols = linear_sum_assignment(np.where(np.isfinite(dist), dist, 1e6))
        covered[cols[np.isfinite(dist[rows, cols])]] = True
    return covered


def _unique_in_frame(ids: list[str]) -> list[str]:
    """Two tracks showing one global ID at once: the second copy counts as another ID."""
    seen: dict[str, int] = {}
    out = []
    for gid in ids:
        seen[gid] = seen.get(gid, 0) + 1
        out.append(gid if seen[gid] == 1 else f"{gid}#copy{seen[gid]}")
    return out


def _split(frames: np.ndarray, n_frames: int) -> list[np.ndarray]:
    """Row indices per frame number 0..n_frames (index 0 unused)."""
    order = np.argsort(frames, kind="stable")
    bounds = np.searchsorted(frames[order], np.arange(0, n_frames + 2))
    return [order[bounds[k]:bounds[k + 1]] for k in range(n_frames + 1)]


def latency_summary(latencies: list[float]) -> dict[str, float]:
    """Percentiles of the decision latencies (data s from entry to decision)."""
    quantiles = (50, 95, 99)
    if not latencies:
        return {f"p{q}_s": math.nan for q in quantiles}
    values = np.asarray(latencies)
    return {f"p{q}_s": float(np.percentile(values, q)) for q in quantiles}
