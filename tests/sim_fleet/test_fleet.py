"""Real agent processes over real Zenoh on loopback, against the in-process reference run.

Each run is bounded: the launcher stops any agent still running past the expected end plus a
margin, and every process is stopped in ``Fleet.close()`` (a ``with`` block) whatever happens.
"""

from __future__ import annotations

import io
import json
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import msgpack
import pytest
import zenoh

from sim_fleet.drones.pose_error import PoseErrorParams
from sim_fleet.fleet.fleet_cmd import run_fleet
from agent.monitor import Monitor, watch
from handover.messages import Offer
from protocol.codec import encode
from protocol.zenoh_bus import NetworkParams, SwarmListener, zenoh_config
from sim_fleet.evaluation.harness import LocalStage, MethodResult, local_stage, run_method
from sim_fleet.fleet.fleet_results import fleet_tracks, gather, parity
from sim_fleet.fleet.launcher import EPOCH_TRACK_STRIDE, Fleet, FleetConfig
from sim_fleet.evaluation.truth_matching import match_tracks_to_truth
from sim_fleet.world import FRAME_RATE_HZ, World, WorldConfig, build_world
from shared_data import shared_data

EXACT = PoseErrorParams.none()

SPEED = 5.0  # 30 s of traffic in 6 s of wall time, far inside the watermark's wait bound
KILL_SPEED = 3.0  # slower: a restarted process takes 1-3 s of wall time to be back


@dataclass
class Reference:
    world: World
    stage: LocalStage
    result: MethodResult


@pytest.fixture(scope="module")
def reference() -> Reference:
    # The default pose errors: every estimate of the alignment is a function of data time,
    # so the agents give the in-process run's IDs with them too (docs/poses.md).
    world = build_world(WorldConfig(scenario="overtaking", duration_s=30.0))
    stage = local_stage(world)
    return Reference(world, stage, run_method(world, stage, "skyrelay"))


@pytest.fixture(scope="module")
def exact_reference() -> Reference:
    # Exact poses: a restarted agent goes on from its journaled pose correction and
    # alignments, but with pose errors a vehicle entering late in the run (uav3 -> uav2, 1.4 s
    # before its end) lost its ID in one run of four under load (docs/poses.md).
    world = build_world(WorldConfig(scenario="overtaking", duration_s=30.0, pose_error=EXACT))
    stage = local_stage(world)
    return Reference(world, stage, run_method(world, stage, "skyrelay"))


def bad_payloads(swarm: str) -> list[tuple[str, bytes]]:
    """What a faulty or hostile peer might put on uav2's keys."""
    offers = f"skyrelay/{swarm}/uav1/offers/uav2"
    forged = Offer("uav3", "uav2", 1, "uav3-999", "eastbound", 1.0, 1.0, 170.0, 0.0, 10.0, 0.0)
    return [
        (offers, b"\xc1garbage"),
        (offers, msgpack.packb({"v": 1, "k": "offer", "from": "uav1", "t": 1.0})),
        (offers, msgpack.packb({"v": 99, "k": "offer"})),
        (offers, encode(forged)),  # a valid offer under another agent's key
        (f"skyrelay/{swarm}/uav1/watermark", msgpack.packb([1, 2, 3])),
        (f"skyrelay/{swarm}/uav3/claims/uav2", b""),
        (f"skyrelay/{swarm}/uav3/claims/uav2", msgpack.packb({"v": 1, "k": "claim", "from": "uav3",
                                                              "t": float("nan")})),
    ]


def inject(fleet: Fleet, payloads: list[tuple[str, bytes]], stop: threading.Event) -> None:
    """From a raw Zenoh peer of uav2, once uav2 subscribes, put every payload once."""
    session = zenoh.open(zenoh_config([], [fleet.endpoints["uav2"]], NetworkParams()))
    try:
        block = zenoh.CongestionControl.BLOCK
        publishers = [(session.declare_publisher(key, congestion_control=block), data)
                      for key, data in payloads]
        while not all(p.matching_status.matching for p, _ in publishers):
            if stop.wait(0.05):
                return
        stop.wait(max(0.0, fleet.start_at + 1.0 - time.time()))  # mid-run
        for publisher, data in publishers:
            publisher.put(data)
    finally:
        session.close()


