"""Origin-destination matrix and travel times from global trajectories.

Gates (the corridor's entries and exits), in the road frame of the swarm:

- **Ends.** The drones cover the road from ``s_min`` to ``s_max`` (their nominal footprints
  projected on ``s``). A trajectory whose first (last) sighting is on the road within
  ``gate_depth_m`` of one of these ends entered (left) there. Named by the compass direction
  out of the corridor at that end: "west end", "east end" on the simulated corridor.
- **Side roads.** A trajectory whose first (last) sighting is off the road (``|d|`` beyond
  the road edge by ``OFF_ROAD_MARGIN_M``) came from (went into) a side road. Side gates are
  clusters, per side of the road, of such endpoints along ``s`` (gaps over
  ``side_cluster_m`` split them), found in a reference set of trajectories (the ground truth
  when there is one, so estimates are classified against the same gates); named by the
  compass direction of that side, "north side road", with "at s=... m" when a side has more.

On a network of several roads the gates are where its roads cross the edge of the coverage
(``analysis.network_gates``: one per arm, "north arm"), and an endpoint within
``gate_depth_m`` of one entered or left there.

Any other endpoint is unknown: the vehicle was already in view when the recording started,
was still in view when it stopped, or its global ID was lost mid-corridor (a new ID is
minted where a handover failed: without handover every drone boundary is such a place).

A trip is a global trajectory of at least ``min_trip_s`` whose origin and destination are
gates and differ (one that starts and ends at the same gate only passed near it). Travel
time: last minus first sighting. Mean speed: the time mean of the speed (samples are
uniform in time, so it is distance over time). Lane changes: changes between lanes each held
for at least ``lane_hold_s`` on the road (0 = rightmost of its direction, as
``analysis.global_tracks.lane_of``); on a network only between lanes of one road (a turn
onto another road is no lane change).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from analysis.global_tracks import OFF_ROAD_MARGIN_M, GlobalTrajectories
from analysis.network_gates import ArmGate, arm_gates, gate_near
from handover.geodesy import bearing_deg
from handover.topology import Swarm

COMPASS_WORDS = ("north", "north-east", "east", "south-east", "south", "south-west", "west",
                 "north-west")
LANE_CHANGE_BUCKETS = ("0", "1", "2+")


@dataclass(frozen=True)
class OdParams:
    gate_depth_m: float = 30.0  # m along the road from an end of the covered span
    side_cluster_m: float = 40.0  # m along the road between side endpoints of one gate
    min_trip_s: float = 2.0  # s: shorter trajectories are detector noise, not trips
    lane_hold_s: float = 1.0  # s a lane must be held to count a change into it

    def __post_init__(self) -> None:
        for name in ("gate_depth_m", "side_cluster_m", "min_trip_s", "lane_hold_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"od {name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class Gate:
    name: str
    kind: str  # "end" or "side"
    s_m: float  # where it meets the covered road
    side: int = 0  # side roads: +1 left of increasing s, -1 right


@dataclass(frozen=True)
class Trip:
    gid: str
    origin: str | None
    destination: str | None
    t_start: float
    t_end: float
    mean_speed_kmh: float
    lane_changes: int
    drones: int  # distinct drones that saw it

    @property
    def travel_s(self) -> float:
        return self.t_end - self.t_start

    @property
    def complete(self) -> bool:
        return self.origin is not None and self.destination is not None


def _compass(heading_rad: float) -> str:
    return COMPASS_WORDS[round(float(bearing_deg(heading_rad)) / 45.0) % 8]


def footprint_spans(swarm: Swarm) -> dict[str, tuple[float, float]]:
    """Per drone, ``(s_min, s_max)`` (m) of its nominal footprint projected on the road."""
    out = {}
    for agent in sorted(swarm.agents):
        s, _ = swarm.road.to_road(np.asarray(swarm.footprint(agent).exterior.coords))
        out[agent] = (float(s.min()), float(s.max()))
    return out


def covered_span(swarm: Swarm) -> tuple[float, float]:
    """``(s_min, s_max)`` (m): the drones' nominal footprints projected on the road."""
    spans = footprint_spans(swarm).values()
    return min(a for a, _ in spans), max(b for _, b in spans)


