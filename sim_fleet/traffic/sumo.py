"""Ground-truth traffic from SUMO: runs a scenario headless in libsumo and records trajectories.

The only module of skyrelay that imports libsumo. libsumo is one simulation per process, so a
run starts it, steps it and closes it before returning (also on error); runs are sequential.

Recorded per vehicle and record step: the vehicle centre (SUMO gives the front bumper),
heading (ENU math radians in (-pi, pi]; SUMO's angle is degrees clockwise from north), speed,
and ``lane``: SUMO's lane index on the main road (0 = rightmost of its direction),
``SIDE_ROAD_LANE`` on the side road; inside a junction a vehicle keeps the lane of the road it
came from. Class, size and colour come from the departure plan and the vehicle types.

The scenario's signal plans drive the junction light and the two downstream bottleneck lights
step by step; a light without a plan is switched off (the junction then gives way to the main
road).
"""

from __future__ import annotations

import math
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import libsumo
import numpy as np

from sim_fleet.traffic.network import (
    BOTTLENECK_SIGNALS,
    EASTBOUND_EDGES,
    JUNCTION_SIGNAL,
    ROUTES,
    SIDE_EDGES,
    VTYPES_FILE,
    WESTBOUND_EDGES,
    build_network,
)
from sim_fleet.traffic.map_scenarios import MapScenario, build_map_network, plan_trips
from sim_fleet.traffic.scenarios import (
    SCENARIOS,
    Drivers,
    JunctionSignalPlan,
    PlannedVehicle,
    Scenario,
    SignalPlan,
    plan_departures,
)
from sim_fleet.traffic.trajectories import TrajectoryTable, write_trajectory_csv

SIDE_ROAD_LANE = -1
MAX_SEED = 2**31 - 1
MAX_STEP_S = 1.0
# Subscribed per vehicle; read back each record step in one call.
_VARS = (
    libsumo.constants.VAR_POSITION,
    libsumo.constants.VAR_ANGLE,
    libsumo.constants.VAR_SPEED,
    libsumo.constants.VAR_ROAD_ID,
    libsumo.constants.VAR_LANE_INDEX,
)
_MAIN_EDGES = frozenset(EASTBOUND_EDGES + WESTBOUND_EDGES)


def run_traffic(
    scenario: Scenario,
    duration_s: float,
    seed: int,
    *,
    work_dir: Path,
    step_s: float = 0.1,
    record_step_s: float = 0.1,
) -> TrajectoryTable:
    """Simulate ``scenario`` and record every vehicle every ``record_step_s``.

    SUMO steps at ``step_s``; ``record_step_s`` must be a multiple of it. The trajectory's
    t=0 is the end of the scenario's warm-up; rows cover ``0 <= t < duration_s``. ``seed``
    draws the departures and seeds SUMO: equal arguments give an identical table. The network
    and the route file are written to ``work_dir``; SUMO writes no other output.
    """
    every = _record_every(duration_s, seed, step_s, record_step_s)
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    net = build_network(work_dir)
    horizon_s = scenario.warmup_s + duration_s
    plan = plan_departures(scenario, horizon_s, np.random.default_rng(seed))
    routes = work_dir / "routes.rou.xml"
    write_routes(scenario, plan, routes)
    _start_sumo(net, routes, seed, step_s, scenario.drivers.lane_change_duration_s)
    try:
        _set_main_speed_limit(scenario.speed_limit_mps)
        signals = _Signals(scenario.bottleneck, scenario.junction)
        recorder = _Recorder(_MAIN_EDGES)
        _step(scenario.warmup_s, duration_s, step_s, every, recorder, signals.update)
        dims = _dimensions(plan)
    finally:
        libsumo.close()
    return recorder.table(plan, dims)


