"""The mutual TLS + access-control profile of deploy/: members talk, strangers get nothing."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from handover.messages import Offer, PeerState, TrackUpdate
from protocol.codec import encode
from protocol.zenoh_bus import NetworkParams, ZenohBus, ZenohBusConfig, zenoh_config

ROOT = Path(__file__).resolve().parents[2]
SWARM = "t"
WAIT_S = 5.0

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None,
                                reason="openssl is needed to make the test certificates")


def tls_ports(n: int) -> list[str]:
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    out = [f"tls/127.0.0.1:{s.getsockname()[1]}" for s in sockets]
    for s in sockets:
        s.close()
    return out


def offer(seq: int) -> Offer:
    return Offer("uav1", "uav2", seq, "uav1-3", "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0, 0.0)


def test_only_the_swarms_certificates_may_publish_offers_or_see_tracks(tmp_path):
    subprocess.run(["bash", str(ROOT / "deploy" / "make-certs.sh"), str(tmp_path), "uav1", "uav2",
                    "--monitor", "monitor", "--outsider", "intruder"], check=True,
                   capture_output=True)
    profile = {name: (tmp_path / name / "zenoh.json5").read_text()
               for name in ("uav1", "uav2", "monitor", "intruder")}
    e1, e2 = tls_ports(2)
    uav1 = ZenohBus(ZenohBusConfig(SWARM, "uav1", frozenset(), frozenset({"uav2"}), (e1,), (e2,),
                                   base_json5=profile["uav1"]))
    uav2 = ZenohBus(ZenohBusConfig(SWARM, "uav2", frozenset({"uav1"}), frozenset(), (e2,), (e1,),
                                   base_json5=profile["uav2"]))
    # The intruder's own config has no access control: it is the receiver's that must hold.
    hostile = zenoh_config([], [e2], NetworkParams(), profile["intruder"])
    hostile.insert_json5("access_control/enabled", "false")
    sessions = {"intruder": zenoh.open(hostile),
                "monitor": zenoh.open(zenoh_config([], [e2], NetworkParams(), profile["monitor"])),
                "plain": zenoh.open(zenoh_config([], [e2.replace("tls/", "tcp/")],
                                                 NetworkParams()))}
    seen = {name: [] for name in sessions}
    try:
        assert uav1.wait_for_peers({"uav2"}, WAIT_S) and uav2.wait_for_peers({"uav1"}, WAIT_S)
        for name, session in sessions.items():
            session.declare_subscriber(f"skyrelay/{SWARM}/*/tracks",
                                       lambda s, name=name: seen[name].append(str(s.key_expr)))
        time.sleep(1.0)  # links and declarations settle (the plain one never comes up)
        links = {name: len(list(session.info.peers_zid())) for name, session in sessions.items()}
        forged = sessions["intruder"].declare_publisher(
            f"skyrelay/{SWARM}/uav1/offers/uav2", congestion_control=zenoh.CongestionControl.BLOCK)
        forged.put(encode(offer(seq=7)))
        sessions["plain"].put(f"skyrelay/{SWARM}/uav1/offers/uav2", encode(offer(seq=8)))
        uav1.publish(offer(seq=1))
        uav2.publish(TrackUpdate("uav2", 2.0, ()))
        got, deadline = [], time.monotonic() + WAIT_S
        while time.monotonic() < deadline and not any(isinstance(i, Offer) for i in got):
            got += uav2.receive(0.0)
            time.sleep(0.02)
        time.sleep(0.5)
        got += uav2.receive(0.0)
    finally:
        for session in sessions.values():
            session.close()
        uav1.close()
        uav2.close()
    # Same CA: TLS lets the intruder in (gossip even brings it to uav1); plain TCP gets no link.
    assert links["intruder"] >= 1 and links["monitor"] >= 1 and links["plain"] == 0
    assert [i for i in got if not isinstance(i, PeerState)] == [offer(seq=1)]
    assert seen["monitor"] == [f"skyrelay/{SWARM}/uav2/tracks"]
    assert seen["intruder"] == [] and seen["plain"] == []
    assert uav2.stats.decode_errors == 0  # refused by access control, not by the codec
    assert json.loads(zenoh.Config.from_json5(profile["uav2"]).get_json(
        "access_control/enabled")) is True
