"""Roads and directional zones fitted to recorded trajectories of any shape.

``fit_roads`` tells a corridor from everything else. Traffic that runs along one axis (a
freeway such as NGSIM I-80) gets one road (``fit_road``): its axis is the trajectories'
principal direction, each travel direction present a zone, the centreline between opposing
streams or along the left edge of a one-way road, so that lane changes never cross a zone
boundary. Traffic that turns, crosses or runs several ways (an intersection, a roundabout)
gets motion frames: one unbounded straight frame per heading sector, each with one zone for
the traffic heading that way, and movements between every two sectors, so that a vehicle
turning in an overlap, or too slow for its heading to tell its sector, is matched across
frames (the direction gate still parts opposing traffic). That assumes nothing about the
road's shape: the lateral and longitudinal terms work across and along each vehicle's
direction of travel.
"""

from __future__ import annotations

import math

import numpy as np

from handover.road import RoadFrame
from handover.road_network import Junction, RoadNetwork
from handover.zones import Zone, ZoneSet
from sim_fleet.traffic.trajectories import TrajectoryTable

EDGE_MARGIN_M = 1.0  # between the outermost vehicle centres and the road edge
LATERAL_PERCENTILES = (0.5, 99.5)  # robust lateral extent of the traffic
# A corridor: this share of the moving samples heads within CORRIDOR_MAX_ANGLE of its axis.
CORRIDOR_SHARE = 0.95
CORRIDOR_MAX_ANGLE_DEG = 25.0
MOVING_MPS = 1.0  # slower, a recorded heading says little
HEADING_SECTORS = 8  # motion frames: 45 degrees each
# A motion frame's width: the lateral gate is a share of it (0.15 of 14 m, 2.1 m), as on the
# simulated corridor's 14 m road.
MOTION_FRAME_WIDTH_M = 14.0
MOTION_FRAME_REACH_M = 50.0  # beyond the traffic's extent, each way


def fit_roads(table: TrajectoryTable) -> tuple[RoadNetwork, ZoneSet, str]:
    """The road network and zones of the traffic, and which fit it is (``corridor`` or
    ``motion frames``)."""
    if is_corridor(table):
        road, zones = fit_road(table)
        return RoadNetwork.corridor(road), zones, "corridor"
    network, zones = fit_motion_frames(table)
    return network, zones, "motion frames"


def principal_axis(table: TrajectoryTable) -> tuple[np.ndarray, np.ndarray]:
    """The traffic's centre and principal direction (unit vector), oriented along the
    majority of travel."""
    if len(table) < 2:
        raise ValueError("need at least two trajectory rows to fit a road")
    xy = np.column_stack([table.x, table.y])
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
    axis = vt[0]
    along_heading = np.cos(table.heading) * axis[0] + np.sin(table.heading) * axis[1]
    if np.sum(np.sign(along_heading) * table.speed) < 0:
        axis = -axis
    return centre, axis


def is_corridor(table: TrajectoryTable) -> bool:
    """Whether the moving traffic runs along one axis, either way."""
    _, axis = principal_axis(table)
    moving = table.speed >= MOVING_MPS
    if not moving.any():
        return True
    along = np.abs(np.cos(table.heading[moving]) * axis[0]
                   + np.sin(table.heading[moving]) * axis[1])
    return float(np.mean(along >= math.cos(math.radians(CORRIDOR_MAX_ANGLE_DEG)))) \
        >= CORRIDOR_SHARE


def fit_motion_frames(table: TrajectoryTable) -> tuple[RoadNetwork, ZoneSet]:
    """One unbounded straight frame per heading sector through the traffic's centre, the
    sectors aligned with its principal axis; zones of either side, travelling along them."""
    centre, axis = principal_axis(table)
    xy = np.column_stack([table.x, table.y])
    reach = float(np.max(np.hypot(*(xy - centre).T))) + MOTION_FRAME_REACH_M
    base = math.atan2(axis[1], axis[0])
    segments, zones = {}, []
    for k in range(HEADING_SECTORS):
        degrees = round(math.degrees(2.0 * math.pi * k / HEADING_SECTORS)) % 360
        heading = base + 2.0 * math.pi * k / HEADING_SECTORS
        unit = np.array([math.cos(heading), math.sin(heading)])
        name = f"heading{degrees:03d}"
        segments[name] = RoadFrame(np.array([centre - reach * unit, centre + reach * unit]),
                                   MOTION_FRAME_WIDTH_M)
        zones.append(Zone(name, 0, 1, name))
    movements = tuple((a.id, b.id) for a in zones for b in zones if a is not b)
    network = RoadNetwork(segments, (Junction("turns", movements),), frozenset(segments))
    return network, ZoneSet(tuple(zones), lateral_deadband_m=0.0)


def fit_road(table: TrajectoryTable) -> tuple[RoadFrame, ZoneSet]:
    """One road along the traffic's principal axis, a zone per travel direction."""
    centre, axis = principal_axis(table)
    xy = np.column_stack([table.x, table.y])
    left = np.array([-axis[1], axis[0]])
    s = (xy - centre) @ axis
    d = (xy - centre) @ left
    forward = (np.cos(table.heading) * axis[0] + np.sin(table.heading) * axis[1]) >= 0
    lo, hi = np.percentile(d, LATERAL_PERCENTILES)
    if forward.all() or (~forward).all():
        offset = hi + EDGE_MARGIN_M  # centreline on the left edge: every lane at d < 0
        width = hi - lo + 2 * EDGE_MARGIN_M
        direction = 1 if forward.all() else -1
        zones = ZoneSet((Zone("forward" if direction > 0 else "backward", -1, direction),),
                        lateral_deadband_m=0.0)
    else:
        # The centreline runs through the gap between the two streams' inner lanes: the
        # midpoint of their medians would fall in a lane when the streams' lanes are unevenly
        # used (two lanes each way, the busier outer lane on one side and inner on the other).
        forward_side = -1 if np.median(d[forward]) < np.median(d[~forward]) else 1
        lower, upper = (d[forward], d[~forward]) if forward_side < 0 else (d[~forward], d[forward])
        offset = 0.5 * (np.percentile(lower, LATERAL_PERCENTILES[1])
                        + np.percentile(upper, LATERAL_PERCENTILES[0]))
        width = hi - lo + 2 * EDGE_MARGIN_M
        zones = ZoneSet((Zone("forward", forward_side, 1), Zone("backward", -forward_side, -1)))
    origin = centre + offset * left
    ends = [origin + (s.min() - 1.0) * axis, origin + (s.max() + 1.0) * axis]
    return RoadFrame(np.array(ends), float(width)), zones
