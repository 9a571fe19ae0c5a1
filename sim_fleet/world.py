"""Everything one evaluation run needs, built once: traffic, drones, swarm, detections, truth.

The handover methods see only the swarm file (calibrated overlaps, possibly misaligned), the
drones' poses and their detections; the ground truth is kept for scoring.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from handover.road import RoadFrame
from handover.road_network import RoadNetwork
from handover.topology import Swarm
from handover.zones import Zone, ZoneSet
from sim_fleet.drones.pose_error import PoseErrorParams, believed_track
from sim_fleet.drones.poses import DroneMotion, PoseTrack, fleet_tracks
from sim_fleet.drones.noise import DetectionNoise, DroneOutput, simulate_drone
from sim_fleet.traffic.net_import import import_roads
from sim_fleet.traffic.real_roads import fit_roads
from sim_fleet.render.scene import Scene, generate_scene
from handover.swarm_file import parse_swarm
from sim_fleet.drones.grid_layout import GridLayout
from sim_fleet.drones.swarm_layout import CorridorLayout, footprint_tolerance
from sim_fleet.planning import plan_swarm
from sim_fleet.traffic.trajectories import TrajectoryTable, read_trajectory_csv

CORRIDOR_ROAD = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 14.0)
# The side road of sim_fleet/network (junction x=370 to the north node), two 3.5 m lanes.
CORRIDOR_SIDE_ROAD = RoadFrame(np.array([[370.0, 0.0], [370.0, 200.0]]), 7.0)
CORRIDOR_ZONES = ZoneSet((Zone("eastbound", -1, 1), Zone("westbound", 1, -1)))
FRAME_RATE_HZ = 10.0


@dataclass(frozen=True)
class WorldConfig:
    """``drones``, ``overlap_m``: None lays them as fits the traffic
    (``sim_fleet.planning``)."""

    scenario: str = "free-flow"
    duration_s: float = 120.0
    seed: int = 0
    drones: int | None = None
    overlap_m: float | None = None
    misalign_m: float = 0.0
    trajectories: Path | None = None
    roads: Path | None = None  # a road map (.net.xml, .osm) for the trajectories
    noise: DetectionNoise = field(default_factory=DetectionNoise)
    pose_error: PoseErrorParams = field(default_factory=PoseErrorParams)

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s!r}")
        if self.drones is not None and not 1 <= self.drones <= 100:
            raise ValueError(f"drones must be in 1..100, got {self.drones!r}")
        if self.overlap_m is not None and not 0 < self.overlap_m < 500:
            raise ValueError(f"overlap must be in (0, 500) m, got {self.overlap_m!r}")
        if not 0 <= self.misalign_m <= 50:
            raise ValueError(f"misalign must be in [0, 50] m, got {self.misalign_m!r}")
        if self.roads is not None and self.trajectories is None:
            raise ValueError("a road map (--roads) goes with recorded trajectories "
                             "(--trajectories): the SUMO scenarios bring their own roads")


@dataclass(frozen=True, eq=False)
class World:
    config: WorldConfig
    truth: TrajectoryTable
    swarm: Swarm  # what the agents are given: calibrated (maybe misaligned) overlaps
    swarm_mapping: dict  # the same as a swarm-file mapping (no endpoints)
    scene: Scene
    frame_times: np.ndarray
    poses: dict[str, PoseTrack]  # true: what the cameras see from
    outputs: dict[str, DroneOutput]
    layout: CorridorLayout | GridLayout
    roads_fit: str  # how the roads were found: "corridor" (SUMO's, or fitted), "motion
    # frames", "map <file>"
    # What each drone's telemetry reports (``config.pose_error``): what its agent projects with.
    believed_poses: dict[str, PoseTrack]

    @property
    def frame_rate_hz(self) -> float:
        """The frames' rate, as an agent replaying them reads it (the median step, rounded
        to whole frames per second): 10 Hz for SUMO, the recording's for real trajectories."""
        steps = np.diff(self.frame_times)
        return float(round(1.0 / float(np.median(steps)))) if len(steps) else FRAME_RATE_HZ

    def describe_layout(self) -> str:
        """One line: the drones, their overlap and the roads."""
        layout = self.layout
        where = (f"along the corridor at {layout.altitude_m:.0f} m, overlap "
                 f"{layout.overlap_m:g} m" if isinstance(layout, CorridorLayout)
                 else layout.describe())
        return f"{len(layout)} drones {where}, roads: {self.roads_fit}"

    @property
    def extra_roads(self) -> tuple[RoadFrame, ...]:
        """Roads the renderer draws beside the main one: the SUMO corridor's side road, every
        road of a map (fitted roads of recorded trajectories: none)."""
        if self.roads_fit == "corridor":
            return () if self.config.trajectories is not None else (CORRIDOR_SIDE_ROAD,)
        network = self.swarm.roads
        return tuple(f for k, f in network.segments.items() if k not in network.unbounded)