def run_map_traffic(
    scenario: MapScenario,
    duration_s: float,
    seed: int,
    *,
    work_dir: Path,
    step_s: float = 0.1,
    record_step_s: float = 0.1,
) -> tuple[TrajectoryTable, Path]:
    """Simulate a road-network scenario as ``run_traffic`` does the corridor's; the table
    and the ``.net.xml`` built in ``work_dir`` (its coordinates are the table's). ``lane``
    is SUMO's lane index on the vehicle's road (kept through a junction)."""
    every = _record_every(duration_s, seed, step_s, record_step_s)
    net = build_map_network(scenario, work_dir)
    plan = plan_trips(scenario, scenario.warmup_s + duration_s, np.random.default_rng(seed))
    routes = Path(work_dir) / f"{scenario.name}.rou.xml"
    write_trips(scenario.drivers, plan, routes)
    _start_sumo(net, routes, seed, step_s, scenario.drivers.lane_change_duration_s)
    try:
        recorder = _Recorder(None)
        _step(scenario.warmup_s, duration_s, step_s, every, recorder, lambda t_s: None)
        dims = _dimensions(plan)
    finally:
        libsumo.close()
    return recorder.table(plan, dims), net


def _record_every(duration_s: float, seed: int, step_s: float, record_step_s: float) -> int:
    """Record steps per SUMO step, the arguments checked."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be finite and > 0, got {duration_s!r}")
    if not (isinstance(seed, int) and 0 <= seed <= MAX_SEED):
        raise ValueError(f"seed must be an int in [0, {MAX_SEED}], got {seed!r}")
    if not 0.0 < step_s <= MAX_STEP_S:
        raise ValueError(f"step_s must be in (0, {MAX_STEP_S}], got {step_s!r}")
    every = round(record_step_s / step_s)
    if every < 1 or abs(every * step_s - record_step_s) > 1e-9:
        raise ValueError(
            f"record_step_s must be a positive multiple of step_s={step_s}, got {record_step_s!r}"
        )
    if libsumo.simulation.isLoaded():
        raise RuntimeError("a libsumo simulation is already running in this process")
    return every


def _step(warmup_s: float, duration_s: float, step_s: float, every: int,
          recorder: _Recorder, update: Callable[[float], None]) -> None:
    """Warm up, then record every ``every`` steps for ``duration_s``."""
    warm_steps = round(warmup_s / step_s)
    record_steps = math.floor(duration_s / step_s + 1e-9)
    for k in range(warm_steps + record_steps):
        if k >= warm_steps and (k - warm_steps) % every == 0:
            recorder.record(round((k - warm_steps) * step_s, 9))
        update(k * step_s)
        libsumo.simulation.step()
        for sumo_id in libsumo.simulation.getDepartedIDList():
            libsumo.vehicle.subscribe(sumo_id, _VARS)


def _dimensions(plan: tuple[PlannedVehicle, ...]) -> dict[str, tuple[float, float]]:
    return {cls: (libsumo.vehicletype.getLength(cls), libsumo.vehicletype.getWidth(cls))
            for cls in {p.vehicle_class for p in plan}}


def write_routes(scenario: Scenario, plan: tuple[PlannedVehicle, ...], path: Path) -> None:
    """A SUMO route file: the vehicle types with the scenario's drivers, routes, vehicles."""
    root = _routes_root(scenario.drivers)
    for name, edges in ROUTES.items():
        ET.SubElement(root, "route", id=name, edges=" ".join(edges))
    for p in plan:
        ET.SubElement(root, "vehicle", {**_vehicle_attributes(p), "route": p.route})
    _write(root, path)


def write_trips(drivers: Drivers, plan: tuple[PlannedVehicle, ...], path: Path) -> None:
    """A SUMO route file of trips, ``route`` being ``"<from edge> <to edge>"``: SUMO routes
    each vehicle as it departs."""
    root = _routes_root(drivers)
    for p in plan:
        origin, destination = p.route.split()
        ET.SubElement(root, "trip", {**_vehicle_attributes(p), "from": origin,
                                     "to": destination})
    _write(root, path)


