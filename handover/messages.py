"""The handover vocabulary: what agents tell each other, and what the engine consumes.

These are plain frozen dataclasses with no I/O; each wire message has a row in
``protocol.registry`` (its wire fields, key and delivery), through which ``protocol.codec`` maps
it to and from the wire and validates everything that arrives. Times are the time the data refers to
(seconds, swarm clock), never the time a message arrived. Speeds are m/s, headings are
radians (``atan2(dy, dx)`` in the ground frame), positions are ground metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# No road vehicle is faster: a faster estimate comes from a broken track, and is never sent.
MAX_SPEED_MPS = 150.0


@dataclass(frozen=True)
class Offer:
    """Agent ``sender`` saw vehicle ``gid`` in the overlap of edge sender -> receiver.

    ``t_first`` is when the vehicle was first seen inside the overlap; ``t``, ``s``,
    ``y_rel``, ``speed`` and ``heading`` describe its latest state there. An offer is sent
    again (with a new ``seq``) as a refresh while the vehicle stays in the overlap.
    ``published_after`` is the watermark the sender had announced before it sent this sample
    (None before its first): a sample its watermark had already passed (the vehicle's ID came
    after ``max_hold_s``) is used only for horizons after that watermark.
    ``own_yaw`` and ``own_lateral`` are the sender's own pose correction when it took the
    sample (``handover.road_calibration``: the yaw it took out, rad, and its lateral offset
    on the sample's road, m; None: none): a downstream's alignment brings samples taken
    before and after the sender corrected itself into one frame.
    """

    sender: str
    receiver: str
    seq: int
    gid: str
    zone: str
    t_first: float
    t: float
    s: float
    y_rel: float
    speed: float
    heading: float
    published_after: float | None = None
    own_yaw: float | None = None
    own_lateral: float | None = None

    @property
    def own_frame(self) -> tuple[float, float] | None:
        """``own_yaw`` and ``own_lateral`` together (None: the sender had no correction)."""
        if self.own_yaw is None and self.own_lateral is None:
            return None
        return self.own_yaw or 0.0, self.own_lateral or 0.0


@dataclass(frozen=True)
class Claim:
    """Agent ``sender`` took ``gid`` (offered by ``receiver``) for its local track ``local_id``."""

    sender: str
    receiver: str
    gid: str
    t: float
    local_id: int


@dataclass(frozen=True)
class Rename:
    """Agent ``sender``'s tracks that held ``old_gid`` hold ``new_gid`` from data time ``t``
    on (an agreement check found the vehicle had another drone's ID first): ``receiver``, a
    downstream neighbour, renames its tracks of ``old_gid`` that it took from ``sender``."""

    sender: str
    receiver: str
    t: float
    old_gid: str
    new_gid: str


@dataclass(frozen=True)
class Watermark:
    """Every offer of ``sender`` with ``t_first <= t`` has been sent.

    ``last_seq`` maps each receiver to the sequence number of the last offer sent to it, so
    a receiver knows whether it has all of them even when the network reorders messages.
    ``target_t`` gives each receiver its own watermark (``t`` is their minimum): a vehicle
    still waiting for its ID holds back only the receiver it is offered to, so two
    neighbours each waiting for a vehicle headed to the other never hold each other up.
    """

    sender: str
    t: float
    last_seq: dict[str, int] = field(default_factory=dict)
    target_t: dict[str, float] | None = None

    def t_for(self, receiver: str) -> float:
        """The watermark for ``receiver``."""
        return self.t if self.target_t is None else self.target_t.get(receiver, self.t)


@dataclass(frozen=True)
class ResyncFloor:
    """The last item of ``sender``'s answer to a resync by ``receiver`` (never published).

    Every offer ``sender`` had numbered for ``receiver`` up to ``seq`` and still held pending
    was in the answer: the numbers up to ``seq`` that did not come were claimed or expired and
    never will. ``t`` is ``sender``'s data time when it answered.
    """

    sender: str
    receiver: str
    t: float
    seq: int


@dataclass(frozen=True)
class TrackState:
    """One local track of an agent, with the global ID it shows: final, or while its entry
    waits for the decision a provisional one (``provisional`` True; None, off the wire, when
    the ID is final or there is none)."""

    local_id: int
    gid: str | None
    x: float
    y: float
    speed: float
    heading: float
    moving: bool
    provisional: bool | None = None


@dataclass(frozen=True)
class TrackUpdate:
    """The current tracks of ``sender`` at time ``t`` (for monitors and exports)."""

    sender: str
    t: float
    tracks: tuple[TrackState, ...] = ()


@dataclass(frozen=True)
class Correction:
    """Agent ``sender``'s local track ``local_id`` showed the provisional ID ``provisional``
    from its entry at ``t_entry``; the decision at ``t`` gave it ``gid`` instead (for monitors
    and exports: no engine reads it)."""

    sender: str
    t: float
    local_id: int
    provisional: str
    gid: str
    t_entry: float


@dataclass(frozen=True)
class TelemetryHealth:
    """The health of ``sender``'s telemetry at its data time ``t`` (for monitors, about 1 Hz).

    ``pose_age_s``: how far the newest pose sample trails the newest frame (data s; None before
    the first sample). ``rx_age_s``: wall s since a pose sample last arrived (None: none yet).
    ``frame_rate_hz``: frames taken per wall s lately. ``stale``: the pose is older than the
    agent's bound, so it holds its tracks and hands nothing over. The counts since the start:
    ``stale_frames`` (frames held so), ``bad_packets``, ``unsigned_packets`` and
    ``bad_signatures`` (packets dropped by the signature check).
    """

    sender: str
    t: float
    pose_age_s: float | None
    rx_age_s: float | None
    frame_rate_hz: float
    stale: bool
    stale_frames: int
    bad_packets: int
    unsigned_packets: int
    bad_signatures: int


@dataclass(frozen=True)
class PeerState:
    """Local event (never on the wire): a neighbour came up or went away."""

    agent: str
    alive: bool


WireMessage = (Offer | Claim | Rename | Watermark | TrackUpdate | TelemetryHealth
               | Correction)  # what agents publish
InboxItem = (Offer | Claim | Rename | Watermark | TrackUpdate | TelemetryHealth | Correction
             | ResyncFloor | PeerState)
