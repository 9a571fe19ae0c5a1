"""The codec: exact round trips, and nothing but DecodeError for anything hostile."""

from __future__ import annotations

import math
from dataclasses import replace

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handover.messages import (
    Claim,
    Correction,
    Offer,
    Rename,
    PeerState,
    ResyncFloor,
    TrackState,
    TrackUpdate,
    Watermark,
)
from protocol import codec
from protocol.codec import MAX_PAYLOAD_BYTES, decode, encode, to_wire
from protocol.errors import DecodeError, EncodeError

ids = st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True)
seqs = st.integers(0, 2**63 - 1)
times = st.floats(-1e10, 1e10, allow_nan=False)
coords = st.floats(-1e7, 1e7, allow_nan=False, exclude_min=True, exclude_max=True)
y_rels = st.floats(-2.0, 2.0)
speeds = st.floats(0.0, 150.0)
headings = st.floats(-2 * math.pi, 2 * math.pi)


@st.composite
def offers(draw: st.DrawFn) -> Offer:
    sender = draw(ids)
    receiver = draw(ids.filter(lambda r: r != sender))
    t_first, t = sorted(draw(st.lists(times, min_size=2, max_size=2)))
    return Offer(sender, receiver, draw(seqs), draw(ids), draw(ids), t_first, t, draw(coords),
                 draw(y_rels), draw(speeds), draw(headings), draw(st.none() | times),
                 draw(st.none() | headings), draw(st.none() | coords))


@st.composite
def claims(draw: st.DrawFn) -> Claim:
    sender = draw(ids)
    receiver = draw(ids.filter(lambda r: r != sender))
    return Claim(sender, receiver, draw(ids), draw(times), draw(seqs))


@st.composite
def renames(draw: st.DrawFn) -> Rename:
    sender = draw(ids)
    receiver = draw(ids.filter(lambda r: r != sender))
    return Rename(sender, receiver, draw(times), draw(ids), draw(ids))


watermarks = st.builds(Watermark, sender=ids, t=times,
                       last_seq=st.dictionaries(ids, seqs, max_size=8))
track_states = st.builds(TrackState, local_id=seqs, gid=st.none() | ids, x=coords, y=coords,
                         speed=speeds, heading=headings, moving=st.booleans())
track_updates = st.builds(TrackUpdate, sender=ids, t=times,
                          tracks=st.lists(track_states, max_size=20).map(tuple))


@st.composite
def floors(draw: st.DrawFn) -> ResyncFloor:
    sender = draw(ids)
    return ResyncFloor(sender, draw(ids.filter(lambda r: r != sender)), draw(times), draw(seqs))


messages = offers() | claims() | renames() | watermarks | track_updates | floors()

OFFER = Offer("uav1", "uav2", 7, "uav1-3", "north", 10.0, 10.5, 120.0, 0.25, 13.0, 1.5)
CLAIM = Claim("uav2", "uav1", "uav1-3", 11.0, 42)
WATERMARK = Watermark("uav1", 10.5, {"uav2": 7, "uav3": 0})
TRACKS = TrackUpdate("uav1", 10.5, (TrackState(4, "uav1-3", 1.0, -2.0, 13.0, 1.5, True),
                                    TrackState(5, None, 3.0, 4.0, 0.0, 0.0, False)))
FLOOR = ResyncFloor("uav1", "uav2", 10.5, 7)
CORRECTION = Correction("uav2", 11.0, 42, "uav1-9", "uav1-3", 10.0)
RENAME = Rename("uav2", "uav3", 41.5, "uav2-22", "uav1-18")
EXAMPLES = [OFFER, CLAIM, WATERMARK, TRACKS, FLOOR, CORRECTION, RENAME]


def packed(wire: object) -> bytes:
    return msgpack.packb(wire, use_bin_type=True)


def decodes_or_rejects(data: bytes) -> None:
    """The only two outcomes allowed for any input."""
    try:
        msg = decode(data)
    except DecodeError:
        return
    assert encode(msg)  # whatever decodes is a valid message that we could send again


@settings(max_examples=200, deadline=None)
@given(messages)
def test_round_trip_is_exact(msg: object) -> None:
    assert decode(encode(msg)) == msg


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_only_raise_decode_error(data: bytes) -> None:
    decodes_or_rejects(data)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(EXAMPLES), st.data())
def test_flipped_and_truncated_payloads_only_raise_decode_error(msg: object, data) -> None:
    raw = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    decodes_or_rejects(bytes(raw))
    decodes_or_rejects(bytes(raw[: data.draw(st.integers(0, len(raw) - 1))]))


