"""Drones over a road map: each view over one stretch of the roads, turned along it.

A grid spends most of its footprints on blocks between the roads of a crossroads or a
roundabout. ``layout_over_roads`` instead splits the roads' points into one compact cluster
per drone (k-means from spread-out starts, deterministic), grows each cluster by half the
overlap asked for into its neighbours (so two neighbours share at least ``overlap_m`` of
every road that runs from one to the other), and turns each camera along its cluster's
principal axis. All drones fly at the lowest common altitude that holds every cluster.
Edges between overlapping views come from ``build_grid_swarm_mapping``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handover.camera import CameraSpec, Pose
from handover.topology import AgentSpec
from sim_fleet.drones.swarm_layout import DEFAULT_CAMERA, DroneLayout, wrap_angle

THIN_CELL_M = 5.0  # one point per cell of this size: dense queues weigh no more than roads
KMEANS_ITERATIONS = 50


@dataclass(frozen=True, eq=False)
class RoadCoverLayout(DroneLayout):
    """Drones over stretches of road, at one altitude."""

    camera: CameraSpec
    agents: tuple[AgentSpec, ...]
    altitude_m: float
    overlap_m: float  # asked for, along every road between neighbours

    def describe(self) -> str:
        return (f"over the roads at {self.altitude_m:.0f} m, each view along its stretch, "
                f"overlap {self.overlap_m:g} m or more along the roads")


def layout_over_roads(points: np.ndarray, n_drones: int, overlap_m: float,
                      camera: CameraSpec = DEFAULT_CAMERA,
                      margin_m: float = 5.0) -> RoadCoverLayout:
    """Drones ``uav1..uavN`` over the road points ``(M, 2)``, numbered along the points'
    principal axis."""
    if isinstance(n_drones, bool) or not isinstance(n_drones, int) or n_drones < 1:
        raise ValueError(f"n_drones must be an integer >= 1, got {n_drones!r}")
    if not (math.isfinite(overlap_m) and overlap_m >= 0.0):
        raise ValueError(f"overlap_m must be a finite number >= 0, got {overlap_m!r}")
    pts = thin(np.asarray(points, dtype=float).reshape(-1, 2))
    if len(pts) < n_drones:
        raise ValueError(f"{len(pts)} road cells cannot be split among {n_drones} drones")
    labels = _kmeans(pts, n_drones)
    aspect = camera.width_px / camera.height_px
    views = []
    for k in range(n_drones):
        members = pts[labels == k]
        gap = np.min(np.hypot(*(pts[:, None, :] - members[None, :, :]).transpose(2, 0, 1)),
                     axis=1)
        grown = pts[gap <= 0.5 * overlap_m]
        centre, axis = _principal(grown)
        left = np.array([-axis[1], axis[0]])
        u, v = (grown - centre) @ axis, (grown - centre) @ left
        du, dv = np.ptp(u) + 2 * margin_m, np.ptp(v) + 2 * margin_m
        middle = centre + 0.5 * (u.max() + u.min()) * axis + 0.5 * (v.max() + v.min()) * left
        # The long side along the stretch, or across it where that needs less.
        along, across = max(du, dv * aspect), max(dv, du * aspect)
        turned = across < along
        heading = math.atan2(axis[1], axis[0]) + (math.pi / 2.0 if turned else 0.0)
        views.append((min(along, across), middle, heading))
    long_side = max(v[0] for v in views)
    altitude = long_side / 2.0 / math.tan(math.radians(camera.hfov_deg) / 2.0)
    centre, axis = _principal(pts)
    left = np.array([-axis[1], axis[0]])
    order = sorted(range(n_drones), key=lambda i: (round(float((views[i][1] - centre) @ axis), 3),
                                                   float((views[i][1] - centre) @ left)))
    agents = tuple(
        AgentSpec(f"uav{n + 1}", camera, Pose(float(views[i][1][0]), float(views[i][1][1]),
                                              altitude, wrap_angle(-views[i][2]) + 0.0))
        for n, i in enumerate(order))
    return RoadCoverLayout(camera, agents, altitude, overlap_m)


def thin(points: np.ndarray, cell_m: float = THIN_CELL_M) -> np.ndarray:
    """The centre of every ``cell_m`` square that holds a point, in sorted order: the same
    for the same set of points in any order."""
    cells = np.unique(np.floor(points / cell_m).astype(np.int64), axis=0)
    return (cells + 0.5) * cell_m


def _principal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = points.mean(axis=0)
    if len(points) < 2:
        return centre, np.array([1.0, 0.0])
    axis = np.linalg.svd(points - centre, full_matrices=False)[2][0]
    return centre, axis if axis[0] > 0 or (axis[0] == 0 and axis[1] > 0) else -axis


def _kmeans(points: np.ndarray, k: int) -> np.ndarray:
    """Cluster labels; the starts spread out (each the point farthest from those chosen,
    the first the farthest from the centre), so a result depends on the points alone."""
    chosen = [int(np.argmax(np.hypot(*(points - points.mean(axis=0)).T)))]
    distance = np.hypot(*(points - points[chosen[0]]).T)
    for _ in range(1, k):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.hypot(*(points - points[chosen[-1]]).T))
    centres = points[chosen].copy()
    labels = np.zeros(len(points), dtype=np.int64)
    for _ in range(KMEANS_ITERATIONS):
        d2 = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2)
        new = d2.argmin(axis=1)
        if _ and np.array_equal(new, labels):
            break
        labels = new
        for c in range(k):
            if np.any(labels == c):
                centres[c] = points[labels == c].mean(axis=0)
    return labels
