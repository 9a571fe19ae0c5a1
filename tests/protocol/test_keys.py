"""Key expressions: the documented layout, exact parse round trips, and Zenoh's own view."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from handover.messages import Claim, Offer, PeerState, TrackUpdate, Watermark
from protocol import keys
from protocol.keys import KeyParts, Topic, key_for, parse_key

names = st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True).filter(
    lambda n: n not in {t.value for t in Topic}
)


def test_layout_is_the_documented_one() -> None:
    assert keys.offers_key("corr", "uav1", "uav2") == "skyrelay/corr/uav1/offers/uav2"
    assert keys.claims_key("corr", "uav2", "uav1") == "skyrelay/corr/uav2/claims/uav1"
    assert keys.watermark_key("corr", "uav1") == "skyrelay/corr/uav1/watermark"
    assert keys.tracks_key("corr", "uav1") == "skyrelay/corr/uav1/tracks"
    assert keys.telemetry_key("corr", "uav1") == "skyrelay/corr/uav1/telemetry"
    assert keys.buffer_key("corr", "uav1", "uav2") == "skyrelay/corr/uav1/buffer/uav2"
    assert keys.alive_key("corr", "uav1") == "skyrelay/corr/alive/uav1"
    assert keys.offers_to_key("corr", "uav2") == "skyrelay/corr/*/offers/uav2"
    assert keys.claims_to_key("corr", "uav1") == "skyrelay/corr/*/claims/uav1"
    assert keys.all_watermarks_key("corr") == "skyrelay/corr/*/watermark"
    assert keys.all_tracks_key("corr") == "skyrelay/corr/*/tracks"
    assert keys.all_telemetry_key("corr") == "skyrelay/corr/*/telemetry"
    assert keys.all_alive_key("corr") == "skyrelay/corr/alive/*"


def test_key_for_routes_each_wire_message() -> None:
    offer = Offer("uav1", "uav2", 0, "g", "z", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert key_for("s", offer) == "skyrelay/s/uav1/offers/uav2"
    assert key_for("s", Claim("uav2", "uav1", "g", 0.0, 1)) == "skyrelay/s/uav2/claims/uav1"
    assert key_for("s", Watermark("uav1", 0.0)) == "skyrelay/s/uav1/watermark"
    assert key_for("s", TrackUpdate("uav3", 0.0)) == "skyrelay/s/uav3/tracks"
    with pytest.raises(ValueError, match="no key"):
        key_for("s", PeerState("uav1", True))  # type: ignore[arg-type]


@settings(max_examples=200, deadline=None)
@given(names, names, names)
def test_every_key_parses_back_and_is_a_valid_zenoh_key(swarm: str, a: str, b: str) -> None:
    built = [
        (keys.watermark_key(swarm, a), KeyParts(swarm, a, Topic.WATERMARK, None)),
        (keys.tracks_key(swarm, a), KeyParts(swarm, a, Topic.TRACKS, None)),
        (keys.telemetry_key(swarm, a), KeyParts(swarm, a, Topic.TELEMETRY, None)),
        (keys.alive_key(swarm, a), KeyParts(swarm, a, Topic.ALIVE, None)),
    ]
    if a != b:
        built += [
            (keys.offers_key(swarm, a, b), KeyParts(swarm, a, Topic.OFFERS, b)),
            (keys.claims_key(swarm, a, b), KeyParts(swarm, a, Topic.CLAIMS, b)),
            (keys.buffer_key(swarm, a, b), KeyParts(swarm, a, Topic.BUFFER, b)),
        ]
    for key, parts in built:
        assert parse_key(key) == parts
        zenoh.KeyExpr(key)  # raises on anything Zenoh would refuse


@settings(max_examples=100, deadline=None)
@given(names, names, names)
def test_wildcards_match_exactly_their_keys(swarm: str, a: str, b: str) -> None:
    concrete = {
        "tracks": keys.tracks_key(swarm, a),
        "watermark": keys.watermark_key(swarm, a),
        "telemetry": keys.telemetry_key(swarm, a),
        "alive": keys.alive_key(swarm, a),
    }
    if a != b:
        concrete["offers"] = keys.offers_key(swarm, a, b)
        concrete["claims"] = keys.claims_key(swarm, a, b)
    wildcards = {
        "tracks": keys.all_tracks_key(swarm),
        "watermark": keys.all_watermarks_key(swarm),
        "telemetry": keys.all_telemetry_key(swarm),
        "alive": keys.all_alive_key(swarm),
        "offers": keys.offers_to_key(swarm, b),
        "claims": keys.claims_to_key(swarm, b),
    }
    for name, pattern in wildcards.items():
        for other, key in concrete.items():
            assert zenoh.KeyExpr(pattern).includes(zenoh.KeyExpr(key)) == (name == other)


@pytest.mark.parametrize(
    "key",
    [
        "", "skyrelay", "skyrelay/s", "skyrelay/s/uav1", "other/s/uav1/tracks",
        "skyrelay/s/uav1/tracks/extra", "skyrelay/s/uav1/offers", "skyrelay/s/uav1/offers/a/b",
        "skyrelay/s/*/tracks", "skyrelay/s/uav1/offers/uav1", "skyrelay//uav1/tracks",
        "skyrelay/s/uav1/bogus", "skyrelay/s/alive", "skyrelay/s/alive/a/b",
        "skyrelay/s/uav$1/tracks", "skyrelay/s/uav1/alive", "skyrelay/s/tracks/watermark",
        "skyrelay/s/alive/tracks", "skyrelay/s#/uav1/tracks", "skyrelay/s/uav1/tracks/",
        "/skyrelay/s/uav1/tracks", "skyrelay/s/" + "x" * 65 + "/tracks",
    ],
)
def test_malformed_keys_are_rejected_naming_the_key(key: str) -> None:
    with pytest.raises(ValueError, match="malformed skyrelay key") as info:
        parse_key(key)
    assert repr(key) in str(info.value)


@pytest.mark.parametrize("name", ["", "a/b", "a*", "a$", "a?", "a#", "x" * 65, "tracks", "alive"])
def test_bad_agent_names_are_refused(name: str) -> None:
    with pytest.raises(ValueError, match="agent name") as info:
        keys.tracks_key("s", name)
    assert repr(name) in str(info.value)


@pytest.mark.parametrize("name", ["", "a/b", "**", "s$", "x" * 65])
def test_bad_swarm_names_are_refused(name: str) -> None:
    with pytest.raises(ValueError, match="swarm name"):
        keys.all_tracks_key(name)


def test_pair_keys_need_two_agents() -> None:
    with pytest.raises(ValueError, match="two different agents"):
        keys.offers_key("s", "uav1", "uav1")


def test_parse_key_wants_a_str() -> None:
    with pytest.raises(TypeError):
        parse_key(b"skyrelay/s/uav1/tracks")  # type: ignore[arg-type]
