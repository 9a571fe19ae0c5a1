"""The static world the drones look at, shared by the detection noise model and the renderer.

Trees are discs of canopy in ground metres (they hide what drives under them); the road is
the swarm's road frame. Generated once per run from a seeded generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handover.road import RoadFrame

TREE_RADIUS_RANGE_M = (3.0, 6.0)


@dataclass(frozen=True, eq=False)
class Scene:
    road: RoadFrame
    trees: np.ndarray  # (K, 3): x, y, canopy radius (m)

    def canopy_cover(self, x: np.ndarray, y: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """Approximate share (0..1) of each vehicle disc ``(x, y, radius_m)`` under a canopy."""
        x, y, radius_m = (np.asarray(a, dtype=float).reshape(-1) for a in (x, y, radius_m))
        if len(self.trees) == 0 or len(x) == 0:
            return np.zeros(len(x))
        dist = np.hypot(x[:, None] - self.trees[None, :, 0], y[:, None] - self.trees[None, :, 1])
        # Linear overlap of two discs along the line of centres: a cheap, monotone proxy.
        overlap = (self.trees[None, :, 2] + radius_m[:, None] - dist) / (2.0 * radius_m[:, None])
        return np.clip(overlap, 0.0, 1.0).max(axis=1)


def generate_scene(
    road: RoadFrame, rng: np.random.Generator, trees_per_km: float = 20.0,
    overhang_m: float = 2.0,
) -> Scene:
    """Trees along both verges; a few overhang the outer lanes (the paper's occlusions)."""
    count = int(round(trees_per_km * road.length_m / 1000.0))
    s = rng.uniform(0.0, road.length_m, count)
    side = rng.choice([-1.0, 1.0], count)
    radius = rng.uniform(*TREE_RADIUS_RANGE_M, count)
    # Canopy edge from overhang_m inside the road edge to a few metres beyond it.
    edge_offset = road.width_m / 2.0 - overhang_m + radius + rng.uniform(0.0, 4.0, count)
    xy = road.to_ground(s, side * edge_offset)
    return Scene(road, np.column_stack([xy, radius]))
