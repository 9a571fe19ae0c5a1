"""The mutual TLS + access-control profile of deploy/: members talk, strangers get nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import zenoh

from net_ports import ports
from handover.messages import Claim, Offer, PeerState, TrackUpdate
from protocol.codec import encode
from protocol.zenoh_bus import NetworkParams, ZenohBus, ZenohBusConfig, zenoh_config

ROOT = Path(__file__).resolve().parents[2]
SWARM = "t"
WAIT_S = 5.0

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None,
                                reason="openssl is needed to make the test certificates")


def offer(seq: int) -> Offer:
    return Offer("uav1", "uav2", seq, "uav1-3", "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0, 0.0)


def test_only_the_swarms_certificates_may_publish_offers_or_see_tracks(tmp_path):
    subprocess.run(["bash", str(ROOT / "deploy" / "make-certs.sh"), str(tmp_path), "uav1", "uav2",
                    "--monitor", "monitor", "--outsider", "intruder"], check=True,
                   capture_output=True)
    profile = {name: (tmp_path / name / "zenoh.json5").read_text()
               for name in ("uav1", "uav2", "monitor", "intruder")}
    e1, e2 = ports(2, "tls")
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


PROBE = textwrap.dedent("""
    import json, sys, time, zenoh
    from handover.messages import Claim, Offer
    from protocol.codec import encode
    from protocol.zenoh_bus import NetworkParams, zenoh_config
    connect, swarm, profile, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    config = zenoh_config([], [connect], NetworkParams(), open(profile).read() if profile else None)
    try:
        config.insert_json5("access_control/enabled", "false")  # the receiver's ACL must hold
    except zenoh.ZError:
        pass
    session = zenoh.open(config)
    seen = []
    session.declare_subscriber(f"skyrelay/{swarm}/*/tracks", lambda s: seen.append(1))
    print("up", flush=True)
    time.sleep(1.0)  # links and declarations settle (or never come up)
    offer = Offer("uav1", "uav2", 9, "uav1-66", "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0, 0.0)
    claim = Claim("uav1", "uav2", "uav2-5", 2.0, 3)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        session.put(f"skyrelay/{swarm}/uav1/offers/uav2", encode(offer))
        session.put(f"skyrelay/{swarm}/uav1/claims/uav2", encode(claim))
        time.sleep(0.1)
    print(json.dumps({"links": len(list(session.info.peers_zid())), "tracks_seen": len(seen)}),
          flush=True)
    session.close()
""")


def plain_profile(tmp_path: Path, name: str, **tls: object) -> Path:
    """A TLS profile without access control: ``tls`` fields only (e.g. no certificate)."""
    path = tmp_path / f"{name}.json5"
    path.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
    return path


def test_strangers_in_their_own_processes_neither_publish_nor_see_tracks(tmp_path):
    swarm_dir, other_dir = tmp_path / "swarm", tmp_path / "other"
    make = ["bash", str(ROOT / "deploy" / "make-certs.sh")]
    subprocess.run([*make, str(swarm_dir), "uav1", "uav2", "--outsider", "intruder"],
                   check=True, capture_output=True)
    subprocess.run([*make, str(other_dir), "uav1"], check=True, capture_output=True)  # its CA
    profile = {name: (swarm_dir / name / "zenoh.json5").read_text() for name in ("uav1", "uav2")}
    e1, e2 = ports(2, "tls")
    plain = e2.replace("tls/", "tcp/")
    uav2 = ZenohBus(ZenohBusConfig(SWARM, "uav2", frozenset({"uav1"}), frozenset(), (e2,), (e1,),
                                   base_json5=profile["uav2"]))
    probes = {
        # this CA, a name the profile does not list
        "intruder": (e2, swarm_dir / "intruder" / "zenoh.json5"),
        # another CA's certificate, named like a member
        "other CA": (e2, other_dir / "uav1" / "zenoh.json5"),
        # TLS that trusts the swarm's CA but shows no certificate
        "no certificate": (e2, plain_profile(tmp_path, "anonymous",
                                             root_ca_certificate=str(swarm_dir / "ca.pem"))),
        "plain TCP": (plain, None),
    }
    children = {name: subprocess.Popen(
        [sys.executable, "-c", PROBE, endpoint, SWARM, str(path or ""), "1.5"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        for name, (endpoint, path) in probes.items()}
    member = subprocess.Popen([sys.executable, "-c", MEMBER, e1, e2, SWARM, profile["uav1"]],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert all(c.stdout.readline().strip() == "up" for c in children.values())
        assert uav2.wait_for_peers({"uav1"}, 10.0)
        got, deadline = [], time.monotonic() + 4.0
        while time.monotonic() < deadline:
            got += uav2.receive(0.0)
            uav2.publish(TrackUpdate("uav2", 2.0, ()))  # what strangers must not see
            if any(isinstance(i, Offer) for i in got):
                uav2.publish(Claim("uav2", "uav1", "uav1-3", 2.0, 7))
            time.sleep(0.1)
        reports = {name: json.loads(c.stdout.readline()) for name, c in children.items()}
        member_saw = json.loads(member.stdout.readline())
        got += uav2.receive(0.0)
    finally:
        for child in (*children.values(), member):
            if child.poll() is None:
                child.kill()
            child.wait(timeout=10)
        uav2.close()
    # The member's offer arrived and uav2's claim came back; nothing of the strangers did.
    assert [i for i in got if not isinstance(i, PeerState)] == [
        Offer("uav1", "uav2", 1, "uav1-3", "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0, 0.0)]
    assert member_saw["claims"] >= 1 and member_saw["tracks"] >= 1
    for name, report in reports.items():
        assert report["tracks_seen"] == 0, name
    assert reports["other CA"]["links"] == reports["plain TCP"]["links"] == 0
    assert reports["no certificate"]["links"] == 0  # mutual TLS: no client certificate, no link
    assert uav2.stats.decode_errors == 0  # refused by TLS and access control, not the codec


MEMBER = textwrap.dedent("""
    import json, sys, time
    from handover.messages import Claim, Offer, TrackUpdate
    from protocol.zenoh_bus import ZenohBus, ZenohBusConfig
    e1, e2, swarm, profile = sys.argv[1:5]
    bus = ZenohBus(ZenohBusConfig(swarm, "uav1", frozenset({"uav2"}), frozenset({"uav2"}),
                                  (e1,), (e2,), base_json5=profile))
    bus.wait_for_peers({"uav2"}, 10.0)
    time.sleep(0.3)  # uav2's subscribers reach us with its token; a margin for the ACL's view
    bus.publish(Offer("uav1", "uav2", 1, "uav1-3", "eastbound", 1.0, 1.5, 170.0, -0.3, 12.0,
                      0.0))
    claims = tracks = 0
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        for item in bus.receive(0.0):
            claims += isinstance(item, Claim)
            tracks += isinstance(item, TrackUpdate)
        time.sleep(0.05)
    print(json.dumps({"claims": claims, "tracks": tracks}), flush=True)
    bus.close()
""")