hostile_values = st.sampled_from([
    None, True, False, math.nan, math.inf, -math.inf, 1e300, -1e300, -1, 2**64 - 1, -(2**63),
    "", "x" * 65, "bad/id", "uav 1", "ünï", b"uav1", [], [1], {}, {"a": 1}, 0.5, 3, "uav1",
])


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(EXAMPLES), st.data(), hostile_values)
def test_replaced_fields_only_raise_decode_error(msg: object, data, value: object) -> None:
    wire = to_wire(msg)
    key = data.draw(st.sampled_from(sorted(wire)))
    wire[key] = value
    decodes_or_rejects(packed(wire))
    if msg is TRACKS:  # and inside a nested track map
        wire = to_wire(msg)
        inner = wire["tracks"][0]
        inner[data.draw(st.sampled_from(sorted(inner)))] = value
        decodes_or_rejects(packed(wire))


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_every_missing_field_is_named(msg: object) -> None:
    for key in to_wire(msg):
        wire = to_wire(msg)
        del wire[key]
        with pytest.raises(DecodeError, match=repr(key) if key != "k" else "message.k"):
            decode(packed(wire))


@pytest.mark.parametrize(
    ("msg", "key", "value", "shown"),
    [
        (OFFER, "yrel", 2.5e4, "25000.0"), (OFFER, "yrel", math.nan, "nan"),
        (OFFER, "spd", -0.1, "-0.1"), (OFFER, "spd", 151, "151"), (OFFER, "hdg", 7.0, "7.0"),
        (OFFER, "seq", -1, "-1"), (OFFER, "seq", True, "True"), (OFFER, "s", 1e7, "10000000.0"),
        (OFFER, "t", math.inf, "inf"), (OFFER, "t", 2e10, "20000000000.0"),
        (OFFER, "gid", "a/b", "'a/b'"), (OFFER, "zone", "", "''"), (OFFER, "to", "uav1", "uav1"),
        (OFFER, "t0", 11.0, "11.0"), (OFFER, "from", 3, "3"), (CLAIM, "lid", False, "False"),
        (CLAIM, "lid", 1.0, "1.0"), (CLAIM, "gid", "x" * 65, "xxxxxxxx"),
        (WATERMARK, "seqs", {"uav2": True}, "True"), (WATERMARK, "seqs", {"bad id": 1}, "bad id"),
        (WATERMARK, "seqs", [["uav2", 1]], "[['uav2', 1]]"), (TRACKS, "tracks", {"0": {}}, "'0'"),
        (FLOOR, "seq", -1, "-1"), (FLOOR, "seq", 2**63, str(2**63)), (FLOOR, "to", "uav1", "uav1"),
        (FLOOR, "t", math.nan, "nan"), (CORRECTION, "te", 11.5, "11.5"),
        (CORRECTION, "prov", "", "''"), (CORRECTION, "lid", -1, "-1"),
        (RENAME, "to", "uav2", "uav2"), (RENAME, "old", "", "''"),
    ],
)
def test_bad_field_is_rejected_with_its_name_and_value(msg, key, value, shown) -> None:
    wire = to_wire(msg)
    wire[key] = value
    with pytest.raises(DecodeError, match=key) as info:
        decode(packed(wire))
    assert shown in str(info.value)


def test_a_tracks_provisional_flag_is_optional_and_checked() -> None:
    shown = replace(TRACKS, tracks=(replace(TRACKS.tracks[0], provisional=True),))
    assert decode(encode(shown)) == shown
    assert all("prov" not in track for track in to_wire(TRACKS)["tracks"])
    wire = to_wire(shown)
    wire["tracks"][0]["prov"] = "yes"
    with pytest.raises(DecodeError, match="prov"):
        decode(packed(wire))


def test_an_offers_published_after_is_optional_and_checked() -> None:
    late = replace(OFFER, published_after=12.0)  # may lie after t: a sample sent late
    assert decode(encode(late)) == late
    assert "wm" not in to_wire(OFFER)
    wire = to_wire(late)
    wire["wm"] = None
    assert decode(packed(wire)) == OFFER
    for bad, shown in ((math.inf, "inf"), ("12", "'12'"), (True, "True")):
        wire["wm"] = bad
        with pytest.raises(DecodeError, match=f"offer.wm must be .*got {shown}"):
            decode(packed(wire))


