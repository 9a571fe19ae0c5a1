"""The agent's parts without a network: journal, det replay, local stage, launcher helpers,
and a clean stop of a real agent process on SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from skyrelay.cli import main as cli
from agent.config import detector_spec, load_swarm_file
from agent.frames import DetectionReplay, FrameSourceError, VideoSource, read_frame_times
from agent.journal import JOURNAL_FILE, OutgoingJournal
from agent.agent_outputs import AgentOutputs
from perception.local_stage import LocalStage
from perception.detections import Detections
from handover.camera import CameraSpec, NadirCamera, Pose
from handover.identity import IdentityParams
from handover.messages import Offer, ResyncFloor
from handover.outgoing import OutgoingState
from handover.params import HandoverParams
from sim_fleet.fleet.fleet_results import parity, read_tracks
from sim_fleet.drones.swarm_layout import toml_text
from sim_fleet.fleet.launcher import fleet_swarm_mapping, free_ports
from sim_fleet.evaluation.local_tracking import detections_of_frame, track_drone
from sim_fleet.evaluation.motformat import MotTable, write_mot
from sim_fleet.render.video import write_mp4
from sim_fleet.world import FRAME_RATE_HZ, WorldConfig, build_world

ROOT = Path(__file__).resolve().parents[2]


def offer(seq: int, gid: str, t: float, receiver: str = "uav2") -> Offer:
    return Offer("uav1", receiver, seq, gid, "eastbound", 1.0, t, 170.0, -0.3, 12.0, 0.0)


@pytest.fixture(scope="module")
def world():
    return build_world(WorldConfig(scenario="overtaking", duration_s=8.0))


def test_a_restart_gets_its_pending_offers_sequence_numbers_and_a_new_epoch(tmp_path):
    params = HandoverParams()
    journal = OutgoingJournal(tmp_path, "uav1", params)
    assert (journal.epoch, journal.state, journal.restored) == (0, OutgoingState(), 0)
    journal.record(offer(1, "uav1-4", 1.0))
    journal.record(offer(2, "uav1-5", 1.5))
    journal.record(offer(3, "uav1-4", 2.0))
    journal.record(offer(1, "uav1-4", 2.0, receiver="uav0"))
    journal.retire([("uav2", "uav1-5"), ("uav2", "uav1-99")], 2.0)  # uav1-99: nothing to drop
    journal.close()
    with open(tmp_path / JOURNAL_FILE, "a", encoding="utf-8") as f:
        f.write('{"offer": {"v": 1, "k": "off')  # torn by a kill -9 mid-write
    restarted = OutgoingJournal(tmp_path, "uav1", params)
    assert restarted.epoch == 1 and restarted.bad_lines == 1
    assert restarted.state.last_seq == {"uav2": 3, "uav0": 1}
    assert restarted.pending("uav2") == [offer(1, "uav1-4", 1.0), offer(3, "uav1-4", 2.0)]
    assert restarted.restored == 2 and restarted.pending_count == 2  # (peer, gid) pairs
    assert set(restarted.state.offers) == {offer(1, "uav1-4", 1.0), offer(3, "uav1-4", 2.0),
                                           offer(1, "uav1-4", 2.0, receiver="uav0")}
    restarted.retire([("uav0", "uav1-4")], 3.0)
    restarted.close()
    third = OutgoingJournal(tmp_path, "uav1", params)
    assert third.epoch == 2 and third.state.last_seq == {"uav2": 3, "uav0": 1}
    assert third.pending("uav0") == [] and third.restored == 1
    third.close()
    lines = (tmp_path / JOURNAL_FILE).read_text().splitlines()
    assert len(lines) == 2 + 2  # compacted: start, seq and the two pending samples


def test_a_resync_answer_ends_with_the_floor_of_the_numbers_used(tmp_path):
    journal = OutgoingJournal(tmp_path, "uav1", HandoverParams())
    assert journal.answer("uav2") == [ResyncFloor("uav1", "uav2", 0.0, 0)]  # nothing numbered
    journal.record(offer(1, "uav1-4", 1.0))
    journal.record(offer(2, "uav1-5", 1.5))
    journal.retire([("uav2", "uav1-5")], 3.0)  # data time goes on
    assert journal.answer("uav2") == [offer(1, "uav1-4", 1.0),
                                      ResyncFloor("uav1", "uav2", 3.0, 2)]
    journal.close()
    restarted = OutgoingJournal(tmp_path, "uav1", HandoverParams())
    # Its numbers go on from the file; its data time is the newest the file had.
    assert restarted.answer("uav2")[-1] == ResyncFloor("uav1", "uav2", 1.5, 2)
    restarted.close()


def test_a_floor_never_covers_a_pending_offer_missing_from_its_answer(tmp_path):
    # The loop records while Zenoh's threads answer: the floor and the pending offers are read
    # together, so every number up to the floor is in the answer (nothing is claimed here).
    journal = OutgoingJournal(tmp_path, "uav1", HandoverParams(max_offers_per_upstream=10_000))
    done = threading.Event()

    def record() -> None:
        for seq in range(1, 3001):
            journal.record(offer(seq, f"uav1-{seq}", 1.0))
        done.set()

    writer = threading.Thread(target=record)
    writer.start()
    answers = 0
    try:
        while not done.is_set() or answers == 0:
            *offers, floor = journal.answer("uav2")
            assert {o.seq for o in offers} == set(range(1, floor.seq + 1))
            answers += 1
        writer.join(timeout=30.0)
        # The writer may finish between the last answer and the check of `done`.
        *offers, floor = journal.answer("uav2")
        assert {o.seq for o in offers} == set(range(1, floor.seq + 1))
    finally:
        writer.join(timeout=30.0)
        journal.close()
    assert answers > 1 and floor.seq == 3000


def write_det(tmp_path: Path, det: MotTable, times: np.ndarray) -> Path:
    (tmp_path / "det").mkdir(parents=True, exist_ok=True)
    write_mot(det, tmp_path / "det" / "det.txt")
    with open(tmp_path / "frame_times.csv", "w", encoding="utf-8") as f:
        f.write("frame,t\n")
        f.writelines(f"{k + 1},{t!r}\n" for k, t in enumerate(times.tolist()))
    return tmp_path / "det" / "det.txt"


def test_det_replay_gives_the_in_process_detections_and_counts_bad_lines(world, tmp_path):
    out = world.outputs["uav1"]
    path = write_det(tmp_path, out.det, world.frame_times)
    with open(path, "a", encoding="utf-8") as f:
        f.write("x,-1,1,2,3,4,0.9,2,-1,-1\n")  # not a number
        f.write("9999,-1,1,2,3,4,0.9,2,-1,-1\n")  # a frame past the end
        f.write("3,-1,1,2,-3,4,0.9,2,-1,-1\n")  # a negative width
    replay = DetectionReplay(path)
    assert replay.bad_lines == 3 and replay.frame_rate_hz == FRAME_RATE_HZ
    frames = list(replay)
    assert [f.index for f in frames] == list(range(1, len(world.frame_times) + 1))
    assert [f.t for f in frames] == world.frame_times.tolist()
    for frame in frames:
        want = detections_of_frame(out.det, np.flatnonzero(out.det.frame == frame.index))
        assert np.array_equal(frame.detections.xyxy, want.xyxy)
        assert np.array_equal(frame.detections.confidence, want.confidence)
        assert np.array_equal(frame.detections.class_id, want.class_id)
    (tmp_path / "frame_times.csv").write_text("frame,t\n1,0.0\n3,0.2\n")
    with pytest.raises(FrameSourceError, match=r"frame_times\.csv:3: frames must count"):
        read_frame_times(tmp_path / "frame_times.csv")


def test_a_video_file_takes_its_frame_times_from_a_csv(tmp_path):
    video = tmp_path / "v.mp4"
    write_mp4([np.full((64, 96, 3), k * 40, np.uint8) for k in range(4)], video, 10.0)
    assert [f.t for f in VideoSource(str(video))] == [0.0, 0.1, 0.2, 0.3]
    times = tmp_path / "frame_times.csv"
    times.write_text("frame,t\n1,5.0\n2,5.25\n3,5.5\n")  # fewer times than frames: cut there
    frames = list(VideoSource(str(video), frame_times=times))
    assert [(f.index, f.t) for f in frames] == [(1, 5.0), (2, 5.25), (3, 5.5)]
    assert frames[0].image.shape == (64, 96, 3)
    with pytest.raises(FrameSourceError, match="frame times apply to video files only"):
        VideoSource("rtsp://127.0.0.1:1/none", frame_times=times)


def _swarm_with_detector(folder: Path, detector: str) -> Path:
    text = (ROOT / "deploy" / "swarm-3.toml").read_text()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "swarm.toml"
    path.write_text(text.replace("[defaults.camera]",
                                 f'[defaults]\ndetector = "{detector}"\n\n[defaults.camera]'))
    return path


@pytest.mark.parametrize("named, resolved", [
    ("yolo:models/visdrone.onnx", "yolo:{folder}/models/visdrone.onnx"),  # from the file's folder
    ("yolo:/opt/m.onnx", "yolo:/opt/m.onnx"),
    ("motion", "motion"),
    # The model's options ride along; a names file is found beside the swarm file too.
    ("yolo:m.onnx;classes=car=0;names=n.txt;gsd=0.05",
     "yolo:{folder}/m.onnx;classes=car=0;names={folder}/n.txt;gsd=0.05"),
])
def test_the_swarm_file_names_the_agents_detector(tmp_path, named, resolved):
    path = _swarm_with_detector(tmp_path / "conf", named)
    swarm = load_swarm_file(path)
    assert detector_spec(swarm, "uav2", path) == resolved.format(folder=path.parent)


def test_a_bad_detector_in_the_swarm_file_stops_the_agent_before_it_starts(tmp_path, capsys):
    path = _swarm_with_detector(tmp_path / "conf", "yolo:missing.onnx")
    video = tmp_path / "v.mp4"
    write_mp4([np.zeros((64, 96, 3), np.uint8)] * 2, video, 10.0)
    assert cli(["agent", "--swarm", str(path), "--id", "uav1", "--video", str(video),
                "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"{path}: uav1's detector yolo:{path.parent / 'missing.onnx'}" in err
    assert "no such model file" in err
    assert not (tmp_path / "out").exists()


def test_the_local_stage_gives_the_observations_and_rows_of_track_drone(world, tmp_path):
    coasted = late = 0
    for agent in world.outputs:
        out, poses = world.outputs[agent], world.poses[agent]
        tracks = track_drone(agent, out.camera, poses, out.det, FRAME_RATE_HZ)
        want = tracks.observations_by_time()
        stage = LocalStage(out.camera, FRAME_RATE_HZ)
        outputs = AgentOutputs(tmp_path / agent, 0)
        for k, t in enumerate(poses.t.tolist()):
            dets = detections_of_frame(out.det, np.flatnonzero(out.det.frame == k + 1))
            got = stage.step(t, dets, poses.pose(k))
            assert got.observations == want.get(t, [])
            outputs.tracks(k + 1, t, got, lambda local_id: (None, False))
        outputs.close()
        # tracks.csv holds track_drone's rows, coasted and late ones included, to its written
        # digits; a late row has the frame and time of the frame before.
        back = read_tracks(tmp_path / agent / "tracks.csv", agent)
        for name in ("frame", "t", "track_id", "moving", "coasted", "late"):
            np.testing.assert_array_equal(getattr(back, name), getattr(tracks, name))
        for name, digits in (("xyxy", 2), ("x", 3), ("y", 3), ("speed", 3), ("heading", 4)):
            np.testing.assert_allclose(getattr(back, name), getattr(tracks, name),
                                       rtol=0, atol=0.51 * 10.0 ** -digits)
        coasted += int(tracks.coasted.sum())
        late += int(tracks.late.sum())
        # A late row is never an observation: the track was not confirmed yet on its frame.
        late_rows = set(zip(tracks.t[tracks.late].tolist(), tracks.track_id[tracks.late].tolist()))
        observed = {(t, o.local_id) for t, items in want.items() for o in items}
        assert late_rows and not late_rows & observed
    assert coasted > 0 and late > 0


def test_the_fleet_swarm_file_reads_back_as_the_worlds_swarm(world):
    endpoints = [f"tcp/127.0.0.1:{p}" for p in free_ports(3)]
    mapping = fleet_swarm_mapping(world, endpoints)
    assert tomllib.loads(toml_text(mapping)) == mapping
    assert [a["endpoint"] for a in mapping["agents"]] == endpoints


def test_parity_is_the_share_of_equal_global_ids():
    ref = {"uav1": {1: "a", 2: "b"}, "uav2": {1: "a"}}
    assert parity(ref, ref) == 1.0
    assert parity(ref, {"uav1": {1: "a", 2: "c"}, "uav2": {1: "a", 5: "x"}}) == 0.5


def test_sigterm_stops_an_agent_with_a_flush_and_a_summary(world, tmp_path):
    mapping = tomllib.loads((ROOT / "deploy" / "swarm-3.toml").read_text())
    for agent, port in zip(mapping["agents"], free_ports(3)):
        agent["endpoint"] = f"tcp/127.0.0.1:{port}"
    (tmp_path / "swarm.toml").write_text(toml_text(mapping))
    det = write_det(tmp_path / "uav1", world.outputs["uav1"].det, world.frame_times)
    process = subprocess.Popen(
        [sys.executable, "-m", "skyrelay.cli", "agent", "--swarm", str(tmp_path / "swarm.toml"),
         "--id", "uav1", "--detections", str(det), "--speed", "0.5", "--peer-wait", "0.2",
         "--out", str(tmp_path / "out")], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        line = ""
        while "ready" not in line and time.monotonic() < deadline:
            line = process.stderr.readline()
        assert "ready" in line
        time.sleep(0.5)
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10.0) == 0
        rest = process.stderr.read()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert "done:" in rest
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert 0 < summary["frames"] < len(world.frame_times)
    assert (tmp_path / "out" / "state" / JOURNAL_FILE).exists()


def test_a_tracks_file_from_before_coasting_still_reads(tmp_path):
    path = tmp_path / "tracks.csv"
    path.write_text("epoch,frame,t,local_id,gid,x1,y1,x2,y2,x,y,speed_mps,heading_rad,moving\n"
                    "0,2,0.1,1,uav1-1,10,20,30,40,85.5,-1.8,12.0,0.0,1\n"
                    "0,3,0.2,1,uav1-1,12,20,32,40,86.7,-1.8,12.0,0.0,", encoding="utf-8")
    back = read_tracks(path, "uav1")  # the cut last row (a killed agent) is left out
    assert back.frame.tolist() == [2] and back.coasted.tolist() == [False]


def test_frames_skipped_while_catching_up_end_coasting(world):
    # ByteTrack counts frames: after frames skipped (a hung agent catching up), a track lost
    # one frame ago was last seen seconds ago; the kinematics forgot it, and it is not coasted.
    agent = next(iter(world.outputs))
    out, poses = world.outputs[agent], world.poses[agent]
    stage = LocalStage(out.camera, FRAME_RATE_HZ)
    seen = None
    for k in range(20):
        dets = detections_of_frame(out.det, np.flatnonzero(out.det.frame == k + 1))
        seen = stage.step(float(poses.t[k]), dets, poses.pose(k))
    assert seen.observations
    empty = detections_of_frame(out.det, np.zeros(0, np.int64))
    later = stage.step(float(poses.t[19]) + 3.0, empty, poses.pose(19))
    assert later.observations == [] and later.coasted == []
    assert len(later.coasted_xyxy) == 0


def _refound_frames(camera, speed, shift_m):
    """A car driving east at ``speed`` m/s, seen for 1.5 s (no longer young), unseen for
    0.5 s, then seen ``shift_m`` ahead of its course: ground metres to boxes (nadir camera)."""
    def det(t, shift):
        x, y = speed * t - 40.0 + shift, -1.75
        (u0, v0), (u1, v1) = camera.ground_to_pixel(np.array([[x - 2.2, y + 0.9],
                                                             [x + 2.2, y - 0.9]]))
        return Detections(np.array([[min(u0, u1), min(v0, v1), max(u0, u1), max(v0, v1)]]),
                          np.array([0.9]), np.array([0]))
    frames = [(0.1 * k, det(0.1 * k, 0.0)) for k in range(15)]
    frames += [(0.1 * k, Detections.empty()) for k in range(15, 20)]
    frames += [(0.1 * k, det(0.1 * k, shift_m)) for k in range(20, 23)]
    return frames


@pytest.mark.parametrize(("speed", "shift_m", "same_track"), [
    (0.0, 1.0, True), (0.0, 2.2, False),  # a standing car may have crept on, not 2.2 m
    (15.0, 2.5, True),  # a moving one may have sped up: along its course is no jump
])
def test_a_track_re_found_off_its_course_is_a_new_track(speed, shift_m, same_track):
    spec, pose = CameraSpec(3840, 2160, 84.0), Pose(0.0, 0.0, 111.0)
    stage = LocalStage(spec, FRAME_RATE_HZ)
    ids = [[o.local_id for o in stage.step(t, d, pose).observations]
           for t, d in _refound_frames(NadirCamera(spec, pose), speed, shift_m)]
    assert ids[14] == [1] and ids[15:20] == [[]] * 5
    # ByteTrack re-finds track 1 each time (IoU > 0.2); the ground says whether its car could
    # have got there in 0.6 s (1.5 m + 0.5 m/s).
    assert ids[20] == ([1] if same_track else [2]) and ids[21] == ids[20]


@pytest.mark.parametrize(("identity", "same_track"), [
    (IdentityParams(), False),
    (IdentityParams(refound_off_course_m=2.5), True),
    (IdentityParams(refound_off_course_mps=2.0), True),  # 1.5 m + 2 m/s over the 0.6 s lost
])
def test_the_off_course_allowance_is_the_identity_policys(identity, same_track):
    # A standing car re-found 2.2 m away: another car by default, the same under a wider rule.
    spec, pose = CameraSpec(3840, 2160, 84.0), Pose(0.0, 0.0, 111.0)
    stage = LocalStage(spec, FRAME_RATE_HZ, identity=identity)
    ids = [[o.local_id for o in stage.step(t, d, pose).observations]
           for t, d in _refound_frames(NadirCamera(spec, pose), 0.0, 2.2)]
    assert ids[20] == ([1] if same_track else [2])


def test_a_track_lost_before_the_young_track_time_is_never_re_found():
    # Seen for 1.5 s, lost, then seen where it stood: re-found when young means under 1 s (the
    # default), a new track (confirmed a frame later) when it means under 2 s.
    spec, pose = CameraSpec(3840, 2160, 84.0), Pose(0.0, 0.0, 111.0)
    for identity, after in ((IdentityParams(), [[1], [1]]),
                            (IdentityParams(young_track_s=2.0), [[], [2]])):
        stage = LocalStage(spec, FRAME_RATE_HZ, identity=identity)
        ids = [[o.local_id for o in stage.step(t, d, pose).observations]
               for t, d in _refound_frames(NadirCamera(spec, pose), 0.0, 0.0)]
        assert ids[20:22] == after, identity
