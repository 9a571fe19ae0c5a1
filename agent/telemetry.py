"""The drone's pose from its MAVLink telemetry: live UDP, a serial link, or a recorded .tlog.

``TelemetryReader(url, origin)`` opens one of:
- ``udpin:HOST:PORT``: listen for UDP datagrams (``udpin:0.0.0.0:14550``; port 0 = ephemeral,
  see ``local_port``); every datagram is parsed on its own, so a broken one spoils no other;
- a serial device, ``/dev/ttyUSB0`` (baud from ``ReaderParams.baud``) or ``/dev/ttyUSB0,57600``
  (needs pyserial);
- ``*.tlog``: records of an 8-byte big-endian unix-microsecond timestamp and one packet; after
  garbage the reader resumes at the next record with a plausible timestamp and a good CRC
  (``agent.tlog``, given pymavlink's decoder from here).

``poll()`` reads what is there and never blocks longer than its timeout. Poses come from
LOCAL_POSITION_NED (NED: ENU x = NED y, ENU y = NED x, altitude = -z) with the yaw of the latest
ATTITUDE carried along its yaw rate to the position's time, or from GLOBAL_POSITION_INT through
the swarm's geodetic origin (``handover.geodesy``; altitude = ``relative_alt``) when no local
position is streamed (``position_source``). A real autopilot's local frame has the EKF origin,
not the swarm's: use ``position_source="global"`` on real flights.

Sample times (``PoseSample.t``, s) come from the autopilot's ``time_boot_ms``: once a
SYSTEM_TIME with a GPS time has been seen, mapped to GPS/unix time (earlier samples are re-mapped
then); before, anchored on the receive time (``clock()`` for live links, the record timestamps of
a .tlog) by the least receive-minus-boot offset seen, so samples read in one batch keep their
true spacing. ``time_boot_ms`` going back more than ``reboot_backstep_s`` is a reboot: history
and offsets start again.

With a signing key (``agent.mavlink_key``) only MAVLink 2 packets signed with it count: an
unsigned packet (MAVLink 1 included) is dropped and counted in ``unsigned_packets``, a wrongly
signed or replayed one (a signature timestamp not after the last of its link, system and
component) in ``bad_signatures``; without a key, signatures are not checked. The first packet
of each stream sets its timestamp: a reader that starts afresh accepts a recording of an
earlier flight's stream once, the limit of MAVLink signing without a clock of its own.

Malformed bytes, bad CRCs and packets of unknown message ids (their CRC cannot be checked) are
counted in ``bad_packets`` and skipped; poses that are not valid (``Pose`` refuses them) or
older than the newest sample are counted in ``rejected_samples``: no byte from the link raises.
The links themselves, and pymavlink, are in ``agent.mavlink_links``.
"""

from __future__ import annotations

import bisect
import math
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Self

from agent.mavlink_links import Message as _Message
from agent.mavlink_links import TelemetryError, open_link, signing_check
from handover.camera import Pose
from handover.geodesy import geodetic_to_enu

POSITION_SOURCES = ("auto", "local", "global")
_HDG_UNKNOWN = 65535  # GLOBAL_POSITION_INT.hdg when the autopilot has no heading



@dataclass(frozen=True)
class PoseSample:
    """The pose at time ``t`` (s, see the module doc), from message type ``source_msg``
    stamped ``time_boot_ms`` by the autopilot."""

    t: float
    pose: Pose
    source_msg: str
    time_boot_ms: int


