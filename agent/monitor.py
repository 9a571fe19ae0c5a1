"""``skyrelay monitor``: the global IDs of a swarm, live, from any agents on the network.

    skyrelay monitor --swarm deploy/swarm-3.toml            # connects to every agent's endpoint
    skyrelay monitor --swarm corridor3 --connect tcp/10.0.0.2:7447 --json | jq .

A passive Zenoh peer (``protocol.zenoh_bus.SwarmListener``) on ``skyrelay/<swarm>/*/tracks``,
``*/claims/*``, ``*/telemetry`` and the liveliness tokens. It keeps a table of the vehicles in
view (global ID, drone, speed km/h, heading, moving or stopped, handovers so far), redrawn in
place when stdout is a terminal and cut to its height (the header stays; a last row says how
many more), and prints the stream of events in data-time order (``EventOrder``): each handover
(a claim: the downstream drone took the upstream's ID), each correction (a vehicle's
provisional ID, shown from its first frame with a ``?``, was not the one its decision gave),
each drone coming up or going away and each drone whose telemetry goes stale or comes back. A
vehicle slower than ``analysis.status.STOPPED_BELOW_KMH`` reads stopped. ``--json`` prints one
JSON object per line instead: ``{"event": "handover" | "correction" | "tracks" | "peer" |
"telemetry", ...}``. ``--web [HOST:]PORT`` also serves the live map of the swarm
(``agent.web_map``, ``agent.live_map``).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from agent.command import CliError
from analysis.status import status_word
from handover.geodesy import bearing_deg
from handover.messages import (Claim, Correction, InboxItem, PeerState, TelemetryHealth,
                               TrackState, TrackUpdate)
from handover.topology import Swarm

NAME = "monitor"
HELP = "show the global IDs of a swarm live: vehicles, drones and handovers"
POLL_S = 0.1  # how often the listener's queue is drained
REDRAW_S = 0.5  # how often the table is redrawn on a terminal
RECENT_EVENTS = 12  # events shown under the live table
REORDER_HOLD_S = 2.0  # wall s an event line waits for earlier ones from slower drones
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
        self.corrections = 0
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
            elif isinstance(item, Correction):
                self.corrections += 1
                events.append({"event": "correction", "t": item.t, "drone": item.sender,
                               "local_id": item.local_id, "from_gid": item.provisional,
                               "to_gid": item.gid, "t_entry": item.t_entry})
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
                seen = _Seen(drone, update.t, track)
                key = vehicle_key(seen)
                if key not in best or update.t > best[key].t:
                    best[key] = seen
        return [best[k] for k in sorted(best)]

    def table(self, max_rows: int | None = None) -> str:
        """The header, a row per vehicle in view and a summary line; at most ``max_rows``
        vehicle rows (the last of them then says how many more there are), so the header
        stays on a terminal of fixed height."""
        rows = [(f"{'global ID':<16} {'drone':<8} {'km/h':>6} {'heading':>9} {'state':<8} "
                f"{'handovers':>9}")]
        vehicles = self.vehicles()
        shown = vehicles
        if max_rows is not None and len(vehicles) > max(1, max_rows):
            shown = vehicles[:max(1, max_rows) - 1]
        for seen in shown:
            s = seen.track
            bearing = bearing_deg(s.heading)
            kmh = s.speed * MPS_TO_KMH
            label = f"{s.gid}?" if s.gid and s.provisional else s.gid or "(pending)"
            rows.append(
                f"{label:<16} {seen.drone:<8} {kmh:6.1f} "
                f"{bearing:5.0f} {COMPASS[round(bearing / 45.0) % 8]:<3} "
                f"{status_word(kmh, s.moving):<8} {self.handovers[s.gid or '']:9d}")
        if len(shown) < len(vehicles):
            rows.append(f"... {len(vehicles) - len(shown)} more vehicles")
        drones = " ".join(f"{a}:{'up' if up else 'DOWN'}{',STALE' if self.stale.get(a) else ''}"
                          for a, up in sorted(self.alive.items()))
        total = sum(self.handovers.values())
        rows.append(f"{len(vehicles)} vehicles in view (? provisional), {total} handovers, "
                    f"{self.corrections} corrections; drones {drones}")
        return "\n".join(rows)


def vehicle_key(seen: _Seen) -> str:
    """A vehicle's key in view: its global ID, or ``drone:local_id`` while it has none."""
    return seen.track.gid or f"{seen.drone}:{seen.track.local_id}"


