"""OD matrices and travel times: the pipeline's against the ground truth's, and the rules."""

from __future__ import annotations

import numpy as np
import pytest

from sim_fleet.evaluation.od_cmd import analyse
from analysis.global_tracks import GlobalTrajectories, TrackRows, global_trajectories, lane_of
from analysis.od import (
    OdParams,
    corridor_gates,
    covered_span,
    end_gates,
    lane_changes,
    od_error,
    od_summary,
    trips,
)
from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.evaluation.harness import local_stage, run_method
from sim_fleet.world import WorldConfig, build_world


@pytest.fixture(scope="module")
def merge_report():
    """60 s of the merge scenario (side-road traffic in and out), three methods in process;
    exact poses: the premise is a run whose handovers all succeed (docs/poses.md)."""
    world = build_world(WorldConfig(scenario="merge", duration_s=60.0, seed=0,
                                    pose_error=PoseErrorParams.none()))
    stage = local_stage(world)
    runs = {m: (run_method(world, stage, m), stage) for m in ("none", "paper", "skyrelay")}
    report, extra = analyse(world, runs, "merge")
    return world, report, extra


def test_od_of_a_short_run_equals_the_truth_when_every_handover_succeeds(merge_report):
    _, report, _ = merge_report
    sky, truth = report["methods"]["skyrelay"], report["truth"]
    assert sky["hosr"] == 1.0  # the premise: this run's handovers all succeed
    assert report["gates"] == ["west end", "east end", "north side road"]
    assert truth["trips"] >= 5 and truth["multi_drone_trips"] >= 3
    assert sky["od"]["matrix"] == truth["matrix"]
    assert sky["error"] == {"abs_error": 0, "error_share": 0.0}
    # Travel times differ only by when the detector first and last sees a vehicle.
    true_pairs = {(p["origin"], p["destination"], p["lane_changes"]): p for p in truth["pairs"]}
    for p in sky["od"]["pairs"]:
        if p["lane_changes"] == "all":
            t = true_pairs[p["origin"], p["destination"], "all"]
            assert p["trips"] == t["trips"]
            assert abs(p["travel_time_s"] - t["travel_time_s"]) < 1.5, (p, t)
            assert abs(p["mean_speed_kmh"] - t["mean_speed_kmh"]) < 3.0, (p, t)


def test_without_handover_no_trip_spans_two_drones(merge_report):
    _, report, _ = merge_report
    none, truth = report["methods"]["none"], report["truth"]
    assert none["od"]["multi_drone_trips"] == 0
    assert none["od"]["matrix"]["west end"]["east end"] == 0  # needs all three drones
    assert truth["matrix"]["west end"]["east end"] > 0
    assert none["error"]["abs_error"] >= truth["multi_drone_trips"]
    paper = report["methods"]["paper"]
    assert paper["error"]["abs_error"] > 0 and paper["hosr"] < 1.0


def test_lanes_count_from_the_right_edge_of_each_direction():
    d = np.array([-5.25, -1.75, 1.75, 5.25, -6.9, 0.1, 12.0, -30.0])
    assert lane_of(d, 14.0).tolist() == [0, 1, 1, 0, 0, 1, -1, -1]
    with pytest.raises(ValueError, match="lane width"):
        lane_of(d, 14.0, lane_width_m=9.0)


def test_a_lane_change_counts_only_once_the_new_lane_is_held():
    t = np.arange(0.0, 6.0, 0.1)
    lane = np.where(t < 2.0, 0, 1)
    assert lane_changes(t, lane, hold_s=1.0) == 1
    blip = lane.copy()
    blip[(t > 0.5) & (t < 0.8)] = 1  # 0.3 s in the next lane: jitter, not a change
    blip[(t > 3.0) & (t < 3.4)] = -1  # off the road for a moment: ignored
    assert lane_changes(t, blip, hold_s=1.0) == 1
    assert lane_changes(t, np.zeros(len(t), int), hold_s=1.0) == 0


def _trajectory(swarm, gid: str, s0: float, s1: float, d: float, seconds: float) -> TrackRows:
    t = np.arange(0.0, seconds, 0.1)
    s = np.linspace(s0, s1, len(t))
    xy = swarm.road.to_ground(s, d)
    nearest = [min(swarm.agents, key=lambda a: abs(swarm.agents[a].pose.x - x)) for x in xy[:, 0]]
    return TrackRows(np.array(nearest), t, np.zeros(len(t), int), np.full(len(t), gid),
                     xy[:, 0], xy[:, 1], np.full(len(t), 10.0), np.zeros(len(t)),
                     np.ones(len(t), bool))


def test_trip_ends_are_gates_only_near_the_span_ends_or_off_the_road(merge_report):
    swarm = merge_report[0].swarm
    s0, s1 = covered_span(swarm)
    assert s0 == pytest.approx(0.0, abs=1e-3) and s1 == pytest.approx(500.0, abs=1e-3)
    assert [g.name for g in end_gates(swarm)] == ["west end", "east end"]
    rows = TrackRows.concat([
        _trajectory(swarm, "through", 5.0, 495.0, -5.25, 40.0),  # west -> east
        _trajectory(swarm, "lost", 5.0, 250.0, -5.25, 20.0),  # its ID ends mid-corridor
        _trajectory(swarm, "back", 10.0, 20.0, -5.25, 3.0),  # starts and ends at one gate
        _trajectory(swarm, "blip", 100.0, 101.0, -5.25, 1.0),  # shorter than min_trip_s
    ])
    traj = global_trajectories(rows, swarm)
    gates = corridor_gates(traj, swarm)
    assert [g.kind for g in gates] == ["end", "end"]  # nothing started off the road
    found = {t.gid: (t.origin, t.destination) for t in trips(traj, swarm, gates, OdParams())}
    assert found == {"through": ("west end", "east end"), "lost": ("west end", None),
                     "back": (None, None)}
    summary = od_summary(trips(traj, swarm, gates), gates)
    assert summary["trips"] == 1 and summary["one_end_unknown"] == 1
    assert summary["matrix"]["west end"]["east end"] == 1
    assert od_error(summary, summary)["abs_error"] == 0


def test_global_trajectories_keep_one_sighting_per_time_the_deepest_inside(merge_report):
    swarm = merge_report[0].swarm
    t = np.array([0.0, 0.0, 0.1])
    rows = TrackRows(np.array(["uav1", "uav2", "uav2"]), t, np.array([1, 7, 7]),
                     np.array(["g", "g", "g"]), np.array([190.0, 190.5, 191.0]),
                     np.array([-5.0, -5.0, -5.0]), np.full(3, 10.0), np.zeros(3),
                     np.ones(3, bool))
    traj = global_trajectories(rows, swarm)
    assert isinstance(traj, GlobalTrajectories)
    assert traj.t.tolist() == [0.0, 0.1]
    assert traj.drone.tolist() == ["uav2", "uav2"]  # x=190 is nearer uav2's centre (250)
    assert traj.speed_kmh.tolist() == [36.0, 36.0]
    assert traj.heading_deg.tolist() == [90.0, 90.0]  # ENU heading 0 is due east
    assert traj.lat is None  # the simulated swarm has no origin
    with pytest.raises(ValueError, match="not in swarm"):
        global_trajectories(TrackRows(np.array(["uav9"]), [0.0], [1], ["g"], [0.0], [0.0],
                                      [0.0], [0.0], [True]), swarm)
