"""The simulator's tracks and ground truth as ``analysis.global_tracks.TrackRows``.

Ground truth is kept where a drone could see it: inside the union of the nominal footprints,
each row attributed to the drone nearest its centre, so the true trajectories start and end
where the estimated ones can.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import shapely

from analysis.global_tracks import TrackRows
from handover.topology import Swarm
from perception.kinematics import KinematicsParams
from sim_fleet.evaluation.local_tracking import DroneTracks
from sim_fleet.traffic.trajectories import TrajectoryTable


def stage_rows(tracks: Mapping[str, DroneTracks],
               gids: Mapping[str, Mapping[int, str]]) -> TrackRows:
    """Every drone's local tracks with the global IDs of one method (``""`` where none);
    coasted and late rows (output only) are left out."""
    parts = []
    for agent, tr in sorted(tracks.items()):
        tr = tr.seen()
        ids = gids.get(agent, {})
        parts.append(TrackRows(
            np.full(len(tr.t), agent), tr.t, tr.track_id,
            np.array([ids.get(int(i), "") for i in tr.track_id], dtype=np.str_),
            tr.x, tr.y, tr.speed, tr.heading, tr.moving))
    return TrackRows.concat(parts)


def truth_rows(truth: TrajectoryTable, swarm: Swarm) -> TrackRows:
    """Ground-truth rows inside some nominal footprint; global ID = ``"v<vehicle id>"``;
    stopped below the kinematics' stop speed."""
    agents = sorted(swarm.agents)
    inside = np.stack([shapely.contains_xy(swarm.footprint(a), truth.x, truth.y)
                       for a in agents])
    dist = np.stack([np.hypot(truth.x - swarm.agents[a].pose.x, truth.y - swarm.agents[a].pose.y)
                     for a in agents])
    dist = np.where(inside, dist, np.inf)
    keep = inside.any(axis=0)
    drone = np.array(agents)[np.argmin(dist, axis=0)]
    return TrackRows(drone[keep], truth.t[keep], truth.vehicle_id[keep],
                     np.char.add("v", truth.vehicle_id[keep].astype(str)), truth.x[keep],
                     truth.y[keep], truth.speed[keep], truth.heading[keep],
                     truth.speed[keep] * 3.6 >= KinematicsParams().stop_speed_kmh)