@dataclass(frozen=True)
class ReaderParams:
    """``history_len``: samples kept. ``max_messages_per_poll``: bound on one poll's work.
    ``max_gap_s``: ``pose_at`` does not interpolate across a longer gap between samples.
    ``max_hold_s``: ``pose_at`` holds the newest pose this long after it. ``position_source``:
    one of ``POSITION_SOURCES`` ("auto": local while any is streamed, else global).
    ``baud``: serial baud rate. ``tlog_max_jump_s``: a .tlog timestamp further than this from
    the last good record's is taken for garbage, not a record. ``reboot_backstep_s``: a
    ``time_boot_ms`` that goes back by more than this is an autopilot reboot (smaller steps
    are reordered packets). ``max_yaw_extrapolation_s``: the latest ATTITUDE's yaw is carried
    to a position's time along its yaw rate over at most this."""

    history_len: int = 600
    max_messages_per_poll: int = 5000
    max_gap_s: float = 1.0
    max_hold_s: float = 0.5
    position_source: str = "auto"
    baud: int = 115200
    tlog_max_jump_s: float = 86400.0
    reboot_backstep_s: float = 5.0
    max_yaw_extrapolation_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("history_len", "max_messages_per_poll", "baud"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"telemetry {name} must be a positive integer, got {value!r}")
        for name in ("max_gap_s", "max_hold_s", "tlog_max_jump_s", "reboot_backstep_s",
                     "max_yaw_extrapolation_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"telemetry {name} must be a finite number >= 0, got {value!r}")
        if self.position_source not in POSITION_SOURCES:
            raise ValueError(f"telemetry position_source must be one of {POSITION_SOURCES}, "
                             f"got {self.position_source!r}")


class TelemetryReader:
    """One drone's pose history from its telemetry link (see the module doc)."""

    def __init__(
        self,
        url: str,
        origin: tuple[float, float, float] | None = None,
        *,
        system_id: int | None = None,
        params: ReaderParams = ReaderParams(),
        clock: Callable[[], float] = time.monotonic,
        signing_key: bytes | None = None,
    ) -> None:
        """``origin``: the swarm's geodetic origin (lat_deg, lon_deg, alt_m), needed for
        GLOBAL_POSITION_INT. ``system_id``: the drone's MAVLink system id; None locks onto the
        first system that sends an attitude or a position. ``clock``: receive time (s).
        ``signing_key``: the link's 32-byte MAVLink 2 signing key (None: no signature check)."""
        if params.position_source == "global" and origin is None:
            raise ValueError("telemetry position_source 'global' needs the swarm origin")
        if system_id is not None and not (isinstance(system_id, int) and 1 <= system_id <= 255):
            raise ValueError(f"telemetry system_id must be in [1, 255], got {system_id!r}")
        self.url = url
        self.origin = origin
        self.system_id = system_id
        self.params = params
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"telemetry signing key must be 32 bytes, got {len(signing_key)}")
        self._clock = clock
        self.signed = signing_key is not None
        self._signing = signing_check(signing_key)
        self._source = open_link(url, params.baud, params.tlog_max_jump_s, self._signing)
        self._history: deque[PoseSample] = deque(maxlen=params.history_len)
        self._times: deque[float] = deque(maxlen=params.history_len)
        self._gps_offset_s: dict[int, float] = {}  # per system: unix time - boot time
        self._recv_offset_s: float | None = None  # receive time - boot time, least seen
        self._last_boot_ms: int | None = None
        self._attitude: tuple[float, float, int] | None = None  # yaw, yaw rate, boot ms
        self._hdg_yaw: float | None = None
        self._seen_local = False
        self.bad_packets = 0
        self._last_sample_received_s: float | None = None  # ``clock()`` of the newest sample
        self.rejected_samples = 0
        self.reboots = 0
        self.message_counts: Counter[str] = Counter()

    @property
    def local_port(self) -> int | None:
        """The UDP port listened on (useful with port 0), or None for other links."""
        port = getattr(getattr(self._source, "conn", None), "port", None)
        return port.getsockname()[1] if hasattr(port, "getsockname") else None

    @property
    def time_base(self) -> str:
        """"system_time" (GPS/unix time via SYSTEM_TIME) or "receive" (see the module doc)."""
        return "system_time" if self._gps_offset() is not None else "receive"

    def close(self) -> None:
        self._source.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def poll(self, timeout_s: float = 0.0) -> list[PoseSample]:
        """Read what the link has, up to ``max_messages_per_poll`` messages (waiting up to
        ``timeout_s`` s for the first bytes), and return the new samples, oldest first. A .tlog
        is read through in such chunks, then poll returns []. Raises ``TelemetryError`` only
        when the link itself fails."""
        if timeout_s > 0.0:
            self._source.wait(timeout_s)
        refused = self._signing.reject_count
        try:
            messages, bad = self._source.read(self.params.max_messages_per_poll)
        except OSError as e:  # the link itself failed (a device unplugged), not its bytes
            raise TelemetryError(f"{self.url}: telemetry link failed: {e}") from e
        self.bad_packets += bad - (self._signing.reject_count - refused)  # those count apart
        received_s = self._clock()
        stamped = [(received_s if stamp is None else stamp, msg) for stamp, msg in messages]
        batch_offset = self._batch_receive_offset(stamped)
        new = []
        for _, msg in stamped:
            sample = self._handle(msg, batch_offset)
            if sample is not None:
                new.append(sample)
        if new:
            self._last_sample_received_s = received_s
        return new

    @property
    def since_last_sample_s(self) -> float | None:
        """Receive-clock s since a poll last brought a new pose sample (None: none yet)."""
        received = self._last_sample_received_s
        return None if received is None else max(0.0, self._clock() - received)

    @property
    def unsigned_packets(self) -> int:
        """Packets dropped for carrying no signature (with a signing key)."""
        return self._signing.reject_count - self._signing.badsig_count

    @property
    def bad_signatures(self) -> int:
        """Packets dropped for a wrong or replayed signature (with a signing key)."""
        return self._signing.badsig_count

    # -- time ---------------------------------------------------------------------------

    def _gps_offset(self) -> float | None:
        return None if self.system_id is None else self._gps_offset_s.get(self.system_id)

    def _is_pose_msg(self, msg: _Message) -> bool:
        """Whether ``msg`` is an attitude or position of our system (locking onto it)."""
        if msg.get_type() not in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
            return False
        if self.system_id is None:
            self.system_id = msg.get_srcSystem()
        return msg.get_srcSystem() == self.system_id

    def _batch_receive_offset(self, stamped: list[tuple[float, _Message]]) -> float | None:
        """Least (receive time - boot time) of our system over the batch, after its last
        reboot: the receive clock's offset with the least delay. Boot times keep the spacing
        of samples that were read together."""
        best, last = None, self._last_boot_ms
        for stamp, msg in stamped:
            if self._is_pose_msg(msg):
                if self._is_reboot(last, msg.time_boot_ms):
                    best = None
                last = msg.time_boot_ms
                offset = stamp - msg.time_boot_ms * 1e-3
                best = offset if best is None else min(best, offset)
        return best

    def _is_reboot(self, last_boot_ms: int | None, boot_ms: int) -> bool:
        return last_boot_ms is not None and (
            boot_ms < last_boot_ms - self.params.reboot_backstep_s * 1000.0)

    # -- messages -----------------------------------------------------------------------

    def _handle(self, msg: _Message, batch_offset: float | None) -> PoseSample | None:
        kind = msg.get_type()
        self.message_counts[kind] += 1
        if kind == "SYSTEM_TIME":
            if msg.time_unix_usec > 0:  # 0 until the autopilot has a GPS time
                had = self._gps_offset()
                offset = msg.time_unix_usec * 1e-6 - msg.time_boot_ms * 1e-3
                self._gps_offset_s[msg.get_srcSystem()] = offset
                if had is None and self._gps_offset() is not None:
                    self._remap_history()
            return None
        if not self._is_pose_msg(msg):
            return None
        boot_ms = msg.time_boot_ms
        if self._is_reboot(self._last_boot_ms, boot_ms):
            self._reboot()
        self._last_boot_ms = boot_ms
        if batch_offset is not None:
            old = self._recv_offset_s
            self._recv_offset_s = batch_offset if old is None else min(old, batch_offset)
        if kind == "ATTITUDE":
            self._attitude = (msg.yaw, msg.yawspeed, boot_ms)
            return None
        xyz = self._position(msg)
        yaw = self._yaw_at(boot_ms)
        if xyz is None or yaw is None:
            return None
        offset = self._gps_offset()
        offset = self._recv_offset_s if offset is None else offset
        t = boot_ms * 1e-3 + offset
        try:
            sample = PoseSample(t, Pose(*xyz, yaw), kind, boot_ms)
        except ValueError:  # non-finite fields or not airborne
            self.rejected_samples += 1
            return None
        if self._times and t <= self._times[-1]:
            self.rejected_samples += 1  # reordered or duplicated
            return None
        self._history.append(sample)
        self._times.append(t)
        return sample

    def _position(self, msg: _Message) -> tuple[float, float, float] | None:
        """ENU (x, y, altitude) of a position message, or None when it is not the source."""
        source = self.params.position_source
        if msg.get_type() == "LOCAL_POSITION_NED":
            self._seen_local = True
            return None if source == "global" else (msg.y, msg.x, -msg.z)
        if msg.hdg != _HDG_UNKNOWN:
            self._hdg_yaw = math.radians(msg.hdg / 100.0)
        if source == "local" or self.origin is None or (source == "auto" and self._seen_local):
            return None
        x, y, _ = geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, 0.0, self.origin)
        return float(x), float(y), msg.relative_alt * 1e-3

    def _yaw_at(self, boot_ms: int) -> float | None:
        """Yaw (rad) at ``boot_ms`` from the latest ATTITUDE, else from the GPS heading."""
        if self._attitude is None:
            return self._hdg_yaw
        yaw, rate, at_ms = self._attitude
        limit = self.params.max_yaw_extrapolation_s
        dt = min(max((boot_ms - at_ms) * 1e-3, -limit), limit)
        return (yaw + rate * dt + math.pi) % (2.0 * math.pi) - math.pi

    def _reboot(self) -> None:
        """The autopilot restarted: its old boot times and clock offsets mean nothing now."""
        self.reboots += 1
        self._history.clear()
        self._times.clear()
        self._gps_offset_s.pop(self.system_id, None)
        self._recv_offset_s = None

    def _remap_history(self) -> None:
        """Move the samples taken before the first SYSTEM_TIME onto GPS time."""
        offset = self._gps_offset()
        kept = [replace(s, t=s.time_boot_ms * 1e-3 + offset) for s in self._history]
        self._history.clear()
        self._times.clear()
        for s in kept:
            if not self._times or s.t > self._times[-1]:
                self._history.append(s)
                self._times.append(s.t)

    # -- poses ----------------------------------------------------------------------------

    @property
    def samples(self) -> tuple[PoseSample, ...]:
        """The history, oldest first."""
        return tuple(self._history)

    @property
    def latest(self) -> PoseSample | None:
        return self._history[-1] if self._history else None

    def pose_at(self, t: float) -> Pose | None:
        """The pose at time ``t`` (s, in ``time_base``): ``interpolate_pose``."""
        return interpolate_pose(self._times, self._history, t, self.params)


def interpolate_pose(times: Sequence[float], history: Sequence[PoseSample], t: float,
                     params: ReaderParams) -> Pose | None:
    """The pose at time ``t`` from ``history`` (oldest first, at ``times``): interpolated
    between the samples around it (yaw on the circle), the newest held up to ``max_hold_s``
    after it; None before the history, across a gap over ``max_gap_s`` or past the hold."""
    if not history or t < times[0]:
        return None
    if t >= times[-1]:
        newest = history[-1]
        return newest.pose if t - newest.t <= params.max_hold_s else None
    i = bisect.bisect_right(times, t)
    a, b = history[i - 1], history[i]
    if b.t - a.t > params.max_gap_s:
        return None
    w = (t - a.t) / (b.t - a.t)
    pa, pb = a.pose, b.pose
    dyaw = (pb.yaw_rad - pa.yaw_rad + math.pi) % (2.0 * math.pi) - math.pi
    yaw = (pa.yaw_rad + w * dyaw + math.pi) % (2.0 * math.pi) - math.pi
    return Pose(pa.x + w * (pb.x - pa.x), pa.y + w * (pb.y - pa.y),
                pa.altitude_m + w * (pb.altitude_m - pa.altitude_m), yaw)
