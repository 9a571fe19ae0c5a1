"""The live map's state: what ``skyrelay monitor --web`` serves as ``GET /api/state``.

``LiveMap.update`` runs in the monitor's watch loop after each ``Monitor.ingest``, with the
events that ingest made; it builds a JSON-able snapshot (``state``) that the web server's
threads only read, so nothing the loop mutates is shared with them:

- ``vehicles``: the monitor's vehicles in view (one per global ID, ``Monitor.vehicles``), each
  with its drone, ground position, speed, heading, handovers and a trail of its last
  ``TRAIL_S`` data seconds. ``provisional``: its ID is the best guess of a drone whose entry
  decision is still to come (``handover.provisional``); the decision's ID, when another,
  follows as a correction.
- ``drones``: per drone its liveliness (``alive``: true, false or null before any word), the
  wall seconds since its last message (``last_message_age_s``), how far its data time trails
  the swarm's newest (``lag_s``), and from its newest telemetry health message (null before
  one) how far its pose trails its frames (``pose_age_s``), whether that is past its bound
  (``telemetry_stale``: it then holds its tracks) and its frame rate (``frame_rate_hz``).
- ``events``: the latest handovers, corrections (a drone's local track whose global ID changed
  from one ID to another), drones coming and going and their telemetry going stale or coming
  back, in data-time order.
- ``time_space``: per vehicle on the main road (the longest bounded road segment) its
  distance along it against data time, for the last ``TIME_SPACE_S`` data seconds; without
  roads, per vehicle the distance it travelled.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from agent.monitor import MPS_TO_KMH, Monitor, vehicle_key
from handover.geodesy import bearing_deg
from handover.road import RoadFrame

TRAIL_S = 20.0  # data s of trail drawn behind each vehicle
TIME_SPACE_S = 60.0  # data s the time-space diagram shows
EVENTS_KEPT = 50
HISTORY_STEP_S = 0.5  # data s between a vehicle's trail points
SNAPSHOT_S = 0.5  # wall s between snapshots: the page polls every 500 ms
NDIGITS = 2


@dataclass
class _History:
    points: deque = field(default_factory=deque)  # (t, x, y, distance; None: off road), rounded
    travelled_m: float = 0.0


def main_road(segments: dict[str, RoadFrame]) -> tuple[str, RoadFrame] | None:
    """The longest road segment (the time-space diagram's axis), or None without roads."""
    if not segments:
        return None
    name = max(segments, key=lambda k: (segments[k].length_m, k))
    return name, segments[name]


class LiveMap:
    """Snapshots of the monitor for the web page (see the module doc)."""

    def __init__(self, swarm_name: str, drones: tuple[str, ...] = (),
                 road: tuple[str, RoadFrame] | None = None) -> None:
        self.swarm_name = swarm_name
        self.known_drones = tuple(drones)
        self.road = road
        self._history: dict[str, _History] = {}
        self._gid_of: dict[str, dict[int, str]] = {}  # per drone: local id -> global ID
        self._events: deque[dict] = deque(maxlen=EVENTS_KEPT)
        self._last_wall: dict[str, float] = {}
        self._telemetry: dict[str, dict] = {}  # per drone: its newest telemetry event
        self._next_snapshot = -math.inf
        self._lock = threading.Lock()
        self._state: dict = self._snapshot(Monitor(), [], 0.0)

    def update(self, monitor: Monitor, events: list[dict], wall: float) -> None:
        """Fold the events of one ``monitor.ingest``; take a new snapshot at ``wall`` once
        ``SNAPSHOT_S`` have passed since the last (the page reads no faster)."""
        for event in events:
            kind = event["event"]
            if kind == "tracks":
                self._last_wall[event["drone"]] = wall
                self._corrections(event)
            elif kind == "handover":
                self._last_wall[event["to"]] = wall
                self._events.append({k: event[k] for k in ("event", "t", "gid", "from", "to")})
            elif kind == "telemetry":
                self._last_wall[event["drone"]] = wall
                self._telemetry[event["drone"]] = event
                if event["changed"]:  # stale, or back
                    self._events.append({k: event[k] for k in ("event", "t", "drone", "stale",
                                                               "pose_age_s")})
            elif kind == "peer":
                self._events.append({**event, "t": _newest_t(monitor)})
        seen = monitor.vehicles()
        self._record_trails(seen, _newest_t(monitor))
        if wall >= self._next_snapshot:
            self._next_snapshot = wall + SNAPSHOT_S
            state = self._snapshot(monitor, seen, wall)
            with self._lock:
                self._state = state

    def state(self) -> dict:
        with self._lock:
            return self._state

    def _corrections(self, event: dict) -> None:
        """A correction: a local track in this update under another global ID than in its
        drone's previous one (tracks that left the view are forgotten)."""
        before = self._gid_of.get(event["drone"], {})
        now: dict[int, str] = {}
        for v in event["vehicles"]:
            was = before.get(v["local_id"])
            if v["gid"] is not None and was is not None and was != v["gid"]:
                self._events.append({"event": "correction", "t": event["t"],
                                     "drone": event["drone"], "local_id": v["local_id"],
                                     "from_gid": was, "to_gid": v["gid"]})
            gid = v["gid"] or was
            if gid is not None:
                now[v["local_id"]] = gid
        self._gid_of[event["drone"]] = now

    def _record_trails(self, seen: list, newest: float) -> None:
        """A point per vehicle every ``HISTORY_STEP_S`` of data time; the oldest beyond
        ``TIME_SPACE_S`` go."""
        fresh = [s for s in seen if (h := self._history.get(vehicle_key(s))) is None
                 or not h.points or s.t - h.points[-1][0] >= HISTORY_STEP_S]
        along = self._along_road(np.array([[s.track.x, s.track.y] for s in fresh]))
        for s, s_road in zip(fresh, along):
            history = self._history.setdefault(vehicle_key(s), _History())
            if history.points:
                _, x0, y0, _ = history.points[-1]
                history.travelled_m += math.hypot(s.track.x - x0, s.track.y - y0)
            distance = history.travelled_m if self.road is None else s_road
            history.points.append((round(s.t, NDIGITS), round(s.track.x, NDIGITS),
                                   round(s.track.y, NDIGITS),
                                   None if distance is None else round(distance, NDIGITS)))
        for key in list(self._history):
            points = self._history[key].points
            while points and newest - points[0][0] > TIME_SPACE_S:
                points.popleft()
            if not points:
                del self._history[key]

    def _along_road(self, xy: np.ndarray) -> list[float | None]:
        """``s`` on the main road of each point on it; None off it (a cross street's
        vehicle has no place on the diagram's axis) or without a road."""
        if self.road is None or len(xy) == 0:
            return [None] * len(xy)
        frame = self.road[1]
        s, d = frame.to_road(xy)
        on_road = (np.abs(d) <= frame.width_m / 2.0) & (s >= 0.0) & (s <= frame.length_m)
        return [float(v) if on else None for v, on in zip(s, on_road)]

    def _snapshot(self, monitor: Monitor, seen_now: list, wall: float) -> dict:
        newest = _newest_t(monitor)
        vehicles = []
        for seen in seen_now:
            s = seen.track
            points = self._history.get(vehicle_key(seen), _History()).points
            vehicles.append({
                "key": vehicle_key(seen), "gid": s.gid, "provisional": bool(s.provisional),
                "drone": seen.drone, "local_id": s.local_id, "t": seen.t,
                "x": round(s.x, NDIGITS), "y": round(s.y, NDIGITS),
                "speed_kmh": round(s.speed * MPS_TO_KMH, NDIGITS),
                "heading_deg": round(bearing_deg(s.heading), 1), "moving": s.moving,
                "handovers": monitor.handovers[s.gid or ""],
                "trail": [*((x, y) for t, x, y, _ in points if newest - t <= TRAIL_S
                            and t < seen.t), (round(s.x, NDIGITS), round(s.y, NDIGITS))]})
        names = sorted({*self.known_drones, *monitor.alive, *monitor.latest})
        drones = []
        for name in names:
            update = monitor.latest.get(name)
            last = self._last_wall.get(name)
            health = self._telemetry.get(name, {})
            drones.append({
                "id": name, "alive": monitor.alive.get(name),
                "last_message_age_s": None if last is None else round(wall - last, NDIGITS),
                "lag_s": None if update is None else round(newest - update.t, NDIGITS),
                "pose_age_s": health.get("pose_age_s"),
                "telemetry_stale": health.get("stale"),
                "frame_rate_hz": health.get("frame_rate_hz"),
                "vehicles": sum(v["drone"] == name for v in vehicles)})
        series = [{"key": key, "gid": None if ":" in key else key,  # pending: drone:local
                   "points": [(t, d) for t, _, _, d in h.points if d is not None]}
                  for key, h in sorted(self._history.items())
                  if any(p[3] is not None for p in h.points)]
        return {
            "swarm": self.swarm_name, "t": newest if monitor.latest else None,
            "counts": {"vehicles": len(vehicles), "drones": len(drones),
                       "handovers": sum(monitor.handovers.values())},
            "vehicles": vehicles, "drones": drones,
            "events": sorted(self._events, key=lambda e: e["t"]),
            "time_space": {"road": None if self.road is None else self.road[0],
                           "window_s": TIME_SPACE_S, "series": series},
        }


def _newest_t(monitor: Monitor) -> float:
    return max((u.t for u in monitor.latest.values()), default=0.0)
