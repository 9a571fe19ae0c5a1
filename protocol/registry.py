"""The message registry: one row per wire message kind, read by the whole protocol package.

A row (``MessageKind``) says everything the wire needs to know about one dataclass of
``handover.messages``: its tag, its fields on the wire (``protocol.codec``), its key and whether
it is sent to its receiver alone or to every neighbour (``protocol.keys``, the inbox's key
check, both buses' routing and subscriptions), how its publisher behaves under congestion
(``protocol.zenoh_bus``), and which of its fields are data times that a clock offset moves
(``protocol.clock_offset``). Adding a message to the wire is its dataclass and its row (and its
name in the ``WireMessage`` and ``InboxItem`` unions, which tests/protocol/test_registry.py
checks); what the engine does with it is the engine's.

Every message has ``sender`` (wire key ``from``, an id) and ``t`` (``t``, the time its data
refers to); the rows list the fields after those two. The kinds on the wire:

    key     field       rule
  offer:
    to      receiver    id, != sender
    seq     seq         int in [0, 2**63)
    gid     gid         id
    zone    zone        id
    t0      t_first     time, and t0 <= t
    s       s           m along the road, |s| < COORD_LIMIT_M
    yrel    y_rel       in [-Y_REL_LIMIT, Y_REL_LIMIT]
    spd     speed       m/s in [0, SPEED_MAX_MPS]
    hdg     heading     rad in [-HEADING_LIMIT_RAD, HEADING_LIMIT_RAD]
    wm      published_after  time, or nil; may be absent (nil)
    oyaw    own_yaw     rad in [-HEADING_LIMIT_RAD, HEADING_LIMIT_RAD], or nil; may be absent
    olat    own_lateral m, |.| < COORD_LIMIT_M, or nil; may be absent (nil: no correction)
  claim:
    to      receiver    id, != sender
    gid     gid         id
    lid     local_id    int in [0, 2**63)
  rename:
    to      receiver    id, != sender
    old     old_gid     id
    gid     new_gid     id
  watermark:
    seqs    last_seq    map id -> int in [0, 2**63), at most MAX_WATERMARK_PEERS entries
    tt      target_t    map id -> time, at most MAX_WATERMARK_PEERS entries; may be
                        absent (every receiver's watermark is t)
  tracks:
    tracks  tracks      array of at most MAX_TRACKS maps, each with
                        lid (local_id), gid (id or nil), x and y (ground m, |.| < COORD_LIMIT_M),
                        spd (speed), hdg (heading), mv (moving, bool), prov (provisional:
                        true, or absent when the ID is final)
  telemetry:
    age     pose_age_s  s >= 0, or nil
    rx      rx_age_s    s >= 0, or nil
    fps     frame_rate_hz  Hz in [0, RATE_LIMIT_HZ]
    stale   stale       bool
    nstale  stale_frames      int in [0, 2**63)
    bad     bad_packets       int in [0, 2**63)
    unsig   unsigned_packets  int in [0, 2**63)
    badsig  bad_signatures    int in [0, 2**63)
  correction:
    lid     local_id    int in [0, 2**63)
    prov    provisional id: the ID it showed until its decision
    gid     gid         id: the ID the decision gave it
    te      t_entry     time, and te <= t
  floor (the last reply to a resync, never published):
    to      receiver    id, != sender
    seq     seq         int in [0, 2**63)

A time is s, finite, |t| <= TIME_LIMIT_S (``protocol.wire_fields`` holds the limits).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from enum import Enum

from handover.messages import (Claim, Correction, Offer, Rename, ResyncFloor, TelemetryHealth,
                               TrackState, TrackUpdate, Watermark)
from protocol.errors import EncodeError
from protocol.topics import Topic
from protocol.wire_fields import MAX_TRACKS, Field, Fields, id_map, records

HEADER_ATTRS = ("sender", "t")  # on the wire as "from" and "t", in every message


class Delivery(Enum):
    """What a publisher does when a neighbour's send queue is full (its congestion control).

    Reliability is the same for every kind, Zenoh's default reliable links, so no row says it.
    """

    MUST_ARRIVE = "block"  # waits for room, up to the network's block_timeout_ms
    LATEST_WINS = "drop"  # dropped: the next one supersedes it


@dataclass(frozen=True)
class MessageKind:
    """One row: the dataclass ``cls`` on the wire (see the module docstring).

    tag: the wire's ``k``. fields: the wire fields after ``from`` and ``t``, in wire order.
    topic: its keys' topic, ``<sender>/<topic>/<receiver>`` when ``addressed`` (it goes to its
    ``receiver`` alone) and ``<sender>/<topic>`` otherwise (to every neighbour of the sender).
    also_on: other topics it may arrive on. delivery: its publishers' congestion control, None
    for a kind that is never published, only sent as a reply to a query on its topic.
    data_times: the fields a neighbour's clock offset moves onto this agent's clock.
    """

    cls: type
    tag: str
    fields: tuple[Field, ...]
    topic: str
    addressed: bool
    delivery: Delivery | None
    data_times: tuple[str, ...] = ("t",)
    also_on: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        attrs = {f.name for f in dataclass_fields(self.cls)}
        needed = {*HEADER_ATTRS, *(f.attr for f in self.fields), *self.data_times}
        if self.addressed:
            needed.add("receiver")
        if missing := sorted(needed - attrs):
            raise ValueError(f"message kind {self.tag!r}: {self.cls.__name__} has no "
                             f"{', '.join(missing)}")

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics of the keys it may arrive on."""
        return (self.topic, *self.also_on)


