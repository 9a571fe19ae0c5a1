"""Wire codec: the wire messages as msgpack maps, validated in both directions.

Nothing from the wire is trusted: ``decode`` raises ``DecodeError`` and nothing else for any
input. ``encode`` applies the same rules and raises ``EncodeError``, so an agent never sends
what its peers would drop. Every message is one msgpack map:

    key     field       rule
    v       -           schema version, int, == SCHEMA_VERSION
    k       -           kind: "offer" | "claim" | "watermark" | "tracks" | "floor"
    from    sender      id
    t       t           time the data refers to, s, finite, |t| <= TIME_LIMIT_S
  offer:
    to      receiver    id, != sender
    seq     seq         int in [0, 2**63)
    gid     gid         id
    zone    zone        id
    t0      t_first     like t, and t0 <= t
    s       s           m along the road, |s| < COORD_LIMIT_M
    yrel    y_rel       in [-Y_REL_LIMIT, Y_REL_LIMIT]
    spd     speed       m/s in [0, SPEED_MAX_MPS]
    hdg     heading     rad in [-HEADING_LIMIT_RAD, HEADING_LIMIT_RAD]
    wm      published_after  like t, or nil; may be absent (nil)
  claim:
    to      receiver    id, != sender
    gid     gid         id
    lid     local_id    int in [0, 2**63)
  watermark:
    seqs    last_seq    map id -> int in [0, 2**63), at most MAX_WATERMARK_PEERS entries
    tt      target_t    map id -> time (like t), at most MAX_WATERMARK_PEERS entries; may be
                        absent (every receiver's watermark is t)
  tracks:
    tracks  tracks      array of at most MAX_TRACKS maps, each with
                        lid (local_id), gid (id or nil), x and y (ground m, |.| < COORD_LIMIT_M),
                        spd (speed), hdg (heading), mv (moving, bool)
  floor (the last reply to a resync, never published):
    to      receiver    id, != sender
    seq     seq         int in [0, 2**63)

An id is a str of 1..MAX_ID_CHARS characters from [A-Za-z0-9_.-]. An int is accepted where a
float is expected; a bool is never a number. Unknown keys are ignored, so a newer peer may add
fields, but they count toward MAX_PAYLOAD_BYTES. Error messages use the wire keys above.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from typing import Any

import msgpack
import numpy as np

from handover.messages import (
    Claim,
    InboxItem,
    Offer,
    PeerState,
    ResyncFloor,
    TrackState,
    TrackUpdate,
    Watermark,
    WireMessage,
)
from protocol.errors import DecodeError, EncodeError

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 64 * 1024
MAX_ID_CHARS = 64
MAX_TRACKS = 2048
MAX_WATERMARK_PEERS = 256
TIME_LIMIT_S = 1e10
COORD_LIMIT_M = 1e7
Y_REL_LIMIT = 2.0
SPEED_MAX_MPS = 150.0
HEADING_LIMIT_RAD = 2.0 * math.pi
INT_LIMIT = 2**63  # seq and local_id fit a signed 64-bit integer
KINDS = ("offer", "claim", "watermark", "tracks", "floor")

_ID_RE = re.compile(rf"[A-Za-z0-9_.-]{{1,{MAX_ID_CHARS}}}")
_SHOWN_CHARS = 60  # a hostile value may be 64 KiB long; the log line needs only its start


def is_valid_id(value: object) -> bool:
    """True for a str of 1..MAX_ID_CHARS characters from [A-Za-z0-9_.-] (agents, gids, zones)."""
    return isinstance(value, str) and _ID_RE.fullmatch(value) is not None


def _show(value: object) -> str:
    text = repr(value)
    return text if len(text) <= _SHOWN_CHARS else text[:_SHOWN_CHARS] + "..."


class _Fields:
    """Typed, range-checked reads from one received map; failures name ``where.key``."""

    def __init__(self, data: object, where: str) -> None:
        if not isinstance(data, dict):
            raise DecodeError(f"{where} must be a map, got {_show(data)}")
        self.data = data
        self.where = where

    def get(self, key: str) -> object:
        if key not in self.data:
            raise DecodeError(f"{self.where}: missing field {key!r}")
        return self.data[key]

    def _bad(self, key: str, rule: str, value: object) -> DecodeError:
        return DecodeError(f"{self.where}.{key} must be {rule}, got {_show(value)}")

    def ident(self, key: str) -> str:
        value = self.get(key)
        if not is_valid_id(value):
            raise self._bad(key, f"1..{MAX_ID_CHARS} chars of [A-Za-z0-9_.-]", value)
        return value  # type: ignore[return-value]

    def optional_ident(self, key: str) -> str | None:
        return None if self.get(key) is None else self.ident(key)

    def count(self, key: str) -> int:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < INT_LIMIT:
            raise self._bad(key, "an int in [0, 2**63)", value)
        return value

    def real(self, key: str, low: float, high: float, *, open_ends: bool = False) -> float:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self._bad(key, "a number", value)
        number = float(value)
        inside = low < number < high if open_ends else low <= number <= high
        if not (math.isfinite(number) and inside):
            ends = "()" if open_ends else "[]"
            raise self._bad(key, f"finite in {ends[0]}{low:g}, {high:g}{ends[1]}", value)
        return number

    def time(self, key: str) -> float:
        return self.real(key, -TIME_LIMIT_S, TIME_LIMIT_S)

    def coord(self, key: str) -> float:
        return self.real(key, -COORD_LIMIT_M, COORD_LIMIT_M, open_ends=True)

    def speed(self, key: str) -> float:
        return self.real(key, 0.0, SPEED_MAX_MPS)

    def heading(self, key: str) -> float:
        return self.real(key, -HEADING_LIMIT_RAD, HEADING_LIMIT_RAD)

    def flag(self, key: str) -> bool:
        value = self.get(key)
        if not isinstance(value, bool):
            raise self._bad(key, "a bool", value)
        return value

    def array(self, key: str, max_len: int) -> list[object]:
        value = self.get(key)
        if not isinstance(value, list) or len(value) > max_len:
            raise self._bad(key, f"an array of at most {max_len} items", value)
        return value

    def mapping(self, key: str, max_len: int) -> dict[object, object]:
        value = self.get(key)
        if not isinstance(value, dict) or len(value) > max_len:
            raise self._bad(key, f"a map of at most {max_len} entries", value)
        return value


def _header(data: object, kind: str) -> tuple[_Fields, str, float]:
    """Checks version and kind of a message map; returns its reader, sender and time."""
    fields = _Fields(data, kind)
    version = fields.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError(f"{kind}.v: unsupported schema version {_show(version)}, "
                          f"this build speaks {SCHEMA_VERSION}")
    if fields.get("k") != kind:
        raise DecodeError(f"{kind}.k must be {kind!r}, got {_show(fields.get('k'))}")
    return fields, fields.ident("from"), fields.time("t")


def _start(kind: str, sender: object, t: object) -> dict[str, Any]:
    return {"v": SCHEMA_VERSION, "k": kind, "from": sender, "t": _plain(t)}


def _plain(value: object) -> object:
    # Engine outputs often hold numpy scalars (np.int64 ids, np.bool_ flags); msgpack and the
    # type checks want the Python built-ins they stand for.
    return value.item() if isinstance(value, np.generic) else value


def _receiver(fields: _Fields, sender: str) -> str:
    receiver = fields.ident("to")
    if receiver == sender:
        raise DecodeError(f"{fields.where}.to must differ from sender, got {_show(receiver)}")
    return receiver


def _checked(wire: dict[str, Any], from_wire_fn: Callable[[dict[str, Any]], object]) -> dict:
    """Runs the receiver's checks on an outgoing map, so we never send what peers would drop."""
    try:
        from_wire_fn(wire)
    except DecodeError as exc:
        raise EncodeError(str(exc)) from None
    return wire