def test_an_offers_own_frame_is_optional_and_checked() -> None:
    corrected = replace(OFFER, own_yaw=-0.02, own_lateral=0.75)  # the sender's own correction
    assert decode(encode(corrected)) == corrected
    assert "oyaw" not in to_wire(OFFER) and "olat" not in to_wire(OFFER)
    for key, bad, shown in (("oyaw", 7.0, "7.0"), ("olat", math.nan, "nan"),
                            ("olat", "0.75", "'0.75'")):
        wire = to_wire(corrected)
        wire[key] = bad
        with pytest.raises(DecodeError, match=f"offer.{key} must be .*got {shown}"):
            decode(packed(wire))


def test_a_watermarks_per_receiver_times_are_optional_and_checked() -> None:
    per = replace(WATERMARK, target_t={"uav2": 1.5, "uav3": 4.0})
    assert decode(encode(per)) == per and per.t_for("uav3") == 4.0
    assert per.t_for("uav9") == per.t and WATERMARK.t_for("uav2") == WATERMARK.t
    for bad, shown in (({"bad id": 1.0}, "bad id"), ({"uav2": math.inf}, "inf"),
                       ([["uav2", 1.0]], r"\[\['uav2', 1.0\]\]")):
        wire = to_wire(per)
        wire["tt"] = bad
        with pytest.raises(DecodeError, match=f"watermark.tt.*{shown}"):
            decode(packed(wire))


def test_bool_is_not_an_int_but_an_int_is_a_float() -> None:
    wire = to_wire(OFFER)
    wire["spd"], wire["s"] = 12, -3
    msg = decode(packed(wire))
    assert (msg.speed, msg.s) == (12.0, -3.0)
    assert isinstance(msg.speed, float)
    for key in ("spd", "seq", "t"):
        wire = to_wire(OFFER)
        wire[key] = True
        with pytest.raises(DecodeError, match=key):
            decode(packed(wire))


def test_nested_track_fields_are_checked() -> None:
    wire = to_wire(TRACKS)
    wire["tracks"][1]["mv"] = 1
    with pytest.raises(DecodeError, match=r"tracks\.tracks\[1\]\.mv"):
        decode(packed(wire))
    wire["tracks"][1] = [1, 2]
    with pytest.raises(DecodeError, match=r"tracks\[1\] must be a map"):
        decode(packed(wire))


@pytest.mark.parametrize("version", [0, 2, True, 1.0, "1", None])
def test_unknown_schema_version_is_rejected(version: object) -> None:
    wire = to_wire(OFFER)
    wire["v"] = version
    with pytest.raises(DecodeError, match="schema version"):
        decode(packed(wire))


@pytest.mark.parametrize("kind", ["offers", "peer", "", 1, None])
def test_unknown_kind_is_rejected(kind: object) -> None:
    wire = to_wire(CLAIM)
    wire["k"] = kind
    with pytest.raises(DecodeError, match="message.k"):
        decode(packed(wire))


@pytest.mark.parametrize("payload", [[1, 2], 1, "offer", None, {1: 2}, {b"k": "offer"}])
def test_non_map_or_bad_map_payload_is_rejected(payload: object) -> None:
    with pytest.raises(DecodeError):
        decode(packed(payload))


def test_oversize_payload_is_rejected_before_unpacking() -> None:
    wire = to_wire(OFFER)
    wire["pad"] = "x" * MAX_PAYLOAD_BYTES
    with pytest.raises(DecodeError, match="MAX_PAYLOAD_BYTES"):
        decode(packed(wire))
    with pytest.raises(DecodeError, match="MAX_PAYLOAD_BYTES"):
        decode(b"\xff" * (MAX_PAYLOAD_BYTES + 1))  # garbage, but the size check comes first


def test_unknown_keys_are_ignored_but_count_toward_size() -> None:
    wire = to_wire(OFFER)
    wire["future_field"] = {"nested": [1, 2, 3]}
    wire["pad"] = "x" * (MAX_PAYLOAD_BYTES - len(packed(wire)) - 10)
    data = packed(wire)
    assert len(data) <= MAX_PAYLOAD_BYTES
    assert decode(data) == OFFER
    wire["pad"] += "x" * 20
    with pytest.raises(DecodeError, match="MAX_PAYLOAD_BYTES"):
        decode(packed(wire))


