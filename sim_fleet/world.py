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
from handover.topology import Swarm
from handover.zones import Zone, ZoneSet
from sim_fleet.drones.poses import DroneMotion, PoseTrack, fleet_tracks
from sim_fleet.drones.noise import DetectionNoise, DroneOutput, simulate_drone
from sim_fleet.traffic.real_roads import fit_road
from sim_fleet.render.scene import Scene, generate_scene
from handover.swarm_file import parse_swarm
from sim_fleet.drones.swarm_layout import build_swarm_mapping, footprint_tolerance, layout_corridor
from sim_fleet.traffic.trajectories import TrajectoryTable, read_trajectory_csv

CORRIDOR_ROAD = RoadFrame(np.array([[0.0, 0.0], [500.0, 0.0]]), 14.0)
# The side road of sim_fleet/network (junction x=370 to the north node), two 3.5 m lanes.
CORRIDOR_SIDE_ROAD = RoadFrame(np.array([[370.0, 0.0], [370.0, 200.0]]), 7.0)
CORRIDOR_ZONES = ZoneSet((Zone("eastbound", -1, 1), Zone("westbound", 1, -1)))
FRAME_RATE_HZ = 10.0


@dataclass(frozen=True)
class WorldConfig:
    scenario: str = "free-flow"
    duration_s: float = 120.0
    seed: int = 0
    drones: int = 3
    overlap_m: float = 50.0
    misalign_m: float = 0.0
    trajectories: Path | None = None
    noise: DetectionNoise = field(default_factory=DetectionNoise)

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration_s!r}")
        if not 1 <= self.drones <= 100:
            raise ValueError(f"drones must be in 1..100, got {self.drones!r}")
        if not 0 < self.overlap_m < 500:
            raise ValueError(f"overlap must be in (0, 500) m, got {self.overlap_m!r}")
        if not 0 <= self.misalign_m <= 50:
            raise ValueError(f"misalign must be in [0, 50] m, got {self.misalign_m!r}")


@dataclass(frozen=True, eq=False)
class World:
    config: WorldConfig
    truth: TrajectoryTable
    swarm: Swarm  # what the agents are given: calibrated (maybe misaligned) overlaps
    swarm_mapping: dict  # the same as a swarm-file mapping (no endpoints)
    scene: Scene
    frame_times: np.ndarray
    poses: dict[str, PoseTrack]
    outputs: dict[str, DroneOutput]

    @property
    def extra_roads(self) -> tuple[RoadFrame, ...]:
        """Roads the renderer draws beside the main one: the SUMO corridor's side road
        (real trajectories come without a map of side roads)."""
        return () if self.config.trajectories is not None else (CORRIDOR_SIDE_ROAD,)


def load_traffic(config: WorldConfig, work_dir: Path) -> tuple[TrajectoryTable, RoadFrame, ZoneSet]:
    if config.trajectories is not None:
        table = read_trajectory_csv(config.trajectories)
        road, zones = fit_road(table)
        return table, road, zones
    from sim_fleet.traffic.scenarios import SCENARIOS
    from sim_fleet.traffic.sumo import run_traffic  # libsumo only when SUMO is used

    if config.scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {config.scenario!r}; choose from {sorted(SCENARIOS)}")
    table = run_traffic(SCENARIOS[config.scenario], config.duration_s, config.seed,
                        work_dir=work_dir, record_step_s=1.0 / FRAME_RATE_HZ)
    return table, CORRIDOR_ROAD, CORRIDOR_ZONES


def build_world(config: WorldConfig, work_dir: Path | None = None) -> World:
    with tempfile.TemporaryDirectory(prefix="skyrelay-world-") as tmp:
        truth, road, zones = load_traffic(config, Path(work_dir or tmp))
    frame_times = np.unique(truth.t)
    if config.trajectories is not None:
        frame_times = frame_times[frame_times < frame_times[0] + config.duration_s]
    seeds = np.random.SeedSequence(config.seed).spawn(3)
    layout = layout_corridor(road, config.drones, config.overlap_m)
    swarm_mapping = build_swarm_mapping(zones, layout, config.misalign_m,
                                        np.random.default_rng(seeds[0]), name="sim", base_port=None)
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
    return World(config, truth, swarm, swarm_mapping, scene, frame_times, poses, outputs)
