"""Free-flow traffic on a straight two-way road of any length, without SUMO.

For benchmarks that grow the swarm: the SUMO corridor is 500 m, so more drones there means
smaller footprints and fewer vehicles per drone. Here the road grows with the swarm instead
(``road_length_for``), every drone keeps the same footprint, and the road is full of traffic
from the first frame on, so each drone sees the same load whatever the number of drones.

Two lanes per direction along ``y = 0`` (eastbound at ``y < 0``, westbound at ``y > 0``, as
in the SUMO corridor), each lane at its own constant speed with random gaps, so vehicles
never meet within a lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_fleet.traffic.trajectories import DEFAULT_DIMENSIONS_M, TrajectoryTable

FRAME_STEP_S = 0.1  # the world's frame rate is that of the trajectories: 10 Hz


@dataclass(frozen=True)
class Lane:
    y_m: float  # lane centre
    direction: int  # +1 eastbound (heading 0), -1 westbound (heading pi)
    speed_mps: float


LANES = (Lane(-5.25, 1, 12.0), Lane(-1.75, 1, 15.0), Lane(1.75, -1, 14.0), Lane(5.25, -1, 11.0))
CLASS_SHARES = {"car": 0.8, "van": 0.12, "truck": 0.05, "bus": 0.03}


def road_length_for(n_drones: int, footprint_m: float, overlap_m: float) -> float:
    """Road length (m) that ``sim_fleet.drones.swarm_layout.layout_corridor`` covers with
    ``n_drones`` footprints ``footprint_m`` long overlapping by ``overlap_m``."""
    if not 0 <= overlap_m < footprint_m:
        raise ValueError(f"overlap must be in [0, footprint {footprint_m!r}) m, "
                         f"got {overlap_m!r}")
    return n_drones * footprint_m - (n_drones - 1) * overlap_m


def free_flow(length_m: float, duration_s: float, rng: np.random.Generator, *,
              gap_m: tuple[float, float] = (25.0, 60.0)) -> TrajectoryTable:
    """Vehicles on ``[0, length_m]`` for ``duration_s`` (s), ``gap_m`` (m) bumper to bumper."""
    if not (math.isfinite(length_m) and length_m > 0):
        raise ValueError(f"road length must be > 0 m, got {length_m!r}")
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be > 0 s, got {duration_s!r}")
    if not 0 < gap_m[0] <= gap_m[1]:
        raise ValueError(f"gap range must be 0 < low <= high m, got {gap_m!r}")
    times = np.round(np.arange(0.0, duration_s + 1e-9, FRAME_STEP_S), 6)
    classes = np.array(list(CLASS_SHARES))
    shares = np.array(list(CLASS_SHARES.values()))
    columns: dict[str, list[np.ndarray]] = {k: [] for k in (
        "t", "vehicle_id", "x", "y", "heading", "speed", "length", "width", "vehicle_class",
        "lane", "colour")}
    next_id = 1
    for lane in LANES:
        # Along the direction of travel, s = 0 at the entry; fill back far enough that the
        # lane stays full until the end.
        s, reach = length_m, -lane.speed_mps * duration_s
        while s > reach:
            kind = str(rng.choice(classes, p=shares))
            length, width = DEFAULT_DIMENSIONS_M[kind]
            along = s + lane.speed_mps * times
            seen = (along >= 0.0) & (along <= length_m)
            if seen.any():
                n = int(seen.sum())
                x = along[seen] if lane.direction > 0 else length_m - along[seen]
                columns["t"].append(times[seen])
                columns["vehicle_id"].append(np.full(n, next_id))
                columns["x"].append(x)
                columns["y"].append(np.full(n, lane.y_m))
                columns["heading"].append(np.full(n, 0.0 if lane.direction > 0 else math.pi))
                columns["speed"].append(np.full(n, lane.speed_mps))
                columns["length"].append(np.full(n, length))
                columns["width"].append(np.full(n, width))
                columns["vehicle_class"].append(np.full(n, kind))
                columns["lane"].append(np.full(n, 0 if abs(lane.y_m) > 3.5 else 1))  # 0: right
                columns["colour"].append(np.tile(rng.integers(0, 256, 3), (n, 1)))
                next_id += 1
            s -= length + rng.uniform(*gap_m)
    return TrajectoryTable.from_unsorted(**{k: np.concatenate(v) for k, v in columns.items()})
