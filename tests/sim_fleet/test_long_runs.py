"""Ten-minute scenarios (the README's table), behind the ``slow`` marker: `.ci/run` runs them."""

from __future__ import annotations

import pytest

from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.evaluation.harness import evaluate
from sim_fleet.evaluation.parallel import available_workers
from sim_fleet.world import WorldConfig, build_world

pytestmark = pytest.mark.slow
# The README table's floors are the method's, with exact poses; the default pose errors have
# their own runs below (docs/poses.md).
EXACT = PoseErrorParams.none()

# scenario -> skyrelay HOSR at least (measured 99.6 %, 100 %; IDF1 98.2 %, 98.4 %)
FLOORS = {"free-flow": 0.99, "overtaking": 0.995}


@pytest.mark.parametrize("scenario", sorted(FLOORS))
def test_ten_minutes_skyrelay_beats_every_baseline(scenario):
    world = build_world(WorldConfig(scenario=scenario, duration_s=600.0, seed=0,
                                    pose_error=EXACT))
    results = {m: r.metrics for m, r in evaluate(world, workers=available_workers()).items()}
    sky = results.pop("skyrelay")
    assert sky["hosr"] >= FLOORS[scenario] and sky["idf1"] >= 0.975, sky
    assert all(sky["hosr"] > m["hosr"] and sky["idf1"] > m["idf1"] for m in results.values())


# scenario -> skyrelay HOSR at least with the default pose errors, ten minutes of seed 0
# (measured 99.8 % and 99.8 %, IDF1 97.7 % and 98.3 %; before the alignment followed its
# recent vehicles, 97.0 % and 97.2 %: a GNSS bias that wandered 2 m held a lock off).
FLOORS_WITH_ERRORS = {"merge": 0.995, "overtaking": 0.995}


@pytest.mark.parametrize("scenario", sorted(FLOORS_WITH_ERRORS))
def test_ten_minutes_with_the_default_pose_errors_keep_handovers(scenario):
    world = build_world(WorldConfig(scenario=scenario, duration_s=600.0, seed=0))
    sky = evaluate(world, ("skyrelay",))["skyrelay"].metrics
    assert sky["hosr"] >= FLOORS_WITH_ERRORS[scenario] and sky["idf1"] >= 0.97, sky


def test_twenty_metres_of_misalignment_costs_little_in_free_flow():
    world = build_world(WorldConfig(scenario="free-flow", duration_s=600.0, misalign_m=20.0,
                                    pose_error=EXACT))
    sky = evaluate(world, ("skyrelay",))["skyrelay"].metrics
    assert sky["hosr"] >= 0.99, sky  # measured 99.6 %


def test_ten_minutes_of_the_jam_keep_handovers_and_identities():
    # Stop-and-go, vehicles standing at the frame edges and in the overlaps for minutes.
    world = build_world(WorldConfig(scenario="congestion", duration_s=600.0, seed=0,
                                    pose_error=EXACT))
    sky = evaluate(world, ("skyrelay",))["skyrelay"].metrics
    assert sky["hosr"] >= 0.995 and sky["idf1"] >= 0.975, sky  # measured 99.7 %, 98.0 %


# Road networks (sim_fleet.traffic.map_scenarios), exact poses, 300 s of seed 5: skyrelay HOSR
# at least (measured 92.1 %, 94.3 %; the paper's method 68.5 %, 32.7 %).
NETWORK_FLOORS = {"intersection": 0.90, "roundabout": 0.92}


@pytest.mark.parametrize("scenario", sorted(NETWORK_FLOORS))
def test_road_network_scenarios_hand_over_far_better_than_the_paper(scenario):
    world = build_world(WorldConfig(scenario=scenario, duration_s=300.0, seed=5,
                                    pose_error=EXACT))
    results = {m: r.metrics for m, r in evaluate(world, ("paper", "skyrelay"),
                                                 workers=available_workers()).items()}
    sky, paper = results["skyrelay"], results["paper"]
    assert sky["hosr"] >= NETWORK_FLOORS[scenario] and sky["hosr"] > paper["hosr"] + 0.15, sky
