"""Relief and gap runs of the simulated fleet (docs/relief.md): the swarm file of a fleet with a
relief drone or a gap station, the ``AGENT@T`` of ``fleet --swap`` / ``--gap``, and what such a
run is scored on besides the HOSR.

- a swap: the vehicles in the outgoing drone's view at its last frame, and how many of them the
  relief gave another gid (``lost``): the goal is none;
- a gap: the vehicles that crossed the empty station after it left, from a neighbour's view
  into the other's, and how many kept their gid (the HOSR across the gap).

A relief's tracks are scored as its station's, from epoch ``RELIEF_EPOCH`` on
(``sim_fleet.fleet.fleet_results``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from handover.topology import Swarm
from sim_fleet.evaluation.harness import LocalStage

RELIEF_EPOCH = 100  # a relief's epoch e is scored as its station's epoch RELIEF_EPOCH + e


@dataclass(frozen=True)
class StationEvent:
    """``--swap`` (a relief takes over ``station`` ``at_s`` s after the run's first frame) or
    ``--gap`` (``station`` leaves then, nobody replaces it)."""

    kind: str  # "swap" or "gap"
    station: str
    at_s: float

    @property
    def relief(self) -> str:
        return f"{self.station}r"


def parse_event(kind: str, text: str, duration_s: float,
                drones: int | None = None) -> StationEvent:
    """``AGENT@T`` of ``--swap`` / ``--gap``; ``ValueError`` naming the bad part. The
    simulated drones are ``uav1`` .. ``uavN`` (``drones``: N, None while not known)."""
    agent, sep, at = text.partition("@")
    try:
        at_s = float(at)
    except ValueError:
        at_s = math.nan
    if not sep or not agent:
        raise ValueError(f"--{kind} {text}: expected AGENT@T (e.g. uav2@60)")
    number = agent[3:] if agent.startswith("uav") else ""
    if not (number.isdigit() and number[0] != "0") or (drones is not None
                                                       and int(number) > drones):
        known = "uav1 .. uavN" if drones is None else f"uav1 .. uav{drones}"
        raise ValueError(f"--{kind} {text}: unknown agent {agent!r} (the drones are {known})")
    if not (math.isfinite(at_s) and 0.0 < at_s < duration_s):
        raise ValueError(f"--{kind} {text}: T must be a time inside the run, in (0, "
                         f"{duration_s:g}) s, got {at!r}")
    return StationEvent(kind, agent, at_s)


def check_event(event: StationEvent, swarm: Swarm) -> None:
    """``ValueError`` when the event names no station of ``swarm``."""
    if event.station not in swarm.agents:
        raise ValueError(f"--{event.kind} {event.station}@{event.at_s:g}: unknown agent "
                         f"{event.station!r} (agents: {', '.join(sorted(swarm.agents))})")


def with_reliefs(mapping: dict[str, Any], reliefs: Mapping[str, str], gaps: tuple[str, ...],
                 endpoints: Mapping[str, str]) -> dict[str, Any]:
    """The swarm file mapping with each relief drone at its station's pose (listening on
    ``endpoints[relief]``) and the gap stations named."""
    tables = {t["id"]: t for t in mapping["agents"]}
    for relief, station in reliefs.items():
        if station not in tables or relief in tables:
            raise ValueError(f"relief {relief} of {station}: need a station of "
                             f"{sorted(tables)} and a new name")
    out = {**mapping, "agents": [*mapping["agents"], *(
        {**tables[station], "id": relief, "relieves": station, "endpoint": endpoints[relief]}
        for relief, station in reliefs.items())]}
    if gaps:
        out["swarm"] = {**mapping["swarm"], "gaps": list(gaps)}
    return out


def swap_figures(stage: LocalStage, gids: Mapping[str, Mapping[int, str]],
                 station: str) -> dict[str, Any]:
    """The vehicles in the outgoing drone's view while both flew the station (from the
    relief's first frame to the outgoing's last): how many the relief tracked with the same
    gid (``kept``), with another (``lost``), or never (``unseen``)."""
    from sim_fleet.fleet.launcher import EPOCH_TRACK_STRIDE  # the launcher imports this module

    tracks, truth, ids = stage.tracks[station].seen(), stage.truth[station], gids[station]
    first_relief = RELIEF_EPOCH * EPOCH_TRACK_STRIDE
    outgoing = tracks.track_id < first_relief
    if not outgoing.any() or outgoing.all():
        return {"in_view": 0, "kept": 0, "lost": 0, "unseen": 0, "came_at_s": None,
                "left_at_s": None}
    came_at, left_at = float(tracks.t[~outgoing].min()), float(tracks.t[outgoing].max())
    last = {int(tid) for tid, t, mine in zip(tracks.track_id, tracks.t, outgoing)
            if mine and t >= came_at}
    kept = lost = unseen = 0
    for vehicle in sorted({truth.vehicle_of[tid] for tid in last if tid in truth.vehicle_of}):
        before = {ids.get(tid) for tid in last if truth.vehicle_of.get(tid) == vehicle}
        after = [tid for tid in truth.tracks_of(vehicle) if tid >= first_relief]
        if not after:
            unseen += 1
        elif ids.get(after[0]) in before:
            kept += 1
        else:
            lost += 1
    return {"in_view": kept + lost + unseen, "kept": kept, "lost": lost, "unseen": unseen,
            "came_at_s": came_at, "left_at_s": left_at}


def gap_figures(swarm: Swarm, stage: LocalStage, gids: Mapping[str, Mapping[int, str]],
                station: str, gone_s: float) -> dict[str, Any]:
    """Per pair of neighbours across ``station`` (``A -> B``, a zone in common), the vehicles
    that B first saw after ``gone_s`` and A saw before, and how many B gave a gid A gave them."""
    pairs = sorted({(a.source, b.target) for a in swarm.declared_edges if a.target == station
                    for b in swarm.declared_edges if b.source == station
                    and a.source != b.target and set(a.zones) & set(b.zones)})
    per_pair, transits, kept = {}, 0, 0
    for source, target in pairs:
        up, down = stage.truth[source], stage.truth[target]
        n = ok = 0
        for vehicle in sorted(set(up.vehicle_of.values()) & set(down.vehicle_of.values())):
            before, after = up.tracks_of(vehicle), down.tracks_of(vehicle)
            entered = down.span[after[0]][0]
            if entered < gone_s or up.span[before[-1]][1] >= entered:
                continue  # not across the gap while it was empty, or not from A to B
            n += 1
            ok += gids[target].get(after[0]) in {gids[source].get(tid) for tid in before}
        per_pair[f"{source}->{target}"] = {"transits": n, "kept": ok}
        transits, kept = transits + n, kept + ok
    return {"pairs": per_pair, "transits": transits, "kept": kept,
            "hosr": kept / transits if transits else None}
