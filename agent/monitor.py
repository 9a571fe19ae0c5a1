"""``skyrelay monitor``: the global IDs of a swarm, live, from any agents on the network.

    skyrelay monitor --swarm deploy/swarm-3.toml            # connects to every agent's endpoint
    skyrelay monitor --swarm corridor3 --connect tcp/10.0.0.2:7447 --json | jq .

A passive Zenoh peer (``protocol.zenoh_bus.SwarmListener``) on ``skyrelay/<swarm>/*/tracks``,
``*/claims/*``, ``*/telemetry`` and the liveliness tokens. It keeps a table of the vehicles in
view (global ID, drone, speed km/h, heading, moving or stopped, handovers so far), redrawn in
place when stdout is a terminal, and prints the stream of events: each handover (a claim: the
downstream drone took the upstream's ID), each drone coming up or going away and each drone
whose telemetry goes stale or comes back. ``--json`` prints one JSON object per line instead:
``{"event": "handover" | "tracks" | "peer" | "telemetry", ...}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from agent.command import CliError
from handover.geodesy import bearing_deg
from handover.messages import (Claim, InboxItem, PeerState, TelemetryHealth, TrackState,
                               TrackUpdate)

NAME = "monitor"
HELP = "show the global IDs of a swarm live: vehicles, drones and handovers"
POLL_S = 0.1  # how often the listener's queue is drained
REDRAW_S = 0.5  # how often the table is redrawn on a terminal
RECENT_EVENTS = 12  # events shown under the live table
CLEAR_SCREEN = "\x1b[H\x1b[2J"
STALE_S = 3.0  # data s: a drone's tracks older than this behind its newest are not shown
MPS_TO_KMH = 3.6
COMPASS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")


@dataclass
class _Seen:
    drone: str
    t: float
    track: TrackState


class Monitor:
    """Folds tracks, claims and liveliness into a vehicle table and a list of events."""

    def __init__(self) -> None:
        self.latest: dict[str, TrackUpdate] = {}  # per drone
        self.handovers: Counter[str] = Counter()
        self.alive: dict[str, bool] = {}
        self.stale: dict[str, bool] = {}  # per drone: its telemetry's newest word
        self.events = 0

    def ingest(self, items: list[InboxItem]) -> list[dict]:
        """Take received items; return the events they make (JSON-able dicts)."""
        events: list[dict] = []
        for item in items:
            if isinstance(item, TrackUpdate):
                previous = self.latest.get(item.sender)
                if previous is None or item.t >= previous.t:
                    self.latest[item.sender] = item
                events.append({"event": "tracks", "drone": item.sender, "t": item.t,
                               "vehicles": [_vehicle_json(s) for s in item.tracks]})
            elif isinstance(item, Claim):
                self.handovers[item.gid] += 1
                events.append({"event": "handover", "t": item.t, "gid": item.gid,
                               "from": item.receiver, "to": item.sender,
                               "local_id": item.local_id})
            elif isinstance(item, TelemetryHealth):
                changed = self.stale.get(item.sender, False) != item.stale
                self.stale[item.sender] = item.stale
                events.append({"event": "telemetry", "drone": item.sender, "t": item.t,
                               "stale": item.stale, "changed": changed,
                               "pose_age_s": item.pose_age_s, "rx_age_s": item.rx_age_s,
                               "frame_rate_hz": item.frame_rate_hz,
                               "stale_frames": item.stale_frames,
                               "bad_packets": item.bad_packets,
                               "unsigned_packets": item.unsigned_packets,
                               "bad_signatures": item.bad_signatures})
            elif isinstance(item, PeerState):
                self.alive[item.agent] = item.alive
                events.append({"event": "peer", "agent": item.agent, "alive": item.alive})
        self.events += len(events)
        return events

    def vehicles(self) -> list[_Seen]:
        """The vehicles in view now: per global ID its most recent sighting (pending tracks,
        with no global ID yet, under their drone's local ID)."""
        newest = max((u.t for u in self.latest.values()), default=0.0)
        best: dict[str, _Seen] = {}
        for drone, update in sorted(self.latest.items()):
            if newest - update.t > STALE_S:
                continue
            for track in update.tracks:
                key = track.gid or f"{drone}:{track.local_id}"
                if key not in best or update.t > best[key].t:
                    best[key] = _Seen(drone, update.t, track)
        return [best[k] for k in sorted(best)]

    def table(self) -> str:
        rows = [(f"{'global ID':<16} {'drone':<8} {'km/h':>6} {'heading':>9} {'state':<8} "
                f"{'handovers':>9}")]
        for seen in self.vehicles():
            s = seen.track
            bearing = bearing_deg(s.heading)
            rows.append(
                f"{s.gid or '(pending)':<16} {seen.drone:<8} {s.speed * MPS_TO_KMH:6.1f} "
                f"{bearing:5.0f} {COMPASS[round(bearing / 45.0) % 8]:<3} "
                f"{'moving' if s.moving else 'stopped':<8} {self.handovers[s.gid or '']:9d}")
        drones = " ".join(f"{a}:{'up' if up else 'DOWN'}{',STALE' if self.stale.get(a) else ''}"
                          for a, up in sorted(self.alive.items()))
        total = sum(self.handovers.values())
        rows.append(f"{len(rows) - 1} vehicles in view, {total} handovers; drones {drones}")
        return "\n".join(rows)


def _vehicle_json(s: TrackState) -> dict:
    return {"gid": s.gid, "local_id": s.local_id, "x": round(s.x, 2), "y": round(s.y, 2),
            "speed_kmh": round(s.speed * MPS_TO_KMH, 2),
            "heading_deg": round(bearing_deg(s.heading), 1), "moving": s.moving}


def event_line(event: dict) -> str | None:
    """One human line for an event (None for the track updates the table shows)."""
    if event["event"] == "handover":
        return (f"t={event['t']:9.2f}  handover {event['gid']:<14} {event['from']} -> "
                f"{event['to']} (local track {event['local_id']})")
    if event["event"] == "telemetry":
        if not event["changed"]:
            return None
        age = "no pose" if event["pose_age_s"] is None else f"pose {event['pose_age_s']:.1f} s old"
        state = f"telemetry stale ({age})" if event["stale"] else "telemetry back"
        return f"t={event['t']:9.2f}  drone {event['drone']} {state}"
    if event["event"] == "peer":
        return f"{'':13}drone {event['agent']} {'up' if event['alive'] else 'went away'}"
    return None


def watch(listener, monitor: Monitor, stop: threading.Event, *, out: TextIO,
          as_json: bool = False, live_table: bool = False,
          duration_s: float | None = None) -> None:
    """Drain ``listener`` (a ``SwarmListener``) into ``monitor`` until ``stop`` or
    ``duration_s`` (wall s). Prints each event as a line (JSON with ``as_json``); with
    ``live_table`` redraws the table in place with the latest events under it."""
    end = None if duration_s is None else time.monotonic() + duration_s
    recent: deque[str] = deque(maxlen=RECENT_EVENTS)
    next_draw = 0.0
    while not stop.is_set() and (end is None or time.monotonic() < end):
        for event in monitor.ingest(listener.poll()):
            line = json.dumps(event) if as_json else event_line(event)
            if line is None:
                continue
            if live_table:
                recent.append(line)
            else:
                print(line, file=out, flush=True)
        if live_table and time.monotonic() >= next_draw:
            print(CLEAR_SCREEN + monitor.table() + "\n\n" + "\n".join(recent), file=out,
                  flush=True)
            next_draw = time.monotonic() + REDRAW_S
        stop.wait(POLL_S)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True,
                        help="swarm name, or a swarm file whose agents' endpoints are used")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint of an agent (repeatable), e.g. tcp/10.0.0.2:7447")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--zenoh-config", help="Zenoh config profile (JSON5), e.g. deploy/ TLS")