def _routes_root(drivers: Drivers) -> ET.Element:
    root = ET.Element("routes")
    for vtype in ET.parse(VTYPES_FILE).getroot().iter("vType"):
        vtype.set("sigma", repr(drivers.sigma))
        vtype.set("lcSpeedGain", repr(drivers.lc_speed_gain))
        vtype.set("lcKeepRight", repr(drivers.lc_keep_right))
        vtype.set("speedDev", "0")  # each vehicle's speedFactor is drawn in the plan
        root.append(vtype)
    return root


def _vehicle_attributes(p: PlannedVehicle) -> dict[str, str]:
    return {"id": str(p.vehicle_id), "type": p.vehicle_class, "depart": f"{p.depart_s:.2f}",
            "departLane": "best", "departSpeed": "max",
            "speedFactor": f"{p.speed_factor:.4f}", "color": ",".join(map(str, p.colour))}


def _write(root: ET.Element, path: Path) -> None:
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


def _start_sumo(net: Path, routes: Path, seed: int, step_s: float,
                lane_change_s: float) -> None:
    libsumo.start(
        [
            "sumo",
            "--net-file",
            str(net),
            "--route-files",
            str(routes),
            "--seed",
            str(seed),
            "--step-length",
            repr(step_s),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--duration-log.disable",
            "true",
            "--xml-validation",
            "never",
            # Teleports would make vehicles jump: let queues wait instead.
            "--time-to-teleport",
            "-1",
            # Collision checks cost a third of a congested step; run with "warn", they find none.
            "--collision.action",
            "none",
            "--lanechange.duration",
            repr(lane_change_s),
        ]
    )


def _set_main_speed_limit(speed_mps: float) -> None:
    """The scenario's limit on the main road, including the straight lanes inside junctions."""
    for edge in sorted(_MAIN_EDGES):
        libsumo.edge.setMaxSpeed(edge, speed_mps)
        for index in range(libsumo.edge.getLaneNumber(edge)):
            for link in libsumo.lane.getLinks(f"{edge}_{index}"):
                via, direction = link[4], link[6]
                if via and direction == "s":
                    libsumo.lane.setMaxSpeed(via, speed_mps)


class _Signals:
    """Sets every signal's state from the scenario's plans, or switches it off."""

    def __init__(self, bottleneck: SignalPlan | None, junction: JunctionSignalPlan | None):
        self._bottleneck = bottleneck
        self._junction = junction
        planned = ({JUNCTION_SIGNAL} if junction else set()) | (
            set(BOTTLENECK_SIGNALS) if bottleneck else set()
        )
        # Per signal, per link index: (approach edge, SUMO direction letter).
        self._links = {
            tls: [
                _link_approach(links[0]) for links in libsumo.trafficlight.getControlledLinks(tls)
            ]
            for tls in sorted(planned)
        }
        for tls in (JUNCTION_SIGNAL, *BOTTLENECK_SIGNALS):
            if tls not in planned:
                libsumo.trafficlight.setProgram(tls, "off")
        self._states: dict[str, str] = {}

    def update(self, t_s: float) -> None:
        for tls, links in self._links.items():
            state = "".join(self._letter(tls, edge, direction, t_s) for edge, direction in links)
            if state != self._states.get(tls):
                self._states[tls] = state
                libsumo.trafficlight.setRedYellowGreenState(tls, state)

    def _letter(self, tls: str, edge: str, direction: str, t_s: float) -> str:
        if tls != JUNCTION_SIGNAL:
            return self._bottleneck.phase_at(t_s) if edge == BOTTLENECK_SIGNALS[tls] else "G"
        if edge == SIDE_EDGES[0]:
            return self._junction.side_phase_at(t_s)
        letter = self._junction.main_phase_at(t_s)
        return "g" if letter == "G" and direction == "l" else letter  # left turns yield


def _link_approach(link: tuple[str, str, str]) -> tuple[str, str]:
    in_lane, out_lane, _ = link
    direction = next(d[6] for d in libsumo.lane.getLinks(in_lane) if d[0] == out_lane)
    return libsumo.lane.getEdgeID(in_lane), direction