def offer_to_wire(msg: Offer) -> dict[str, Any]:
    wire = _start("offer", msg.sender, msg.t)
    wire.update(to=msg.receiver, seq=_plain(msg.seq), gid=msg.gid, zone=msg.zone,
                t0=_plain(msg.t_first), s=_plain(msg.s), yrel=_plain(msg.y_rel),
                spd=_plain(msg.speed), hdg=_plain(msg.heading))
    if msg.published_after is not None:
        wire["wm"] = _plain(msg.published_after)
    return _checked(wire, offer_from_wire)


def offer_from_wire(data: dict[str, Any]) -> Offer:
    fields, sender, t = _header(data, "offer")
    t_first = fields.time("t0")
    if t_first > t:
        raise DecodeError(f"offer.t0 must be <= t={t!r}, got {t_first!r}")
    return Offer(sender=sender, receiver=_receiver(fields, sender), seq=fields.count("seq"),
                 gid=fields.ident("gid"), zone=fields.ident("zone"), t_first=t_first, t=t,
                 s=fields.coord("s"), y_rel=fields.real("yrel", -Y_REL_LIMIT, Y_REL_LIMIT),
                 speed=fields.speed("spd"), heading=fields.heading("hdg"),
                 published_after=None if data.get("wm") is None else fields.time("wm"))