def _vehicle_json(s: TrackState) -> dict:
    return {"gid": s.gid, "provisional": bool(s.provisional), "local_id": s.local_id,
            "x": round(s.x, 2), "y": round(s.y, 2),
            "speed_kmh": round(s.speed * MPS_TO_KMH, 2),
            "heading_deg": round(bearing_deg(s.heading), 1), "moving": s.moving}


def event_line(event: dict) -> str | None:
    """One human line for an event (None for the track updates the table shows)."""
    if event["event"] == "handover":
        return (f"t={event['t']:9.2f}  handover {event['gid']:<14} {event['from']} -> "
                f"{event['to']} (local track {event['local_id']})")
    if event["event"] == "correction":
        return (f"t={event['t']:9.2f}  correction {event['from_gid']} -> {event['to_gid']} on "
                f"{event['drone']} (local track {event['local_id']}, entered at "
                f"t={event['t_entry']:.2f})")
    if event["event"] == "telemetry":
        if not event["changed"]:
            return None
        age = "no pose" if event["pose_age_s"] is None else f"pose {event['pose_age_s']:.1f} s old"
        state = f"telemetry stale ({age})" if event["stale"] else "telemetry back"
        return f"t={event['t']:9.2f}  drone {event['drone']} {state}"
    if event["event"] == "peer":
        return f"{'':13}drone {event['agent']} {'up' if event['alive'] else 'went away'}"
    return None


class EventOrder:
    """Events put back in data-time order. A handover's time is its vehicle's entry into the
    overlap, and it is decided when the upstream's watermark allows, so drones' claims arrive
    out of that order; a drone's coming and going takes the newest data time seen. The stream
    holds each line ``hold_s`` wall seconds and prints what is due sorted; the live table keeps
    its latest ``RECENT_EVENTS`` sorted."""

    def __init__(self, hold_s: float = REORDER_HOLD_S) -> None:
        self.hold_s = hold_s
        self._held: list[tuple[float, int, float, str]] = []  # (t, arrival, wall, line)
        self._arrivals = 0
        self.newest_t = -math.inf

    def add(self, event: dict, line: str, wall: float) -> None:
        t = event.get("t", self.newest_t)
        self.newest_t = max(self.newest_t, t)
        self._arrivals += 1
        self._held.append((t, self._arrivals, wall, line))

    def due(self, wall: float) -> list[str]:
        """The lines held ``hold_s`` or longer (all of them with ``wall=inf``), in time order:
        each line once a line that arrived before it is due, so none is passed by a later one."""
        self._held.sort()
        ripe = [h for h in self._held if wall - h[2] >= self.hold_s]
        if not ripe:
            return []
        cut = max(h[0] for h in ripe)
        out = [h for h in self._held if h[0] <= cut]
        self._held = [h for h in self._held if h[0] > cut]
        return [h[3] for h in out]

    def recent(self, n: int = RECENT_EVENTS) -> list[str]:
        """The ``n`` latest arrivals, in time order (the live table's view; nothing leaves)."""
        self._held = sorted(self._held, key=lambda h: h[1])[-n:]
        return [h[3] for h in sorted(self._held)]


def table_rows(terminal_lines: int) -> int:
    """Vehicle rows that fit a terminal ``terminal_lines`` high under the live redraw: the
    header, the summary, a blank line and the recent events, and the cursor's last line."""
    return max(1, terminal_lines - 4 - RECENT_EVENTS)