def end_gates(swarm: Swarm) -> tuple[Gate, Gate]:
    s_min, s_max = covered_span(swarm)
    road = swarm.road
    start = _compass(float(road.tangent_heading(s_min)) + math.pi)
    end = _compass(float(road.tangent_heading(s_max)))
    if start == end:  # a loop-like road: fall back to the road frame's words
        start, end = "start", "finish"
    return Gate(f"{start} end", "end", s_min), Gate(f"{end} end", "end", s_max)


def _off_road(d: np.ndarray, swarm: Swarm) -> np.ndarray:
    return np.abs(d) > swarm.road.width_m / 2.0 + OFF_ROAD_MARGIN_M


def side_gates(trajectories: GlobalTrajectories, swarm: Swarm,
               params: OdParams = OdParams()) -> tuple[Gate, ...]:
    """Side-road gates from where ``trajectories`` start or end off the road."""
    spans = trajectories.spans()
    ends = np.array([i for _, a, b in spans for i in (a, b - 1)], dtype=np.int64)
    if len(ends) == 0:
        return ()
    off = ends[_off_road(trajectories.d[ends], swarm)]
    gates: list[Gate] = []
    for side in (1, -1):
        s = np.sort(trajectories.s[off[np.sign(trajectories.d[off]) == side]])
        if len(s) == 0:
            continue
        splits = np.flatnonzero(np.diff(s) > params.side_cluster_m) + 1
        clusters = np.split(s, splits)
        for c in clusters:
            s_gate = float(np.median(c))
            word = _compass(float(swarm.road.tangent_heading(s_gate)) + side * math.pi / 2.0)
            name = f"{word} side road"
            if len(clusters) > 1:
                name += f" at s={s_gate:.0f} m"
            gates.append(Gate(name, "side", s_gate, side))
    return tuple(gates)


def corridor_gates(reference: GlobalTrajectories, swarm: Swarm,
                   params: OdParams = OdParams()) -> tuple[Gate, ...]:
    """Both ends and the side roads found in ``reference``."""
    return (*end_gates(swarm), *side_gates(reference, swarm, params))


def od_gates(reference: GlobalTrajectories, swarm: Swarm,
             params: OdParams = OdParams()) -> tuple[Gate, ...] | tuple[ArmGate, ...]:
    """The corridor's gates on one road, the arms' gates on a network."""
    if swarm.roads.single is not None:
        return corridor_gates(reference, swarm, params)
    return arm_gates(swarm)


def _endpoint_gate(tr: GlobalTrajectories, i: int, swarm: Swarm, gates: tuple,
                   params: OdParams) -> str | None:
    if gates and isinstance(gates[0], ArmGate):
        return gate_near(float(tr.x[i]), float(tr.y[i]), gates, params.gate_depth_m)
    return _gate_at(float(tr.s[i]), float(tr.d[i]), swarm, gates, params)


def _gate_at(s: float, d: float, swarm: Swarm, gates: tuple[Gate, ...],
             params: OdParams) -> str | None:
    if _off_road(np.array([d]), swarm)[0]:
        side = 1 if d > 0 else -1
        near = [(abs(s - g.s_m), g.name) for g in gates if g.kind == "side" and g.side == side
                and abs(s - g.s_m) <= params.side_cluster_m]
        return min(near)[1] if near else None
    ends = [g for g in gates if g.kind == "end"]
    for gate in ends:
        if abs(s - gate.s_m) <= params.gate_depth_m:
            return gate.name
    return None


def lane_changes(t: np.ndarray, lane: np.ndarray, hold_s: float,
                 road: np.ndarray | None = None) -> int:
    """Changes between on-road lanes of one road each held at least ``hold_s`` (s); ``road``
    (per sighting, None: all one road) tells a turn onto another road from a lane change."""
    road = np.zeros(len(lane), dtype=np.int64) if road is None else np.asarray(road)
    on = lane >= 0
    t, lane, road = t[on], lane[on], road[on]
    if len(lane) == 0:
        return 0
    starts = np.flatnonzero(np.r_[True, (lane[1:] != lane[:-1]) | (road[1:] != road[:-1])])
    ends = np.r_[starts[1:], len(lane)] - 1
    held = [(road[a], int(lane[a])) for a, b in zip(starts, ends) if t[b] - t[a] >= hold_s]
    return sum(1 for a, b in zip(held, held[1:]) if a[0] == b[0] and a[1] != b[1])