def test_three_agents_equal_the_in_process_run_and_shrug_off_bad_messages(reference, tmp_path):
    # Signed telemetry end to end: the simulated drones sign, the agents check.
    world = reference.world
    payloads = bad_payloads(world.swarm.name)
    monitor, out, stop = Monitor(), io.StringIO(), threading.Event()
    key = tmp_path / "swarm.key"
    key.write_text(bytes(range(32)).hex() + "\n")
    with Fleet(world, FleetConfig(tmp_path, speed=SPEED, mavlink_key=key)) as fleet:
        fleet.start()
        listener = SwarmListener(world.swarm.name, list(fleet.endpoints.values()))
        threads = [threading.Thread(target=watch, args=(listener, monitor, stop), daemon=True,
                                    kwargs={"out": out}),
                   threading.Thread(target=inject, args=(fleet, payloads, stop), daemon=True)]
        for thread in threads:
            thread.start()
        try:
            codes = fleet.wait()
        finally:
            stop.set()
            for thread in threads:
                thread.join(timeout=10)
            listener.close()
    assert codes == {"uav1": 0, "uav2": 0, "uav3": 0}
    output = gather(fleet)
    assert parity(reference.result.gids, output.gids()) == 1.0
    summary = {a: s[-1] for a, s in output.summaries.items()}
    assert summary["uav2"]["bus"]["decode_errors"] == len(payloads)
    assert summary["uav2"]["frames"] == len(world.frame_times)  # it went on to the end
    assert all(s["frames_without_pose"] == 0 for s in summary.values())  # live MAVLink poses
    assert all(s["telemetry"]["signed"] and s["telemetry"]["unsigned_packets"] == 0
               and s["telemetry"]["bad_signatures"] == 0 and s["frames_stale_pose"] == 0
               for s in summary.values())
    assert monitor.stale == {"uav1": False, "uav2": False, "uav3": False}  # health heard
    handovers = sum(a.upstream is not None for items in output.epoch_assignments().values()
                    for a in items)
    assert handovers >= 40
    assert sum(monitor.handovers.values()) == handovers
    assert out.getvalue().count("handover ") == handovers


def presence(world: World, agent: str) -> dict[int, tuple[float, float]]:
    """Per vehicle, the first and last time the drone's ground truth has it in view."""
    out = world.outputs[agent]
    spans: dict[int, tuple[float, float]] = {}
    for frame, gt_id in zip(out.gt.frame.tolist(), out.gt.id.tolist()):
        t = float(world.frame_times[frame - 1])
        vehicle = out.gt_to_vehicle[int(gt_id)]
        first, last = spans.get(vehicle, (t, t))
        spans[vehicle] = (min(first, t), max(last, t))
    return spans


def offered_before(journal: Path, receiver: str, t: float) -> set[str]:
    """The gids an agent's journal shows offered to ``receiver`` with a first sighting < t."""
    gids = set()
    for line in journal.read_text(encoding="utf-8").splitlines():
        offer = json.loads(line).get("offer")
        if offer and offer["to"] == receiver and offer["t0"] < t:
            gids.add(offer["gid"])
    return gids


def test_in_frames_mode_the_agents_detect_their_videos_as_the_in_process_run(tmp_path):
    # Rendered MP4 per drone -> each agent's own ONNX detector -> ByteTrack -> handover over
    # Zenoh, against the same videos detected in process. Half real time leaves the agents'
    # detectors (one thread each) room on two cores.
    # The default pose errors: the in-process run scales each frame by the GSD of the
    # altitude the telemetry reports, as the agents do (from the true one, parity was 0.5).
    # On the roads only (view=roads): each agent places them by its telemetry, the
    # in-process run by the same believed poses.
    world_config = WorldConfig(scenario="overtaking", duration_s=10.0, seed=3)
    report = run_fleet(world_config, FleetConfig(tmp_path, speed=0.5, mode="frames",
                                                 detector="bundled;view=roads"))
    assert report["settings"]["mode"] == "frames"
    assert report["settings"]["detector"] == "bundled;view=roads"
    frames = round(world_config.duration_s * FRAME_RATE_HZ)
    for agent, summary in report["fleet"]["agents"].items():
        assert summary["frames"] == frames, agent
        assert (tmp_path / "drones" / agent / "video.mp4").stat().st_size > 10_000
    assert report["skyrelay"]["handovers"] >= 5
    assert report["parity"] == 1.0


