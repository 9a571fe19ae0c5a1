"""End to end: SUMO (or real trajectories) -> detections -> ByteTrack -> handover -> scores.

Short runs, so the bounds leave room for start-up effects (the corridor is already full of
traffic when the drones start); the README has the 10-minute figures.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from skyrelay.cli import main as cli
from perception.drone_tracker import drone_video_tracker
from sim_fleet.evaluation.handover_metrics import transits
from sim_fleet.evaluation.harness import (
    LocalStage, evaluate, local_stage, nan_to_none, run_method, score, splits_tracks)
from sim_fleet.evaluation.local_tracking import track_drone
from sim_fleet.evaluation.truth_matching import TrackTruth, match_tracks_to_truth
from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.world import FRAME_RATE_HZ, WorldConfig, build_world
from shared_data import shared_data

NGSIM = shared_data() / "ngsim_i80" / "trajectories.csv"

# scenario -> (skyrelay HOSR at least, paper HOSR at most or None); skyrelay measured 100 %
# (19 transits), 100 % (99), 100 % (50), 100 % (123); paper 89 %, 48 %, 42 %, 11 %
BOUNDS = {
    "free-flow": (0.95, None),
    "overtaking": (0.98, 0.8),
    "merge": (0.96, 0.8),
    "congestion": (0.97, 0.4),
}


@pytest.mark.parametrize("scenario", sorted(BOUNDS))
def test_each_scenario_runs_end_to_end_and_skyrelay_hands_over(scenario):
    # The bounds of the method itself, with exact poses: with the default pose errors the
    # first vehicles of each overlap come before the alignment has an estimate, which costs
    # a 60 s run 14-29 points (docs/poses.md); the slow test below has them.
    world = build_world(WorldConfig(scenario=scenario, duration_s=60.0, seed=1,
                                    pose_error=PoseErrorParams.none()))
    results = evaluate(world, ("none", "paper", "skyrelay"))
    sky, paper, none = (results[m].metrics for m in ("skyrelay", "paper", "none"))
    least, paper_most = BOUNDS[scenario]
    assert sky["transits"] >= 10
    assert sky["hosr"] >= least, sky
    assert none["hosr"] == 0.0 and none["handovers"] == 0
    assert sky["idf1"] > none["idf1"]
    if paper_most is not None:
        assert paper["hosr"] <= paper_most, paper  # the published method's weak regimes


@pytest.mark.slow
def test_with_the_default_pose_errors_the_alignment_keeps_the_handovers():
    # Measured 97.8 % (93 transits; 98.9 % before the drones corrected their own poses);
    # skyrelay without the alignment 0 % (docs/poses.md).
    world = build_world(WorldConfig(scenario="free-flow", duration_s=300.0, seed=11))
    assert not world.config.pose_error.is_none
    sky = evaluate(world, ("skyrelay",))["skyrelay"].metrics
    assert sky["transits"] >= 80
    assert sky["hosr"] >= 0.97, sky


def test_coasted_and_late_rows_are_output_only_and_lift_idf1():
    world = build_world(WorldConfig(scenario="overtaking", duration_s=30.0, seed=1))
    coasting = local_stage(world)
    off = replace(drone_video_tracker(FRAME_RATE_HZ).params, coast_frames=0)
    plain = {a: track_drone(a, o.camera, world.believed_poses[a], o.det, FRAME_RATE_HZ, off).seen()
             for a, o in world.outputs.items()}
    baseline = LocalStage(plain, {a: match_tracks_to_truth(
        plain[a], o.gt, o.gt_to_vehicle, world.frame_times) for a, o in world.outputs.items()})
    for agent, tracks in coasting.tracks.items():
        assert tracks.coasted.any() and tracks.late.any()
        # The engine, the kinematics and the truth behind HOSR see what they saw without it.
        assert tracks.observations_by_time() == plain[agent].observations_by_time()
        seen = tracks.seen()
        for name in ("frame", "track_id", "xyxy", "speed", "heading", "moving"):
            np.testing.assert_array_equal(getattr(seen, name), getattr(plain[agent], name))
        assert coasting.truth[agent] == baseline.truth[agent]
    with_coast = score(world, coasting, run_method(world, coasting, "skyrelay"))
    without = score(world, baseline, run_method(world, baseline, "skyrelay"))
    assert with_coast["hosr"] == without["hosr"]
    assert with_coast["idf1"] > without["idf1"] and with_coast["mota"] > without["mota"]


def test_real_ngsim_trajectories_run_through_the_same_pipeline():
    if not NGSIM.is_file():
        pytest.skip(f"shared data not found at {NGSIM}")
    # Exact poses, as the README's NGSIM figure (60 s is too short for the pose alignment).
    world = build_world(WorldConfig(trajectories=NGSIM, duration_s=60.0,
                                    pose_error=PoseErrorParams.none()))
    assert len(world.swarm.edges) == 2  # one direction of travel: uav1 -> uav2 -> uav3
    results = evaluate(world, ("paper", "skyrelay"))
    assert results["skyrelay"].metrics["hosr"] >= 0.95
    assert results["skyrelay"].metrics["hosr"] > results["paper"].metrics["hosr"]


def test_eval_cli_writes_json_report_and_mot_files(tmp_path, capsys):
    out = tmp_path / "result.json"
    code = cli(["eval", "--scenario", "free-flow", "--duration", "20", "--method", "skyrelay",
                "--json", str(out), "--report", str(tmp_path / "report"),
                "--out", str(tmp_path / "mot")])
    assert code == 0
    document = json.loads(out.read_text())
    assert document["scenario"] == "free-flow"
    assert set(document["skyrelay"]) >= {"hosr", "idf1", "mota", "hota", "deta", "assa", "loca",
                                         "handovers", "false_handovers", "missed_handovers"}
    assert 0.0 <= document["skyrelay"]["idf1"] <= 1.0
    assert 0.0 < document["skyrelay"]["hota"] <= 1.0
    assert (tmp_path / "report" / "report.md").is_file()
    assert (tmp_path / "report" / "hosr_by_method.png").stat().st_size > 1000
    assert (tmp_path / "mot" / "skyrelay" / "uav2" / "pred.txt").is_file()
    printed = capsys.readouterr().out
    assert "skyrelay" in printed and "HOTA" in printed


def test_eval_frames_mode_renders_detects_and_hands_over(tmp_path):
    out = tmp_path / "frames.json"
    # Exact poses: 12 s is too short for the pose alignment; this tests the detector path.
    code = cli(["eval", "--scenario", "overtaking", "--duration", "12", "--method", "skyrelay",
                "--mode", "frames", "--render-size", "960x540", "--pose-error", "none",
                "--json", str(out)])
    assert code == 0
    document = json.loads(out.read_text())
    assert document["settings"]["mode"] == "frames"
    assert document["settings"]["render_size"] == [960, 540]
    skyrelay = document["skyrelay"]
    assert skyrelay["transits"] >= 10 and skyrelay["hosr"] >= 0.85
    assert skyrelay["idf1"] >= 0.8


@pytest.mark.parametrize("argv, message", [
    (["--mode", "frames", "--detector", "yolo:/nonexistent.onnx"],
     "/nonexistent.onnx: no such model file"),
    (["--mode", "frames", "--render-size", "1000x1000"], "aspect ratios differ"),
    (["--duration", "0"], "duration must be > 0"),
    (["--misalign", "80"], "misalign must be in"),
    (["--trajectories", "/nonexistent.csv"], "cannot read trajectory file"),
    (["--detections", "ideal", "--mode", "frames"], "--detections ideal replaces the detector"),
])
def test_eval_cli_rejects_bad_arguments_with_one_line(argv, message, capsys):
    assert cli(["eval", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1]


def test_eval_cli_rejects_a_bad_render_size_at_parsing(capsys):
    with pytest.raises(SystemExit) as stop:
        cli(["eval", "--render-size", "wide"])
    assert stop.value.code == 2
    assert "expected WIDTHxHEIGHT in pixels (>= 32), got 'wide'" in capsys.readouterr().err


def test_eval_cli_rejects_a_malformed_trajectory_csv(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,vehicle_id,x\n0.0,1,2.0\n")
    assert cli(["eval", "--trajectories", str(bad)]) == 2
    assert "bad.csv" in capsys.readouterr().err


def test_a_handover_succeeds_with_any_upstream_id_of_the_same_vehicle_only():
    world = build_world(WorldConfig(scenario="free-flow", duration_s=40.0, seed=2))
    stage = local_stage(world)
    result = run_method(world, stage, "skyrelay")
    first = next(t for t in transits(world.swarm, stage.truth, result.gids, result.assignments,
                                     world.truth) if t.success)
    up, down = first.edge.split("->")
    down_track = stage.truth[down].tracks_of(first.vehicle)[0]
    # Upstream broke its track of the vehicle at once and minted a new ID for the rest: the
    # downstream still carrying the older ID carries the vehicle's own ID.
    broken = TrackTruth(dict(stage.truth[up].vehicle_of), dict(stage.truth[up].span),
                        dict(stage.truth[up].vehicle_first_seen))
    broken.vehicle_of[-1] = first.vehicle
    broken.span[-1] = (first.t_entry - 0.1, first.t_entry + 5.0)
    gids = {a: dict(ids) for a, ids in result.gids.items()}
    gids[up][-1] = "minted-after-the-break"

    def outcome(gid_down):
        gids[down][down_track] = gid_down
        return next(t for t in transits(world.swarm, {**stage.truth, up: broken}, gids,
                                        result.assignments, world.truth)
                    if (t.edge, t.vehicle) == (first.edge, first.vehicle))

    kept = outcome(first.gid_down)
    assert kept.gid_up == "minted-after-the-break" and kept.success
    other = next(g for tid, g in result.gids[up].items()
                 if stage.truth[up].vehicle_of.get(tid) not in (None, first.vehicle))
    assert not outcome(other).success  # another vehicle's upstream ID
    assert not outcome(None).success


def test_only_skyrelay_gets_tracks_split_where_they_may_have_changed_vehicles():
    world = build_world(WorldConfig(scenario="congestion", duration_s=40.0, seed=1))
    assert [splits_tracks(world, m) for m in ("none", "fifo", "paper", "reid", "skyrelay")] == [
        False, False, False, False, True]
    results = evaluate(world, ("none", "paper", "skyrelay"))
    whole, split = results["paper"].stage, results["skyrelay"].stage
    assert results["none"].stage is whole and split is not whole
    # Splitting adds tracks (young ones lost and not re-found, restarts off course).
    count = {name: sum(len(set(tr.track_id.tolist())) for tr in stage.tracks.values())
             for name, stage in (("whole", whole), ("split", split))}
    assert count["split"] > count["whole"]


def test_evaluating_in_two_forked_workers_gives_what_one_process_gives():
    world = build_world(WorldConfig(scenario="overtaking", duration_s=30.0, seed=2))
    serial = evaluate(world, ("none", "fifo", "skyrelay"))
    forked = evaluate(world, ("none", "fifo", "skyrelay"), workers=2)
    assert list(forked) == list(serial)
    for method, result in serial.items():
        assert forked[method].gids == result.gids
        assert nan_to_none(forked[method].metrics) == nan_to_none(result.metrics)  # nan != nan
        assert forked[method].stage.tracks.keys() == result.stage.tracks.keys()
