"""Faults on three real agent processes over real Zenoh (``sim_fleet.fleet.faults``).

Each run is bounded by the launcher (agents still running past the expected end plus a margin
are stopped, and ``Fleet.close`` stops every process whatever happens); proxies are closed in
``run_fault``. The in-process run on the same input is the baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.fleet.faults import Fault, bound_s, run_fault
from sim_fleet.evaluation.harness import LocalStage, MethodResult, local_stage, run_method, score
from sim_fleet.traffic.lane_traffic import free_flow, road_length_for
from sim_fleet.traffic.trajectories import write_trajectory_csv
from sim_fleet.world import World, WorldConfig, build_world

SPEED = 5.0  # 30 s of traffic in 6 s of wall time; the watermark's bound is then 1 s of wall time
OFFSETS = {"uav1": 0.2, "uav2": -0.2, "uav3": 0.1}


@dataclass
class Reference:
    world: World
    stage: LocalStage
    result: MethodResult


def build_reference(tmp_path_factory, pose_error: PoseErrorParams | None = None) -> Reference:
    path = tmp_path_factory.mktemp("traffic") / "traffic.csv"
    write_trajectory_csv(free_flow(road_length_for(3, 120.0, 40.0), 30.0,
                                   np.random.default_rng(0)), path)
    extra = {} if pose_error is None else {"pose_error": pose_error}
    world = build_world(WorldConfig(duration_s=30.0, drones=3, overlap_m=40.0,
                                    trajectories=path, **extra))
    stage = local_stage(world)
    return Reference(world, stage, run_method(world, stage, "skyrelay"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Reference:
    # The default pose errors: the faults' bounds are the in-process run's IDs, which the
    # agents match with them too (every estimate a function of data time, docs/poses.md).
    return build_reference(tmp_path_factory)


@pytest.fixture(scope="module")
def exact_reference(tmp_path_factory) -> Reference:
    # Exact poses: a restarted agent goes on from its journaled pose correction and
    # alignments, but with pose errors a vehicle entering late in the run (uav3 -> uav2, 1.4 s
    # before its end) lost its ID in one run of four under load (docs/poses.md).
    return build_reference(tmp_path_factory, PoseErrorParams.none())


def run(reference: Reference, fault: Fault, tmp_path, speed: float = SPEED):
    return run_fault(reference.world, fault, tmp_path, speed=speed,
                     baseline=reference.result.gids, baseline_stage=reference.stage)


@pytest.mark.parametrize("fault", [
    Fault("dup + reorder", impair="dup=0.3,reorder=0.3,seed=2"),
    Fault("delay inside the bound", delay_s=0.3, jitter_s=0.3),
], ids=["dup-reorder", "delay"])
def test_faults_inside_the_bounds_keep_every_id_of_the_in_process_run(reference, tmp_path, fault):
    assert fault.delay_s + fault.jitter_s < bound_s(reference.world, SPEED)
    result = run(reference, fault, tmp_path)
    assert all(code == 0 for code in result.codes.values())
    assert result.parity == 1.0
    assert result.offers_lost == 0 and result.rejected == 0
    assert result.metrics["handovers"] >= 20
    if fault.impair:
        impaired = [s[-1]["impaired"] for s in result.summaries.values()]
        assert all(i["duplicated"] > 0 and i["reordered"] > 0 for i in impaired)


def test_a_cut_link_heals_and_only_vehicles_in_transit_lose_their_ids(reference, tmp_path):
    fault = Fault("cut", at_s=8.0, down_s=2.0, cut=("uav1", "uav2"))
    result = run(reference, fault, tmp_path)
    assert all(code == 0 for code in result.codes.values())
    last = {a: s[-1] for a, s in result.summaries.items()}
    # Both ends saw the other go and come back by themselves, and asked again for its buffer.
    assert last["uav1"]["reconnects"] >= 1 and last["uav2"]["reconnects"] >= 1
    assert last["uav3"]["reconnects"] == 0  # its link was never cut
    assert result.lost_in_window > 0  # the cut did cost handovers ...
    assert result.lost_outside == 0  # ... but only of vehicles in transit meanwhile
    assert result.metrics["hosr"] < 1.0


def test_a_hung_agent_resumes_and_only_vehicles_in_transit_lose_their_ids(reference, tmp_path):
    fault = Fault("hang", at_s=8.0, down_s=2.0, hang="uav2")
    result = run(reference, fault, tmp_path)
    assert all(code == 0 for code in result.codes.values())
    summary = result.summaries["uav2"][-1]
    assert summary["frames_skipped_late"] > 0  # it rejoined the present
    assert result.lost_outside == 0


def test_clock_offsets_are_estimated_by_probes_and_corrected(reference, tmp_path):
    result = run(reference, Fault("clocks", clock_offsets_s=OFFSETS, clock_sync=True), tmp_path)
    assert all(code == 0 for code in result.codes.values())
    for agent, summaries in result.summaries.items():
        estimates = summaries[-1]["clock_offsets_s"]
        for peer, estimate in estimates.items():
            truth = OFFSETS[peer] - OFFSETS[agent]  # their clock minus ours
            # Data time runs at SPEED x: a 1 ms round trip is 5 ms of data time.
            assert estimate["offset"] == pytest.approx(truth, abs=0.02)
            assert estimate["samples"] >= 5
        assert len(estimates) == (1 if agent in ("uav1", "uav3") else 2)
    # 400 ms between neighbours is far inside the 3 s time gate: the IDs stay those of the
    # in-process run (up to a joint window that the shifted clocks group differently).
    assert result.parity >= 0.95 and result.offers_lost == 0
    in_process = score(reference.world, reference.stage, reference.result)
    assert result.metrics["hosr"] >= in_process["hosr"] - 0.05


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["uav1", "uav2", "uav3"])
def test_kill_9_of_any_agent_costs_only_the_vehicles_in_transit(exact_reference, tmp_path,
                                                                agent):
    result = run(exact_reference, Fault("kill", at_s=8.0, down_s=2.0, kill=agent), tmp_path,
                 speed=3.0)
    assert all(code == 0 for code in result.codes.values())
    assert result.restarts == 1 and result.summaries[agent][-1]["epoch"] == 1
    assert result.lost_outside == 0
    # The resync floor: the restarted agent waits for no number its previous run took.
    assert result.offers_lost == 0


@pytest.mark.slow
def test_a_restarted_agent_takes_back_the_ids_of_the_vehicles_still_in_view(reference, tmp_path):
    # At half real time, kill -9 for 0.5 s: the restart (imports, Zenoh, resync: 2 to 10 s
    # of wall time on a loaded machine) sees again some of what uav2 saw (120 m of view at
    # 13 m/s), and its new tracks take the journaled IDs back by position.
    result = run(reference, Fault("kill", at_s=8.0, down_s=0.5, kill="uav2"), tmp_path,
                 speed=0.5)
    assert all(code == 0 for code in result.codes.values())
    restarted = result.summaries["uav2"][-1]
    assert restarted["epoch"] == 1 and restarted["journaled_tracks"] >= 3
    # How many are still in view depends on how long the restart took in wall time: 3-5
    # alone, 2 in two slow runs out of many (one beside `make test`, one alone).
    assert restarted["taken_back"] >= 2
    assert result.lost_outside == 0 and result.offers_lost == 0


@pytest.mark.slow
def test_telemetry_that_stops_mid_flight_costs_only_the_vehicles_in_transit(reference, tmp_path):
    result = run(reference, Fault("mute", at_s=8.0, mute="uav2", mute_s=10.0), tmp_path)
    assert all(code == 0 for code in result.codes.values())
    last = {a: s[-1] for a, s in result.summaries.items()}
    assert last["uav2"]["stale_spells"] == 1 and last["uav2"]["frames_stale_pose"] >= 30
    assert last["uav1"]["frames_stale_pose"] == last["uav3"]["frames_stale_pose"] == 0
    assert result.lost_outside == 0 and result.offers_lost == 0
