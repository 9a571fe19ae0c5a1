"""A road frame and directional zones fitted to recorded trajectories (e.g. NGSIM I-80).

The road's axis is the trajectories' principal direction. Each travel direction present gets
a zone; the centreline runs between opposing streams, or along the left edge of a one-way road
so that all its lanes lie on one side and lane changes never cross a zone boundary.
"""

from __future__ import annotations

import numpy as np

from handover.road import RoadFrame
from handover.zones import Zone, ZoneSet
from sim_fleet.traffic.trajectories import TrajectoryTable

EDGE_MARGIN_M = 1.0  # between the outermost vehicle centres and the road edge
LATERAL_PERCENTILES = (0.5, 99.5)  # robust lateral extent of the traffic


def fit_road(table: TrajectoryTable) -> tuple[RoadFrame, ZoneSet]:
    if len(table) < 2:
        raise ValueError("need at least two trajectory rows to fit a road")
    xy = np.column_stack([table.x, table.y])
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
    axis = vt[0]
    # Orient the axis along the majority of travel.
    along_heading = np.cos(table.heading) * axis[0] + np.sin(table.heading) * axis[1]
    if np.sum(np.sign(along_heading) * table.speed) < 0:
        axis = -axis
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