def trips(trajectories: GlobalTrajectories, swarm: Swarm,
          gates: tuple[Gate, ...] | tuple[ArmGate, ...],
          params: OdParams = OdParams()) -> list[Trip]:
    """Every global trajectory of at least ``min_trip_s``, with its origin and destination
    (None: unknown) and the same gate twice reported as unknown at both ends."""
    out = []
    tr = trajectories
    for gid, a, b in tr.spans():
        if tr.t[b - 1] - tr.t[a] < params.min_trip_s:
            continue
        origin = _endpoint_gate(tr, a, swarm, gates, params)
        destination = _endpoint_gate(tr, b - 1, swarm, gates, params)
        if origin is not None and origin == destination:
            origin = destination = None
        out.append(Trip(gid, origin, destination, float(tr.t[a]), float(tr.t[b - 1]),
                        float(np.mean(tr.speed_kmh[a:b])),
                        lane_changes(tr.t[a:b], tr.lane[a:b], params.lane_hold_s,
                                     None if tr.road is None else tr.road[a:b]),
                        len(set(tr.drone[a:b].tolist()))))
    return out


def _bucket(changes: int) -> str:
    return LANE_CHANGE_BUCKETS[min(changes, len(LANE_CHANGE_BUCKETS) - 1)]


def _stats(items: list[Trip]) -> dict:
    return {"trips": len(items),
            "travel_time_s": round(float(np.mean([t.travel_s for t in items])), 2),
            "mean_speed_kmh": round(float(np.mean([t.mean_speed_kmh for t in items])), 2)}


def od_summary(all_trips: list[Trip], gates: tuple[Gate, ...] | tuple[ArmGate, ...]) -> dict:
    """The OD matrix (complete trips), per pair and per lane-change count: trips, mean travel
    time and mean speed; and the counts of incomplete trajectories. JSON-able."""
    names = [g.name for g in gates]
    complete = [t for t in all_trips if t.complete]
    matrix = {o: {d: 0 for d in names if d != o} for o in names}
    for trip in complete:
        matrix[trip.origin][trip.destination] += 1
    pairs = []
    by_pair: dict[tuple[str, str], list[Trip]] = {}
    for trip in complete:
        by_pair.setdefault((trip.origin, trip.destination), []).append(trip)
    for (o, d), items in sorted(by_pair.items()):
        pairs.append({"origin": o, "destination": d, "lane_changes": "all", **_stats(items)})
        buckets: dict[str, list[Trip]] = {}
        for trip in items:
            buckets.setdefault(_bucket(trip.lane_changes), []).append(trip)
        for bucket in LANE_CHANGE_BUCKETS:
            if bucket in buckets:
                pairs.append({"origin": o, "destination": d, "lane_changes": bucket,
                              **_stats(buckets[bucket])})
    kinds = Counter((t.origin is None) + (t.destination is None) for t in all_trips)
    return {"gates": names, "matrix": matrix, "trips": len(complete),
            "multi_drone_trips": sum(t.drones > 1 for t in complete),
            "one_end_unknown": kinds[1], "both_ends_unknown": kinds[2], "pairs": pairs}


def od_error(estimate: dict, truth: dict) -> dict:
    """Cell-by-cell difference of two ``od_summary`` matrices over the truth's gates:
    ``abs_error`` (trips), ``error_share`` (of the true trips; None without any)."""
    err = 0
    for o, row in truth["matrix"].items():
        for d, n in row.items():
            err += abs(estimate["matrix"].get(o, {}).get(d, 0) - n)
    total = truth["trips"]
    return {"abs_error": err, "error_share": err / total if total else None}