def test_kill_9_of_the_middle_agent_loses_no_pending_offer(exact_reference, tmp_path):
    reference = exact_reference
    world = reference.world
    kill_t, restart_t = 8.0, 9.0  # data time
    speed = KILL_SPEED
    with Fleet(world, FleetConfig(tmp_path, speed=speed)) as fleet:
        start_at = fleet.start()
        time.sleep(max(0.0, start_at + kill_t / speed - time.time()))
        fleet.kill("uav2", signal.SIGKILL)
        time.sleep(max(0.0, start_at + restart_t / speed - time.time()))
        fleet.start_agent("uav2")
        codes = fleet.wait()
    assert codes == {"uav1": 0, "uav2": 0, "uav3": 0}
    output = gather(fleet)
    (restarted,) = output.summaries["uav2"]  # the killed run wrote none
    assert restarted["epoch"] == 1
    assert restarted["restored_offers"] > 0  # its own pending offers, from its journal
    assert restarted["resynced_offers"] > 0  # its upstreams' pending offers, by query
    tracks = fleet_tracks(fleet)
    resumed = float(tracks["uav2"].t[tracks["uav2"].track_id >= EPOCH_TRACK_STRIDE].min())
    # Handovers into the restarted uav2 of vehicles offered before it came back: resync.
    resynced = set()
    for upstream in ("uav1", "uav3"):
        early = offered_before(fleet.runs[upstream].out_dir / "state" / "outgoing.jsonl",
                               "uav2", resumed)
        resynced |= {a.gid for a in output.assignments["uav2"][1]
                     if a.upstream == upstream and a.gid in early}
    truth = {a: match_tracks_to_truth(tracks[a], world.outputs[a].gt,
                                      world.outputs[a].gt_to_vehicle, world.frame_times)
             for a in tracks}
    gids, ref_truth, ref_gids = output.all_gids(), reference.stage.truth, reference.result.gids
    lost = []
    for edge in world.swarm.edges:
        up_truth, down_truth = truth[edge.source], truth[edge.target]
        for vehicle, seen in down_truth.vehicle_first_seen.items():
            up, down = up_truth.tracks_of(vehicle), down_truth.tracks_of(vehicle)
            ref_up = ref_truth[edge.source].tracks_of(vehicle)
            ref_down = ref_truth[edge.target].tracks_of(vehicle)
            if not (up and down and ref_up and ref_down) or seen <= up_truth.vehicle_first_seen[
                    vehicle]:
                continue
            handed_in_reference = (ref_gids[edge.source].get(ref_up[-1])
                                   == ref_gids[edge.target].get(ref_down[0]))
            if handed_in_reference and (gids[edge.source].get(up[-1])
                                        != gids[edge.target].get(down[0])):
                lost.append((edge.name, vehicle))
    in_view = presence(world, "uav2")
    outage = {v for v, (first, last) in in_view.items() if first <= resumed and last >= kill_t}
    print(f"\nuav2 down over data time [{kill_t}, {resumed:.1f}] s: {len(outage)} vehicles in "
          f"its view; {len(resynced)} handed over from resynced offers; transits lost (vehicle: "
          f"time in uav2's view): {[(e, v, in_view.get(v)) for e, v in lost]}")
    assert resynced  # a vehicle offered while uav2 was down kept its ID
    assert {v for _, v in lost} <= outage  # only vehicles in transit during the outage


@pytest.mark.slow
def test_four_agents_in_a_grid_over_a_real_intersection(tmp_path):
    # A swarm file of [[roads]] and [[junctions]] (motion frames), four agent processes with
    # a neighbour each way on every overlap: they run, hand over, and give nearly the IDs of
    # the in-process run (not all: on a grid a decision may race a neighbour's offer).
    uavdt = shared_data() / "uavdt_trajectories" / "uavdt_M0201.csv"
    if not uavdt.is_file():
        pytest.skip(f"shared data not found at {uavdt}")
    world_config = WorldConfig(trajectories=uavdt, duration_s=15.0, pose_error=EXACT)
    report = run_fleet(world_config, FleetConfig(tmp_path, speed=0.5))
    assert report["settings"]["roads"] == "motion frames" and report["settings"]["drones"] == 4
    assert "[[roads]]" in (tmp_path / "swarm.toml").read_text()
    assert report["skyrelay"]["handovers"] >= 10
    assert report["skyrelay"]["hosr"] >= 0.8  # measured 100 % (docs/roads.md)
    assert report["parity"] >= 0.9  # measured 98.1 %