def _target(args) -> tuple[str, list[str]]:
    path = Path(args.swarm)
    if path.suffix == ".toml" or path.exists():
        from agent.config import ConfigError, load_swarm_file

        try:
            swarm = load_swarm_file(path)
        except ConfigError as e:
            raise CliError(str(e)) from e
        endpoints = [a.endpoint for _, a in sorted(swarm.agents.items()) if a.endpoint]
        return swarm.name, args.connect or endpoints
    return args.swarm, args.connect


def run(args: argparse.Namespace) -> int:
    from protocol.zenoh_bus import SwarmListener, ZenohOpenError

    name, connect = _target(args)
    if not connect:
        raise CliError("nothing to connect to: give --connect ENDPOINT or a swarm file with "
                       "agent endpoints")
    if args.duration is not None and not args.duration > 0:
        raise CliError(f"--duration must be > 0 s, got {args.duration!r}")
    base = None
    if args.zenoh_config:
        try:
            base = Path(args.zenoh_config).read_text(encoding="utf-8")
        except OSError as e:
            raise CliError(f"{args.zenoh_config}: cannot read: {e.strerror or e}") from e
    try:
        listener = SwarmListener(name, connect, base_json5=base)
    except (ValueError, ZenohOpenError) as e:
        raise CliError(str(e)) from e
    live = sys.stdout.isatty() and not args.json
    monitor = Monitor()
    try:
        watch(listener, monitor, threading.Event(), out=sys.stdout, as_json=args.json,
              live_table=live, duration_s=args.duration)
    except KeyboardInterrupt:
        pass  # Ctrl-C ends the watch; the final table follows
    finally:
        listener.close()
    if not args.json:
        print(monitor.table())
    return 0
