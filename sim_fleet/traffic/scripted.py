"""Scripted traffic without SUMO: vehicles on piecewise-linear paths, seen by ideal trackers.

For the demo and for unit tests of the handover: each drone "tracks" every vehicle inside its
footprint perfectly, except where the script hides it, so a test controls exactly when each
drone's local tracks begin and end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from handover.records import Observation
from handover.topology import Swarm

STOPPED_BELOW_MPS = 0.5


@dataclass(frozen=True)
class ScriptedVehicle:
    """A vehicle moving through ``waypoints`` ``(t, x, y)``, linearly between them.

    ``hidden`` lists ``(agent, t_start, t_end)`` spans in which that drone does not see it
    (occlusion, the frame edge); a drone that loses a vehicle gives it a new local ID.
    """

    vehicle_id: int
    waypoints: tuple[tuple[float, float, float], ...]
    hidden: tuple[tuple[str, float, float], ...] = ()

    def state(self, t: float) -> tuple[float, float, float, float] | None:
        """``(x, y, speed m/s, heading rad)`` at ``t``, or None outside the script."""
        times = [w[0] for w in self.waypoints]
        if t < times[0] or t > times[-1]:
            return None
        i = min(max(np.searchsorted(times, t, side="right") - 1, 0), len(times) - 2)
        (t0, x0, y0), (t1, x1, y1) = self.waypoints[i], self.waypoints[i + 1]
        f = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        dx, dy = x1 - x0, y1 - y0
        speed = math.hypot(dx, dy) / (t1 - t0) if t1 > t0 else 0.0
        heading = math.atan2(dy, dx) if speed > 0 else self._last_heading(i)
        return x0 + f * dx, y0 + f * dy, speed, heading

    def _last_heading(self, i: int) -> float:
        for j in range(i, -1, -1):
            (_, x0, y0), (_, x1, y1) = self.waypoints[j], self.waypoints[j + 1]
            if (x1, y1) != (x0, y0):
                return math.atan2(y1 - y0, x1 - x0)
        return 0.0

    def hidden_from(self, agent: str, t: float) -> bool:
        return any(a == agent and t0 <= t < t1 for a, t0, t1 in self.hidden)


def cruise(vehicle_id: int, t0: float, x0: float, x1: float, y: float, speed: float,
           hidden: tuple[tuple[str, float, float], ...] = ()) -> ScriptedVehicle:
    """A vehicle driving straight along ``y`` from ``x0`` to ``x1`` at ``speed`` m/s."""
    return ScriptedVehicle(vehicle_id, ((t0, x0, y), (t0 + abs(x1 - x0) / speed, x1, y)), hidden)


@dataclass
class IdealTracker:
    """One drone's perfect tracker: a new local ID whenever a vehicle (re)appears."""

    agent: str
    footprint: shapely.Polygon
    _next_id: int = 1
    _active: dict[int, int] = field(default_factory=dict)  # vehicle -> local id
    truth: dict[int, int] = field(default_factory=dict)  # local id -> vehicle

    def observe(self, vehicles: list[ScriptedVehicle], t: float) -> list[Observation]:
        seen: dict[int, int] = {}
        observations = []
        for vehicle in vehicles:
            state = vehicle.state(t)
            if state is None or vehicle.hidden_from(self.agent, t):
                continue
            x, y, speed, heading = state
            if not shapely.contains_xy(self.footprint, x, y):
                continue
            local_id = self._active.get(vehicle.vehicle_id)
            if local_id is None:
                local_id, self._next_id = self._next_id, self._next_id + 1
                self.truth[local_id] = vehicle.vehicle_id
            seen[vehicle.vehicle_id] = local_id
            observations.append(
                Observation(local_id, x, y, speed, heading, moving=speed >= STOPPED_BELOW_MPS)
            )
        self._active = seen
        return observations


def ideal_trackers(swarm: Swarm) -> dict[str, IdealTracker]:
    return {agent: IdealTracker(agent, swarm.footprint(agent)) for agent in swarm.agents}