@pytest.mark.parametrize(
    "data",
    [
        b"", b"\xc1", b"\xdd\x7f\xff\xff\xff",  # an array header claiming 2**31 items
        b"\xdf\x7f\xff\xff\xff", b"\x91" * 60000,  # a huge map header; very deep nesting
        b"\xa2\xff\xfe",  # invalid utf-8
        b"\xd6\xff\x00\x00",  # truncated timestamp ext
        packed({"k": "tracks", "v": 1, "from": "a", "t": 0.0, "tracks": [0] * 3000}),
        packed({"k": "watermark", "v": 1, "from": "a", "t": 0.0,
                "seqs": {f"p{i}": 0 for i in range(300)}}),
        encode(OFFER) + b"\x00",  # trailing bytes
    ],
)
def test_hostile_msgpack_is_rejected_cheaply(data: bytes) -> None:
    with pytest.raises(DecodeError):
        decode(data)


@pytest.mark.parametrize("data", ["offer", 12, None, [1]])
def test_non_bytes_payload_is_rejected(data: object) -> None:
    with pytest.raises(DecodeError, match="payload must be bytes"):
        decode(data)  # type: ignore[arg-type]


def test_decode_takes_bytearray_and_memoryview() -> None:
    data = encode(WATERMARK)
    assert decode(bytearray(data)) == decode(memoryview(data)) == WATERMARK


@pytest.mark.parametrize(
    ("msg", "field"),
    [
        (Offer("uav1", "uav2", 0, "g", "z", 0.0, 1.0, 0.0, math.nan, 1.0, 0.0), "yrel"),
        (Offer("uav1", "uav2", 0, "g", "z", 0.0, 1.0, 0.0, 0.0, 200.0, 0.0), "spd"),
        (Offer("uav1", "uav1", 0, "g", "z", 0.0, 1.0, 0.0, 0.0, 1.0, 0.0), "to"),
        (Claim("uav2", "uav1", "g", 1.0, -5), "lid"),
        (Claim("uav2", "uav1", None, 1.0, 5), "gid"),  # type: ignore[arg-type]
        (Watermark("uav1", 1.0, {"uav2": 2**63}), "uav2"),
        (Watermark("uav1", 1.0, [("uav2", 1)]), "seqs"),  # type: ignore[arg-type]
        (TrackUpdate("uav1", 1.0, (TrackState(1, None, math.inf, 0.0, 1.0, 0.0, True),)), "x"),
        (TrackUpdate("uav1", 1.0, ("not a track",)), "TrackState"),  # type: ignore[arg-type]
        (TrackUpdate("uav1", 1.0, None), "tracks"),  # type: ignore[arg-type]
        (ResyncFloor("uav1", "uav2", 1.0, 1.5), "seq"),  # type: ignore[arg-type]
        (ResyncFloor("uav1", "bad id", 1.0, 1), "to"),
    ],
)
def test_encode_refuses_what_peers_would_drop(msg: object, field: str) -> None:
    with pytest.raises(EncodeError, match=field):
        encode(msg)


def test_encode_refuses_local_and_foreign_objects() -> None:
    with pytest.raises(EncodeError, match="PeerState"):
        encode(PeerState("uav1", True))
    with pytest.raises(EncodeError, match="not a wire message"):
        encode({"k": "offer"})  # type: ignore[arg-type]


def test_encode_refuses_oversize_messages() -> None:
    track = TrackState(2**62, "uav1-" + "9" * 50, 1.5, 2.5, 3.5, 0.5, True)
    msg = TrackUpdate("uav1", 0.0, (track,) * 1000)
    with pytest.raises(EncodeError, match="MAX_PAYLOAD_BYTES"):
        encode(msg)
    assert decode(encode(TrackUpdate("uav1", 0.0, (track,) * 100))) == TrackUpdate(
        "uav1", 0.0, (track,) * 100)


def test_encode_takes_numpy_scalars() -> None:
    track = TrackState(np.int64(3), None, np.float64(1.0), np.float32(2.0), np.float64(4.0),
                       np.float64(0.5), np.bool_(True))
    msg = decode(encode(TrackUpdate("uav1", np.float64(2.0), (track,))))
    assert msg.tracks[0] == TrackState(3, None, 1.0, 2.0, 4.0, 0.5, True)
    assert type(msg.tracks[0].local_id) is int
    assert type(msg.tracks[0].moving) is bool


def test_limits_match_the_brief() -> None:
    assert codec.SCHEMA_VERSION == 1
    assert MAX_PAYLOAD_BYTES == 65536
    assert codec.MAX_TRACKS == 2048
    assert codec.MAX_WATERMARK_PEERS == 256