def claim_to_wire(msg: Claim) -> dict[str, Any]:
    wire = _start("claim", msg.sender, msg.t)
    wire.update(to=msg.receiver, gid=msg.gid, lid=_plain(msg.local_id))
    return _checked(wire, claim_from_wire)


def claim_from_wire(data: dict[str, Any]) -> Claim:
    fields, sender, t = _header(data, "claim")
    return Claim(sender=sender, receiver=_receiver(fields, sender), gid=fields.ident("gid"),
                 t=t, local_id=fields.count("lid"))


def watermark_to_wire(msg: Watermark) -> dict[str, Any]:
    if not isinstance(msg.last_seq, Mapping):
        raise EncodeError(f"watermark.seqs must be a map, got {_show(msg.last_seq)}")
    wire = _start("watermark", msg.sender, msg.t)
    wire["seqs"] = {_plain(peer): _plain(seq) for peer, seq in msg.last_seq.items()}
    if msg.target_t is not None:
        if not isinstance(msg.target_t, Mapping):
            raise EncodeError(f"watermark.tt must be a map, got {_show(msg.target_t)}")
        wire["tt"] = {_plain(peer): _plain(t) for peer, t in msg.target_t.items()}
    return _checked(wire, watermark_from_wire)


def watermark_from_wire(data: dict[str, Any]) -> Watermark:
    fields, sender, t = _header(data, "watermark")
    seqs = _Fields(fields.mapping("seqs", MAX_WATERMARK_PEERS), "watermark.seqs")
    last_seq: dict[str, int] = {}
    for peer in seqs.data:
        if not is_valid_id(peer):
            raise DecodeError(f"watermark.seqs key must be an id, got {_show(peer)}")
        last_seq[peer] = seqs.count(peer)  # type: ignore[arg-type]
    target_t: dict[str, float] | None = None
    if data.get("tt") is not None:
        times = _Fields(fields.mapping("tt", MAX_WATERMARK_PEERS), "watermark.tt")
        target_t = {}
        for peer in times.data:
            if not is_valid_id(peer):
                raise DecodeError(f"watermark.tt key must be an id, got {_show(peer)}")
            target_t[peer] = times.time(peer)  # type: ignore[arg-type]
    return Watermark(sender=sender, t=t, last_seq=last_seq, target_t=target_t)


def floor_to_wire(msg: ResyncFloor) -> dict[str, Any]:
    wire = _start("floor", msg.sender, msg.t)
    wire.update(to=msg.receiver, seq=_plain(msg.seq))
    return _checked(wire, floor_from_wire)


def floor_from_wire(data: dict[str, Any]) -> ResyncFloor:
    fields, sender, t = _header(data, "floor")
    return ResyncFloor(sender=sender, receiver=_receiver(fields, sender), t=t,
                       seq=fields.count("seq"))


def _track_to_wire(track: object) -> dict[str, Any]:
    if not isinstance(track, TrackState):
        raise EncodeError(f"tracks.tracks items must be TrackState, got {_show(track)}")
    return {"lid": _plain(track.local_id), "gid": track.gid, "x": _plain(track.x),
            "y": _plain(track.y), "spd": _plain(track.speed), "hdg": _plain(track.heading),
            "mv": _plain(track.moving)}