def watch(listener, monitor: Monitor, stop: threading.Event, *, out: TextIO,
          as_json: bool = False, live_table: bool = False,
          duration_s: float | None = None, clock=time.monotonic,
          terminal_lines=lambda: shutil.get_terminal_size().lines,
          on_ingest: Callable[[Monitor, list[dict], float], None] | None = None,
          banner: str | None = None) -> None:
    """Drain ``listener`` (a ``SwarmListener``) into ``monitor`` until ``stop`` or
    ``duration_s`` (wall s). Prints each event as a line (JSON with ``as_json``), in data-time
    order (``EventOrder``); with ``live_table`` redraws the table in place, cut to the
    terminal's height, with the latest events under it and ``banner`` over it (the redraw
    clears the screen). ``on_ingest(monitor, events, wall)`` follows every drain (the live
    web map's snapshot)."""
    end = None if duration_s is None else clock() + duration_s
    order = EventOrder()
    next_draw = 0.0
    while not stop.is_set() and (end is None or clock() < end):
        now = clock()
        events = monitor.ingest(listener.poll())
        for event in events:
            line = json.dumps(event) if as_json else event_line(event)
            if line is not None:
                order.add(event, line, now)
        if on_ingest is not None:
            on_ingest(monitor, events, now)
        if live_table:
            if now >= next_draw:
                top = "" if banner is None else banner + "\n"
                table = monitor.table(max_rows=table_rows(terminal_lines()) - (banner is not None))
                print(CLEAR_SCREEN + top + table + "\n\n" + "\n".join(order.recent()),
                      file=out, flush=True)
                next_draw = now + REDRAW_S
        else:
            for line in order.due(now):
                print(line, file=out, flush=True)
        stop.wait(POLL_S)
    if not live_table:
        for line in order.due(math.inf):
            print(line, file=out, flush=True)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True,
                        help="swarm name, or a swarm file whose agents' endpoints are used")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint of an agent (repeatable), e.g. tcp/10.0.0.2:7447")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--zenoh-config", help="Zenoh config profile (JSON5), e.g. deploy/ TLS")
    parser.add_argument("--web", metavar="[HOST:]PORT",
                        help="also serve the live map at http://HOST:PORT/ (host default "
                        "127.0.0.1; port 0: any free one) and its state at /api/state")


def _target(args) -> tuple[str, list[str], Swarm | None]:
    path = Path(args.swarm)
    if path.suffix == ".toml" or path.exists():
        from agent.config import ConfigError, load_swarm_file

        try:
            swarm = load_swarm_file(path)
        except ConfigError as e:
            raise CliError(str(e)) from e
        endpoints = [a.endpoint for _, a in sorted(swarm.agents.items()) if a.endpoint]
        return swarm.name, args.connect or endpoints, swarm
    return args.swarm, args.connect, None


def start_web_map(address: str, swarm_name: str, swarm: Swarm | None):
    """The live map's state and its server at ``address`` (``[HOST:]PORT``); ``CliError``
    naming a bad or busy address."""
    from agent.live_map import LiveMap, main_road
    from agent.web_map import WebMap, parse_web_address, swarm_geometry

    try:
        host_port = parse_web_address(address)
    except ValueError as e:
        raise CliError(str(e)) from e
    roads = {} if swarm is None else {k: f for k, f in swarm.roads.segments.items()
                                      if k not in swarm.roads.unbounded}
    live = LiveMap(swarm_name, tuple(sorted(swarm.agents)) if swarm else (), main_road(roads))
    try:
        server = WebMap(host_port, swarm_geometry(swarm), live.state)
    except ValueError as e:
        raise CliError(str(e)) from e
    return live, server


def run(args: argparse.Namespace) -> int:
    from protocol.zenoh_bus import SwarmListener, ZenohOpenError

    name, connect, swarm = _target(args)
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
    live_map, web = (None, None) if args.web is None else start_web_map(args.web, name, swarm)
    try:
        listener = SwarmListener(name, connect, base_json5=base)
    except (ValueError, ZenohOpenError) as e:
        if web is not None:
            web.close()
        raise CliError(str(e)) from e
    banner = None
    if web is not None:
        banner = f"live map: {web.url}"
        print(banner, file=sys.stderr, flush=True)
    monitor = Monitor()
    try:
        watch(listener, monitor, threading.Event(), out=sys.stdout, as_json=args.json,
              live_table=sys.stdout.isatty() and not args.json, duration_s=args.duration,
              banner=banner, on_ingest=None if live_map is None else live_map.update)
    except KeyboardInterrupt:
        pass  # Ctrl-C ends the watch; the final table follows
    finally:
        listener.close()
        if web is not None:
            web.close()
    if not args.json:
        print(monitor.table())
    return 0
