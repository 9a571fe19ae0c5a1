"""The agent's side of a relief (agent/relief_handoff.py): when the outgoing drone leaves its
station, and when the incoming one joins the swarm."""

from __future__ import annotations

import tomllib
from pathlib import Path

from agent.agent_options import AgentOptions
from agent.relief_handoff import ReliefHandoff, wait_to_join
from handover.messages import Claim, PeerState
from handover.relief import RELIEF_HANDOFF_S
from handover.swarm_file import parse_swarm

SWARM_FILE = Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml"


def relief_mapping() -> dict:
    """The corridor of deploy/, with a relief ``uav2r`` of ``uav2``."""
    with open(SWARM_FILE, "rb") as f:
        m = tomllib.load(f)
    station = next(a for a in m["agents"] if a["id"] == "uav2")
    m["agents"].append({**station, "id": "uav2r", "relieves": "uav2"})
    return m


def test_the_outgoing_drone_leaves_once_its_relief_claimed_every_vehicle_still_in_view():
    swarm = parse_swarm(relief_mapping())
    handoff = ReliefHandoff("uav2", swarm)
    assert handoff.awaited_later == {"uav2r"}
    assert not handoff.done({"uav1-1"}, 10.0)  # no relief seen yet
    handoff.peer(PeerState("uav2r", True), 9.0)
    assert not handoff.done({"uav1-1"}, 9.0 + RELIEF_HANDOFF_S)  # not heard working yet
    handoff.heard("uav3", 9.5)  # another drone's watermark says nothing of the relief
    assert not handoff.done({"uav1-1"}, 9.0 + RELIEF_HANDOFF_S)
    handoff.heard("uav2r", 10.0)  # its first watermark: it processes frames
    assert not handoff.done({"uav1-1", "uav1-2", "uav1-3"}, 10.1)
    handoff.claimed(Claim("uav2r", "uav2", "uav1-1", 12.0, 4))
    handoff.claimed(Claim("uav3", "uav2", "uav1-2", 12.0, 9))  # another drone's claim
    assert not handoff.done({"uav1-1", "uav1-2", "uav1-3", "uav1-9"}, 12.1)
    # uav1-3 drove out of view; uav1-9 came in after the relief: neither is waited for.
    handoff.claimed(Claim("uav2r", "uav2", "uav1-2", 13.0, 5))
    assert handoff.done({"uav1-1", "uav1-2", "uav1-9"}, 13.1)
    assert "2 of 3 vehicles in view handed over, 0 still in view" in handoff.report()


def test_the_outgoing_drone_leaves_after_the_bound_if_its_relief_claims_nothing():
    handoff = ReliefHandoff("uav2", parse_swarm(relief_mapping()))
    handoff.peer(PeerState("uav2r", True), 5.0)
    handoff.heard("uav2r", 10.0)  # the bound runs from when it is heard working
    assert not handoff.done({"uav1-1"}, 10.0 + RELIEF_HANDOFF_S - 0.1)
    assert handoff.done({"uav1-1"}, 10.0 + RELIEF_HANDOFF_S)
    assert "1 still in view not claimed" in handoff.report()


def test_other_drones_wait_for_no_relief_at_start_and_never_leave_for_one():
    swarm = parse_swarm(relief_mapping())
    for agent in ("uav1", "uav3", "uav2r"):
        handoff = ReliefHandoff(agent, swarm)
        handoff.peer(PeerState("uav2r", True), 10.0)
        handoff.heard("uav2r", 10.0)
        assert handoff.incoming is None and not handoff.done(set(), 99.0)
    assert ReliefHandoff("uav1", swarm).awaited_later == {"uav2r"}
    assert ReliefHandoff("uav2r", swarm).awaited_later == set()


class FakeStop:
    """A stop event whose waits pass on a fake clock; the launcher writes the start time at
    the first poll."""

    def __init__(self, start_file: Path) -> None:
        self.now, self._file = 1000.0, start_file

    def is_set(self) -> bool:
        return False

    def wait(self, seconds: float) -> bool:
        self.now += seconds
        self._file.write_text("1001.0", encoding="utf-8")
        return False


def test_a_relief_stays_off_the_network_until_its_data_time(tmp_path: Path):
    stop = FakeStop(tmp_path / "start")
    options = AgentOptions(speed=4.0, start_file=tmp_path / "start", join_at_s=20.0)
    assert wait_to_join(options, None, lambda: stop.now, stop) == 1001.0
    assert stop.now == 1001.0 + 20.0 / 4.0  # data time 20 at 4x: 5 wall s after data time 0
    plain = AgentOptions(speed=4.0, start_file=tmp_path / "start")
    assert wait_to_join(plain, None, lambda: stop.now, stop) is None  # not a relief: no wait