def _track_from_wire(data: object, where: str) -> TrackState:
    fields = _Fields(data, where)
    return TrackState(local_id=fields.count("lid"), gid=fields.optional_ident("gid"),
                      x=fields.coord("x"), y=fields.coord("y"), speed=fields.speed("spd"),
                      heading=fields.heading("hdg"), moving=fields.flag("mv"))


def track_update_to_wire(msg: TrackUpdate) -> dict[str, Any]:
    if not isinstance(msg.tracks, tuple | list):
        raise EncodeError(f"tracks.tracks must be a tuple, got {_show(msg.tracks)}")
    wire = _start("tracks", msg.sender, msg.t)
    wire["tracks"] = [_track_to_wire(track) for track in msg.tracks]
    return _checked(wire, track_update_from_wire)


def track_update_from_wire(data: dict[str, Any]) -> TrackUpdate:
    fields, sender, t = _header(data, "tracks")
    items = fields.array("tracks", MAX_TRACKS)
    tracks = tuple(_track_from_wire(item, f"tracks.tracks[{i}]") for i, item in enumerate(items))
    return TrackUpdate(sender=sender, t=t, tracks=tracks)


_FROM_WIRE: dict[str, Callable[[dict[str, Any]], WireMessage | ResyncFloor]] = {
    "offer": offer_from_wire,
    "claim": claim_from_wire,
    "watermark": watermark_from_wire,
    "tracks": track_update_from_wire,
    "floor": floor_from_wire,
}


def to_wire(msg: InboxItem) -> dict[str, Any]:
    """The validated wire map of a message; ``EncodeError`` for anything peers would reject."""
    if isinstance(msg, Offer):
        return offer_to_wire(msg)
    if isinstance(msg, Claim):
        return claim_to_wire(msg)
    if isinstance(msg, Watermark):
        return watermark_to_wire(msg)
    if isinstance(msg, TrackUpdate):
        return track_update_to_wire(msg)
    if isinstance(msg, ResyncFloor):
        return floor_to_wire(msg)
    if isinstance(msg, PeerState):
        raise EncodeError(f"PeerState is a local event and never goes on the wire: {msg!r}")
    raise EncodeError(f"not a wire message: {_show(msg)}")


def from_wire(data: object) -> WireMessage | ResyncFloor:
    """The message a received map stands for; ``DecodeError`` for anything invalid."""
    if not isinstance(data, dict):
        raise DecodeError(f"message must be a map, got {_show(data)}")
    kind = data.get("k")
    if not isinstance(kind, str) or kind not in _FROM_WIRE:
        raise DecodeError(f"message.k must be one of {KINDS}, got {_show(kind)}")
    return _FROM_WIRE[kind](data)


def encode(msg: InboxItem) -> bytes:
    """msgpack bytes of a wire message; ``EncodeError`` if peers would reject it."""
    data = msgpack.packb(to_wire(msg), use_bin_type=True)
    if len(data) > MAX_PAYLOAD_BYTES:
        raise EncodeError(f"encoded {type(msg).__name__} is {len(data)} bytes, "
                          f"over MAX_PAYLOAD_BYTES={MAX_PAYLOAD_BYTES}")
    return data


def decode(data: bytes | bytearray | memoryview) -> WireMessage | ResyncFloor:
    """The wire message in ``data``; ``DecodeError`` (and never another exception) otherwise."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError(f"payload must be bytes, got {type(data).__name__}")
    size = memoryview(data).nbytes
    if size > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"payload is {size} bytes, over MAX_PAYLOAD_BYTES={MAX_PAYLOAD_BYTES}")
    # The array and map limits bound what a hostile payload can make us allocate.
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=True, max_buffer_size=MAX_PAYLOAD_BYTES,
                                max_array_len=MAX_TRACKS, max_map_len=MAX_WATERMARK_PEERS)
    try:
        unpacker.feed(data)
        obj = unpacker.unpack()
    except msgpack.OutOfData:
        raise DecodeError(f"truncated msgpack payload ({size} bytes)") from None
    except Exception as exc:  # the C unpacker raises many types (ValueError, StackError, ...)
        raise DecodeError(f"malformed msgpack payload: {exc}") from exc
    if unpacker.tell() != size:
        raise DecodeError(f"{size - unpacker.tell()} trailing bytes after the message")
    return from_wire(obj)
