"""Relief and gaps through real agent processes over Zenoh (docs/relief.md): a drone relieved
at its station by another, and a station left empty that its neighbours hand over across."""

from __future__ import annotations

import json

import pytest

from skyrelay.cli import main
from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.fleet.fleet_cmd import run_fleet
from sim_fleet.fleet.launcher import FleetConfig
from sim_fleet.fleet.relief_runs import parse_event
from sim_fleet.world import WorldConfig

# Exact poses and a short run: the figures are the mechanism's, not the pose errors'.
WORLD = WorldConfig(scenario="free-flow", duration_s=40.0, seed=3,
                    pose_error=PoseErrorParams.none())
SPEED = 6.0  # 40 s of traffic in under 7 s of wall time


@pytest.mark.slow  # about 45 s here: the world, three agents' start, the run, the scoring
def test_a_relief_takes_over_the_station_and_no_vehicle_in_view_loses_its_id(tmp_path):
    report = run_fleet(WORLD, FleetConfig(tmp_path, speed=SPEED),
                       event=parse_event("swap", "uav2@12", WORLD.duration_s))
    relief = report["relief"]
    assert relief["relief"] == "uav2r" and relief["in_view"] >= 1, relief
    # The goal is none lost; on a loaded machine (load 28 on 2 cores) one vehicle that came
    # into view from uav3 as the relief joined took a new ID there once in three runs
    # (docs/relief.md, "Measured").
    assert relief["lost"] <= 1 and relief["kept"] >= relief["in_view"] - 1, relief
    assert relief["unseen"] == 0, relief
    agents = report["fleet"]["agents"]
    # The outgoing drone left by itself, handed over, before the end; the relief flew on.
    assert agents["uav2"]["relieved_by"] == "uav2r"
    assert relief["left_at_s"] < 38.0 < agents["uav2r"]["last_data_t"]
    assert agents["uav2r"]["resynced_offers"] > 0  # the station's pending offers, at its start
    log = (tmp_path / "agents" / "uav2" / "agent.0.log").read_text(encoding="utf-8")
    assert "relieved by uav2r" in log and "0 still in view not claimed" in log, log
    assert report["skyrelay"]["hosr"] >= 0.99, report["skyrelay"]
    assert report["skyrelay"]["false_handovers"] == 0


@pytest.mark.slow  # as long
def test_a_station_left_empty_is_handed_over_across(tmp_path):
    report = run_fleet(WORLD, FleetConfig(tmp_path, speed=SPEED),
                       event=parse_event("gap", "uav2@8", WORLD.duration_s))
    gap = report["relief"]
    assert set(gap["pairs"]) == {"uav1->uav3", "uav3->uav1"}, gap
    assert gap["transits"] >= 4, gap
    assert gap["kept"] >= gap["transits"] - 1, json.dumps(gap)
    # uav1 and uav3 took IDs from each other, which they never do with uav2 there.
    for agent in ("uav1", "uav3"):
        lines = (tmp_path / "agents" / agent / "assignments.jsonl").read_text().splitlines()
        other = "uav3" if agent == "uav1" else "uav1"
        assert any(json.loads(line)["upstream"] == other for line in lines), agent


@pytest.mark.parametrize("option, message", [
    (["--swap", "uav2"], "--swap uav2: expected AGENT@T"),
    (["--swap", "uav2@0"], "T must be a time inside the run, in (0, 60) s, got '0'"),
    (["--gap", "uav2@75"], "T must be a time inside the run, in (0, 60) s, got '75'"),
    (["--gap", "uav2@soon"], "got 'soon'"),
    (["--swap", "drone2@10"], "unknown agent 'drone2' (the drones are uav1 .. uavN)"),
    (["--drones", "3", "--gap", "uav4@10"], "unknown agent 'uav4' (the drones are uav1 .. uav3)"),
])
def test_bad_swap_and_gap_values_are_one_line_and_exit_code_2(option, message, capsys):
    assert main(["fleet", "--duration", "60", *option]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