class MessageRegistry:
    """The rows of a set of message kinds; each class and each tag has one."""

    def __init__(self, kinds: Iterable[MessageKind]) -> None:
        self.kinds = tuple(kinds)
        self._by_class = {kind.cls: kind for kind in self.kinds}
        self._by_tag = {kind.tag: kind for kind in self.kinds}
        if not len(self._by_class) == len(self._by_tag) == len(self.kinds):
            raise ValueError("a message registry has one row per class and per tag")
        self.tags = tuple(self._by_tag)
        self.topics = frozenset(topic for kind in self.kinds for topic in kind.topics)
        # Topics whose keys name a peer after the topic: <agent>/<topic>/<peer>.
        self.peer_topics = frozenset(topic for kind in self.kinds if kind.addressed
                                     for topic in kind.topics)

    def kind_of(self, msg: object) -> MessageKind | None:
        return self._by_class.get(type(msg))

    def by_tag(self, tag: str) -> MessageKind | None:
        return self._by_tag.get(tag)

    def published_kind(self, msg: object) -> MessageKind:
        """The row of a message that may be published; ``EncodeError`` for anything else."""
        kind = self.kind_of(msg)
        if kind is None or kind.delivery is None:
            raise EncodeError(f"not a wire message: {msg!r}")
        return kind

    def published(self) -> tuple[MessageKind, ...]:
        return tuple(kind for kind in self.kinds if kind.delivery is not None)


_TRACK = (
    Field("local_id", "lid", Fields.count),
    Field("gid", "gid", Fields.optional_ident),
    Field("x", "x", Fields.coord),
    Field("y", "y", Fields.coord),
    Field("speed", "spd", Fields.speed),
    Field("heading", "hdg", Fields.heading),
    Field("moving", "mv", Fields.flag),
    Field("provisional", "prov", Fields.flag, optional=True),
)

MESSAGES = MessageRegistry((
    MessageKind(Offer, "offer", (
        Field("receiver", "to", Fields.receiver),
        Field("seq", "seq", Fields.count),
        Field("gid", "gid", Fields.ident),
        Field("zone", "zone", Fields.ident),
        Field("t_first", "t0", Fields.time_until_t),
        Field("s", "s", Fields.coord),
        Field("y_rel", "yrel", Fields.y_rel),
        Field("speed", "spd", Fields.speed),
        Field("heading", "hdg", Fields.heading),
        Field("published_after", "wm", Fields.time, optional=True),
        Field("own_yaw", "oyaw", Fields.heading, optional=True),
        Field("own_lateral", "olat", Fields.coord, optional=True),
    ), Topic.OFFERS, addressed=True, delivery=Delivery.MUST_ARRIVE,
        data_times=("t_first", "t", "published_after"),
        also_on=(Topic.BUFFER,)),  # a resync's answer: buffer key
    MessageKind(Claim, "claim", (
        Field("receiver", "to", Fields.receiver),
        Field("gid", "gid", Fields.ident),
        Field("local_id", "lid", Fields.count),
    ), Topic.CLAIMS, addressed=True, delivery=Delivery.MUST_ARRIVE),
    MessageKind(Rename, "rename", (
        Field("receiver", "to", Fields.receiver),
        Field("old_gid", "old", Fields.ident),
        Field("new_gid", "gid", Fields.ident),
    ), Topic.RENAMES, addressed=True, delivery=Delivery.MUST_ARRIVE),
    MessageKind(Watermark, "watermark", (
        id_map("last_seq", "seqs", Fields.count),
        id_map("target_t", "tt", Fields.time, optional=True),
    ), Topic.WATERMARK, addressed=False, delivery=Delivery.LATEST_WINS,
        data_times=("t", "target_t")),
    MessageKind(TrackUpdate, "tracks", (
        records("tracks", "tracks", TrackState, _TRACK, MAX_TRACKS),
    ), Topic.TRACKS, addressed=False, delivery=Delivery.LATEST_WINS),
    MessageKind(TelemetryHealth, "telemetry", (
        Field("pose_age_s", "age", Fields.duration, optional=True),
        Field("rx_age_s", "rx", Fields.duration, optional=True),
        Field("frame_rate_hz", "fps", Fields.rate),
        Field("stale", "stale", Fields.flag),
        Field("stale_frames", "nstale", Fields.count),
        Field("bad_packets", "bad", Fields.count),
        Field("unsigned_packets", "unsig", Fields.count),
        Field("bad_signatures", "badsig", Fields.count),
    ), Topic.TELEMETRY, addressed=False, delivery=Delivery.LATEST_WINS),
    MessageKind(Correction, "correction", (
        Field("local_id", "lid", Fields.count),
        Field("provisional", "prov", Fields.ident),
        Field("gid", "gid", Fields.ident),
        Field("t_entry", "te", Fields.time_until_t),
    ), Topic.CORRECTIONS, addressed=False, delivery=Delivery.MUST_ARRIVE,
        data_times=("t", "t_entry")),
    MessageKind(ResyncFloor, "floor", (
        Field("receiver", "to", Fields.receiver),
        Field("seq", "seq", Fields.count),
    ), Topic.BUFFER, addressed=True, delivery=None),
))