class _Recorder:
    """Collects the subscribed vehicle states, one record step at a time. ``lane``: the lane
    index on ``main_edges`` (on every road where None), ``SIDE_ROAD_LANE`` elsewhere."""

    def __init__(self, main_edges: frozenset[str] | None) -> None:
        self._main_edges = main_edges
        # One (n, 7) array per record step: t, vehicle_id, front x, front y, angle, speed, lane.
        self._chunks: list[np.ndarray] = []
        self._last_lane: dict[int, int] = {}

    def record(self, t: float) -> None:
        position_var, angle_var, speed_var, road_var, lane_var = _VARS
        last_lane, main_edges = self._last_lane, self._main_edges
        rows = []
        for sumo_id, r in libsumo.vehicle.getAllSubscriptionResults().items():
            vehicle_id = int(sumo_id)
            road = r[road_var]
            on_road = (road in main_edges) if main_edges is not None else road[:1] != ":"
            if on_road:
                lane = r[lane_var]
            elif main_edges is not None and road in SIDE_EDGES:
                lane = SIDE_ROAD_LANE
            else:  # an internal junction lane
                lane = last_lane.get(vehicle_id, SIDE_ROAD_LANE)
            last_lane[vehicle_id] = lane
            x, y = r[position_var]
            rows.append((t, vehicle_id, x, y, r[angle_var], r[speed_var], lane))
        if rows:  # sorted by vehicle, chunks in time order: the table needs no global sort
            chunk = np.array(rows)
            self._chunks.append(chunk[np.argsort(chunk[:, 1], kind="stable")])

    def table(
        self, plan: tuple[PlannedVehicle, ...], dims: dict[str, tuple[float, float]]
    ) -> TrajectoryTable:
        if not self._chunks:
            return TrajectoryTable.empty()
        t, vehicle_id, front_x, front_y, angle, speed, lane = np.concatenate(self._chunks).T
        ids = vehicle_id.astype(np.int64)
        classes = np.array([p.vehicle_class for p in plan])[ids]
        length = np.array([dims[p.vehicle_class][0] for p in plan])[ids]
        width = np.array([dims[p.vehicle_class][1] for p in plan])[ids]
        heading = np.pi - np.mod(np.pi - np.radians(90.0 - angle), 2.0 * np.pi)  # (-pi, pi]
        columns = {
            "t": t,
            "vehicle_id": ids,
            "x": front_x - 0.5 * length * np.cos(heading),
            "y": front_y - 0.5 * length * np.sin(heading),
            "heading": heading,
            "speed": speed,
            "length": length,
            "width": width,
            "vehicle_class": classes,
            "lane": lane.astype(np.int64),
            "colour": np.array([p.colour for p in plan], dtype=np.uint8)[ids],
        }
        for column in columns.values():
            column.setflags(write=False)  # ours alone: the table may keep it without a copy
        return TrajectoryTable(**columns)


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description="Run a traffic scenario, write trajectories.")
    parser.add_argument("scenario", choices=sorted(SCENARIOS))
    parser.add_argument("--duration-s", type=float, default=600.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--step-s", type=float, default=0.1)
    parser.add_argument("--record-step-s", type=float, default=0.1)
    parser.add_argument("--work-dir", type=Path, help="default: a temporary directory")
    parser.add_argument("--out", type=Path, help="trajectory CSV to write")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        table = run_traffic(
            SCENARIOS[args.scenario],
            args.duration_s,
            args.seed,
            work_dir=args.work_dir or Path(tmp),
            step_s=args.step_s,
            record_step_s=args.record_step_s,
        )
        elapsed = time.perf_counter() - start
    print(
        f"{args.scenario}: {args.duration_s:g} s simulated in {elapsed:.1f} s, "
        f"{len(table)} rows, {table.vehicle_ids().size} vehicles"
    )
    if args.out:
        write_trajectory_csv(table, args.out)


if __name__ == "__main__":
    main()