def load_traffic(config: WorldConfig, work_dir: Path
                 ) -> tuple[TrajectoryTable, RoadNetwork, ZoneSet, str]:
    """The traffic, its roads and zones, and how the roads were found."""
    if config.trajectories is not None:
        table = read_trajectory_csv(config.trajectories)
        if config.roads is None:
            return (table, *fit_roads(table))
        roads = import_roads(config.roads)
        return table, roads.network, roads.zones, f"map {config.roads.name}"

    from sim_fleet.traffic.map_scenarios import MAP_SCENARIOS
    from sim_fleet.traffic.scenarios import SCENARIOS
    from sim_fleet.traffic.sumo import run_map_traffic, run_traffic  # libsumo only for SUMO

    if config.scenario in MAP_SCENARIOS:
        table, net = run_map_traffic(MAP_SCENARIOS[config.scenario], config.duration_s,
                                     config.seed, work_dir=work_dir,
                                     record_step_s=1.0 / FRAME_RATE_HZ)
        roads = import_roads(net)
        return table, roads.network, roads.zones, f"map of {config.scenario}"
    if config.scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {config.scenario!r}; choose from "
                         f"{sorted(SCENARIOS) + sorted(MAP_SCENARIOS)}")
    table = run_traffic(SCENARIOS[config.scenario], config.duration_s, config.seed,
                        work_dir=work_dir, record_step_s=1.0 / FRAME_RATE_HZ)
    return table, RoadNetwork.corridor(CORRIDOR_ROAD), CORRIDOR_ZONES, "corridor"


def build_world(config: WorldConfig, work_dir: Path | None = None) -> World:
    """The world of ``config``; a ``ValueError`` naming what does not fit (a layout that
    cannot cover the road) stops it before any detection is simulated."""
    with tempfile.TemporaryDirectory(prefix="skyrelay-world-") as tmp:
        truth, roads, zones, roads_fit = load_traffic(config, Path(work_dir or tmp))
    frame_times = np.unique(truth.t)
    if config.trajectories is not None:
        frame_times = frame_times[frame_times < frame_times[0] + config.duration_s]
        # The drones run at the simulator's rate (a 30 fps recording: every third frame), as
        # an onboard detector of 35-80 ms a frame would.
        if len(frame_times) > 1:
            step = max(1, round(1.0 / (FRAME_RATE_HZ * float(np.median(np.diff(frame_times))))))
            frame_times = frame_times[::step]
    seeds = np.random.SeedSequence(config.seed).spawn(4)  # the fourth: pose errors
    plan = plan_swarm(truth, roads, zones, config.drones, config.overlap_m, config.misalign_m,
                      np.random.default_rng(seeds[0]), name="sim", base_port=None)
    layout, swarm_mapping, road = plan.layout, plan.mapping, plan.main_road
    swarm = parse_swarm(swarm_mapping, footprint_tolerance_m=footprint_tolerance(config.misalign_m))
    scene = generate_scene(road, np.random.default_rng(seeds[1]))
    motions = [DroneMotion(agent.pose) for agent in layout.agents]
    tracks = fleet_tracks(motions, frame_times, config.seed)
    poses = {agent.id: track for agent, track in zip(layout.agents, tracks)}
    noise_rngs = [np.random.default_rng(s) for s in seeds[2].spawn(len(layout.agents))]
    outputs = {
        agent.id: simulate_drone(
            agent.camera, poses[agent.id].poses(), frame_times, truth, scene, config.noise, rng,
            drone_id=agent.id,
        )
        for agent, rng in zip(layout.agents, noise_rngs)
    }
    error_rngs = [np.random.default_rng(s) for s in seeds[3].spawn(len(layout.agents))]
    believed = {agent.id: believed_track(poses[agent.id], config.pose_error, rng)
                for agent, rng in zip(layout.agents, error_rngs)}
    return World(config, truth, swarm, swarm_mapping, scene, frame_times, poses, outputs,
                 layout, roads_fit, believed)
