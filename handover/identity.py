"""The identity policy: which global ID a drone's local track carries when tracks break.

The tracker loses a vehicle for a moment (a missed detection, a tree, the frame edge) and
starts a new track on it; without this policy every such break would mint a new global ID.
Three stages meet here, and their rules live together because each leans on the others:

- **Splits** (the local stage, ``perception.local_stage``): a track the tracker re-finds
  farther off its vehicle's course than ``refound_off_course_m`` plus
  ``refound_off_course_mps`` per second lost took another vehicle, and restarts as a new
  track (``IdentityParams.changed_vehicle``).
- **Young tracks** (the tracker): a track lost before it was seen for ``young_track_s`` has a
  velocity from a box or two, often cut at the frame edge; it is never re-found, and a new
  track takes its vehicle over (``IdentityParams.young_frames``).
- **Continuation**: a new track continues a track of its zone lost at most
  ``continuation_window_s`` ago whose prediction is still in view (or out of view by no more
  than its last sighting was: drift), closer than ``continuation_lateral_m`` across the road
  and ``continuation_along_m`` plus ``continuation_along_s`` seconds of its travel along it;
  it takes that track's ID (or the ID it gets, if it still waits for one), and counts from
  its first sighting. A lost track seen for less than ``young_track_s`` is predicted along
  its road at its lane: its heading is that of a box or two, and 10 degrees off put it a
  lane over within two seconds. A new track of no zone yet (no heading on its first frame, on a road
  whose zone lies either side of it: a map's, a motion frame) is measured in each lost
  track's zone; so is a re-entry's.
  - Stubs: a track seen once has no speed; it may have driven on at up to
    ``continuation_unknown_speed_mps`` in its zone's direction, so its distance along the road
    is only a bound, and a track whose motion is known ranks before it.
  - Edge standing: a box cut by the frame edge grows and shrinks with the vehicle's visible
    part, so within ``continuation_edge_m`` of the edge a lost track may also stand where it
    was seen (within ``continuation_edge_along_m``), except for a new track entering from an
    upstream overlap, where the upstream's offers decide.
- **Flicker**: a continued track seen again keeps its ID, and its successor gets a new one,
  unless the latest track down its chain of successors was seen within the window, closer
  than a lane: then one vehicle flickered between tracks, and every ID stays.
- **Re-entry**: a vehicle standing where the tracker keeps losing it (a queue at the frame
  edge) for longer than the window. A new track that would otherwise get a new ID takes the
  ID of a track lost standing (at most ``reentry_max_speed_mps``) at most
  ``reentry_window_s`` before it started, within ``reentry_along_m`` along the road and a
  lane across, if no track seen since holds that ID (the vehicle drove on).
- **Restart**: an agent killed and restarted keeps its live tracks' last ground state and ID
  in its journal (``LastSeen``), or, for a track still waiting for its handover decision,
  its entry. A new track of the restarted engine that no continuation takes is the
  journaled track of its zone seen at most ``restart_window_s`` before whose
  constant-velocity prediction is still in view, closer than ``continuation_lateral_m``
  across the road and ``continuation_along_m`` plus ``continuation_along_s`` seconds of its
  travel plus ``restart_speed_error_mps`` per second of the outage along it (the nearest
  along; each journaled track is taken once): it takes that one's ID, or is decided as its
  entry (``take_back``).

``IdentityPolicy`` holds the engine's record of its local tracks and answers its questions
(which ID a new track continues, what a track that came back costs its successor, which
tracks wait for a leader's ID); the engine never changes a ``LocalTrack`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np
import shapely

if TYPE_CHECKING:  # the swarm's parameters hold IdentityParams: no import at run time
    from handover.pending_entry import PendingEntry
    from handover.topology import Swarm
    from handover.records import Observation
    from handover.params import HandoverParams


@dataclass(frozen=True)
class IdentityParams:
    """The identity policy's thresholds; each is a key of a swarm file's ``[handover]``."""

    continuation_window_s: float = 2.0  # a new track may continue one lost this recently ...
    continuation_along_m: float = 6.0  # ... this close along the road to where it should be,
    continuation_along_s: float = 0.3  # ... plus this many seconds of its travel (speed error),
    continuation_lateral_m: float = 1.5  # ... and this close across it (less than a lane)
    continuation_unknown_speed_mps: float = 30.0  # a lost track seen once may have driven on
    continuation_edge_m: float = 6.0  # this close to the frame edge a cut box's motion is
    continuation_edge_along_m: float = 2.0  # unreliable: it may stand still, this close
    # Re-entry: a new track that would get a new ID takes the ID of a track lost standing
    # this recently ...
    reentry_window_s: float = 30.0
    reentry_max_speed_mps: float = 2.0  # ... last seen at most this fast,
    reentry_along_m: float = 5.0  # ... this close along the road (less than a car and its gap
    # in a standing queue) and closer than a lane across, if no live track holds that ID.
    # A track re-found this far off its vehicle's course, plus this much per second it was
    # lost, took another vehicle: lanes are 3.5 m apart, and a lane change moves a car
    # sideways at about 1 m/s.
    refound_off_course_m: float = 1.5
    refound_off_course_mps: float = 0.5
    young_track_s: float = 1.0  # a track lost before it was seen this long is never re-found
    # Restart: a restarted agent's new track takes the ID of a track of its journal seen at
    # most this long before (data s) ...
    restart_window_s: float = 30.0
    # ... predicted at constant velocity to within the continuation gates, along the road
    # plus this much per second since (a speed error grows with the outage).
    restart_speed_error_mps: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"handover {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"handover {f.name} must be finite and >= 0, got {value!r}")

    def changed_vehicle(self, off_course_m: np.ndarray, lost_s: np.ndarray) -> np.ndarray:
        """Which re-found tracks, ``off_course_m`` from where their last sighting ``lost_s``
        ago puts them, took another vehicle (False where either is NaN)."""
        return off_course_m > self.refound_off_course_m + self.refound_off_course_mps * lost_s

    def young_frames(self, frame_rate_hz: float) -> int:
        """``young_track_s`` in frames, for the tracker (``ByteTrackParams.young_frames``)."""
        return round(self.young_track_s * frame_rate_hz)


@dataclass
class LocalTrack:
    """The record of one local track; only ``IdentityPolicy`` changes it."""

    local_id: int
    first_t: float  # the vehicle's first sighting: its leader's, for a continued track
    last_t: float
    gid: str | None = None
    observation: Observation | None = None
    zone: str | None = None
    successor: int | None = None  # the later local track that continues this one
    started_t: float = math.nan  # this track's own first sighting


@dataclass(frozen=True)
class LastSeen:
    """A track's last sighting with its global ID, or the entry whose decision will give it
    one (then ``gid`` is None), as an agent's journal keeps it."""

    gid: str | None
    t: float  # data s
    x: float
    y: float
    speed: float  # m/s
    heading: float  # radians
    zone: str
    entry: PendingEntry | None = None


@dataclass(frozen=True)
class Continued:
    """A new track continues lost track ``leader``: it takes ``gid``, or, where that is None,
    the lost track's ID once it gets one (``IdentityPolicy.took_id`` returns it then)."""

    gid: str | None
    leader: int


class IdentityPolicy:
    """One engine's local tracks, continued, flickering and re-entered by the rules above."""

    def __init__(self, swarm: Swarm, view: shapely.Geometry, params: HandoverParams,
                 journaled: tuple[LastSeen, ...] = ()) -> None:
        """``journaled``: the tracks of the previous run of this agent (a restart)."""
        self._swarm = swarm
        self._view = view  # the drone's calibrated footprint
        self._edge = shapely.boundary(view)
        shapely.prepare(self._edge)
        self._p = params.identity
        self._continues = params.continues_tracks
        self._reenters = params.reenters_tracks
        self._forget_s = params.track_forget_s
        # A new track waits for its entry decision at most max_gap_s + longest_wait_s (and
        # its joint window) after it starts; the re-entry window counts from its start.
        self._parked_s = (self._p.reentry_window_s + params.max_gap_s + params.longest_wait_s
                          + params.joint_window_s)
        self._tracks: dict[int, LocalTrack] = {}
        self._parked: dict[int, LocalTrack] = {}  # forgotten tracks lost standing, by local ID
        self._followers: dict[int, list[int]] = {}  # leader waiting for its ID -> its successors
        self._journaled = list(journaled)  # not taken back yet

    @property
    def tracks(self) -> Mapping[int, LocalTrack]:
        """The tracks seen within ``track_forget_s``, by local ID (read only)."""
        return MappingProxyType(self._tracks)

    def start(self, local_id: int, s: float, d: float, zone: str | None, now: float,
              entering: bool, xy: tuple[float, float] | None = None) -> Continued | None:
        """Record a new track at ``(s, d)`` (ground ``xy``); it continues the recently lost
        track it starts where that one should be, if any. ``entering``: it starts in an
        upstream overlap. A track of no zone yet (no heading on a road whose zones do not
        follow its sides, or on a motion frame) is measured in each lost track's zone."""
        self._tracks[local_id] = LocalTrack(local_id, now, now, started_t=now)
        leader = self._leader_for(s, d, zone, now, entering, xy)
        if leader is None:
            return None
        leader.successor = local_id
        # The vehicle was first seen when its leader was: a chain of tracks waiting for one
        # ID holds a watermark back no longer than one track would (``max_hold_s``).
        self._tracks[local_id].first_t = leader.first_t
        if leader.gid is None:
            self._followers.setdefault(leader.local_id, []).append(local_id)
        return Continued(leader.gid, leader.local_id)

    def seen(self, obs: Observation, zone: str | None, now: float) -> int | None:
        """Record a sighting of a started track. A continued track seen again takes its ID
        back: return its successor, which then needs a new one (None: none does)."""
        track = self._tracks[obs.local_id]
        successor = None
        if track.successor is not None and track.last_t < now:
            successor, track.successor = track.successor, None
            if self._flickered(successor, obs, now):
                successor = None
            elif successor in self._followers.get(track.local_id, []):
                self._followers[track.local_id].remove(successor)
        track.last_t = now
        track.observation = obs
        track.zone = zone or track.zone
        return successor

    def took_id(self, local_id: int, gid: str) -> list[int]:
        """Record that a track got ``gid``; return the tracks continuing it that waited for
        it, which take it too."""
        track = self._tracks.get(local_id)
        if track is not None:
            track.gid = gid
        # That vehicle is found (a handover, a take-back): no other track may take it back.
        self._journaled = [j for j in self._journaled if j.gid != gid]
        return self._followers.pop(local_id, [])

    def reentered(self, local_id: int, t_start: float, s: float, d: float,
                  zone: str | None, xy: tuple[float, float] | None = None) -> str | None:
        """The ID of the track lost standing where new track ``local_id``, started at
        ``t_start`` at ``(s, d)`` (ground ``xy``), now stands (the nearest along the road), if
        any; the new track continues it. Of no zone (a standing vehicle has no heading), it
        is measured in each lost track's zone."""
        stood = self._stood_at(local_id, t_start, s, d, zone, xy)
        if stood is None:
            return None
        stood.successor = local_id
        return stood.gid

    def shown_since(self, gid: str, t: float) -> bool:
        """Whether a track seen at data time ``t`` or later holds ``gid``."""
        return any(track.gid == gid and track.last_t >= t for track in self._tracks.values())

    def gids(self) -> set[str]:
        """The IDs of the tracks held, and of those parked for re-entry."""
        return {t.gid for t in [*self._tracks.values(), *self._parked.values()] if t.gid}

    def forget(self, now: float) -> list[int]:
        """Forget the tracks unseen for ``track_forget_s``, and return their IDs; remember
        those lost standing with an ID for re-entry, as long as a new track may need them."""
        gone = [i for i, t in self._tracks.items() if now - t.last_t > self._forget_s]
        for local_id in gone:
            track = self._tracks.pop(local_id)
            last = track.observation
            if (self._reenters and track.gid is not None and track.successor is None
                    and last is not None and last.speed <= self._p.reentry_max_speed_mps):
                self._parked[local_id] = track
        for local_id in [i for i, t in self._parked.items() if now - t.last_t > self._parked_s]:
            del self._parked[local_id]
        self._journaled = [j for j in self._journaled
                           if now - j.t <= self._p.restart_window_s]
        return gone

    def last_seen(self, entries: Mapping[int, PendingEntry]) -> list[LastSeen]:
        """What a restart needs to take its vehicles back: every track with a motion
        estimate and an ID, or with its entry among ``entries`` (by local ID), at its last
        sighting; and the journaled ones not taken back yet."""
        live = [LastSeen(t.gid, t.last_t, o.x, o.y, o.speed, o.heading, t.zone,
                         None if t.gid is not None else entries[t.local_id])
                for t in self._tracks.values()
                if (t.gid is not None or t.local_id in entries) and t.zone is not None
                and (o := t.observation) is not None and o.heading_known]
        # One per ID, the latest: a broken track's successor carries its ID on.
        latest = {j.gid: j for j in sorted(live, key=lambda j: j.t) if j.gid is not None}
        return [*latest.values(), *(j for j in live if j.gid is None), *self._journaled]

    # -- rules ------------------------------------------------------------------------------

    def _leader_for(self, s: float, d: float, zone: str | None, now: float,
                    entering: bool, at: tuple[float, float] | None) -> LocalTrack | None:
        p = self._p
        if not self._continues or zone is None and at is None:
            return None
        lost = [t for t in self._tracks.values()
                if t.successor is None and t.observation is not None and t.zone is not None
                and (zone is None or t.zone == zone)
                and 0 < now - t.last_t <= p.continuation_window_s]
        if not lost:
            return None
        # Every distance to the view and road projection at once, in the order ranked below.
        seen = [t.observation for t in lost]
        seen_points = shapely.points([(o.x, o.y) for o in seen])
        # Drift can put a sighting at the frame edge just outside the calibrated view:
        # a prediction may lie out of view by no more than the sighting did.
        sighting_out_m = shapely.distance(self._view, seen_points).tolist()
        edge_m = shapely.distance(self._edge, seen_points).tolist()
        predictions = [(i, *prediction) for i, track in enumerate(lost)
                       for prediction in self._predictions(track, now - track.last_t, entering,
                                                           edge_m[i])]
        xy = np.array([(x, y) for _, x, y, _ in predictions])
        out_m = shapely.distance(self._view, shapely.points(xy)).tolist()
        zones = [zone or lost[i].zone for i, *_ in predictions]
        s_pred, d_pred, s_new, d_new = self._in_frames(xy, zones, s, d,
                                                       None if zone else at)
        best, best_key = None, (True, math.inf)
        for k, (i, _, _, along_limit) in enumerate(predictions):
            if out_m[k] > sighting_out_m[i]:
                continue
            last, age = seen[i], now - lost[i].last_t
            along, across = abs(s_new[k] - s_pred[k]), abs(d_new[k] - d_pred[k])
            if not last.heading_known:  # a stub: its along is a bound, forward only
                forward = self._swarm.zones.direction_of(zones[k]) * (s_new[k] - s_pred[k])
                along = max(0.0, -forward)
                if forward >= p.continuation_along_m + age * p.continuation_unknown_speed_mps:
                    continue
            key = (not last.heading_known, along)  # known motion ranks before a stub
            if across < p.continuation_lateral_m and along < along_limit and key < best_key:
                best, best_key = lost[i], key
        return best

    def _in_frames(self, xy: np.ndarray, zones: list[str], s: float, d: float,
                   at: tuple[float, float] | None) -> tuple[list[float], ...]:
        """``xy`` (K, 2) each in its zone's road frame, and the new track there: ``(s, d)``,
        or with ``at`` (its zone unknown) that ground point measured in each frame."""
        k = len(zones)
        s_pred, d_pred, s_new, d_new = np.empty(k), np.empty(k), np.full(k, s), np.full(k, d)
        for zone in set(zones):
            rows = np.array([z == zone for z in zones])
            frame = self._swarm.map.frame_of(zone)
            s_pred[rows], d_pred[rows] = frame.to_road(xy[rows])
            if at is not None:
                (s_at,), (d_at,) = frame.to_road(np.array([at]))
                s_new[rows], d_new[rows] = s_at, d_at
        return s_pred.tolist(), d_pred.tolist(), s_new.tolist(), d_new.tolist()

    def _predictions(self, track: LocalTrack, age: float, entering: bool, edge_m: float
                     ) -> list[tuple[float, float, float]]:
        """Where ``track``, last seen ``edge_m`` from the frame edge, may be ``age`` later,
        each with the distance along the road it may be off by."""
        p, last = self._p, track.observation
        x, y = self._ahead(track, age)
        moved = (x, y, p.continuation_along_m + p.continuation_along_s * last.speed)
        # A cut box's motion is unreliable: away from upstream overlaps, it may stand still.
        if edge_m < p.continuation_edge_m and last.speed > 0 and not entering:
            return [moved, (last.x, last.y, p.continuation_edge_along_m)]
        return [moved]

    def _ahead(self, track: LocalTrack, age: float) -> tuple[float, float]:
        """Where ``track``'s last sighting puts it ``age`` later: along its heading, or, seen
        for less than ``young_track_s`` on a road (not a motion frame), along its zone's road
        at its lane."""
        last, roads = track.observation, self._swarm.map
        travel = last.speed * age
        if (track.last_t - track.started_t >= self._p.young_track_s
                or roads.is_motion_frame(roads.segment_index(track.zone))):
            return last.x + travel * math.cos(last.heading), last.y + travel * math.sin(
                last.heading)
        frame = roads.frame_of(track.zone)
        (s,), (d,) = frame.to_road(np.array([[last.x, last.y]]))
        direction = self._swarm.zones.direction_of(track.zone)
        (ahead,) = frame.to_ground(np.array([s + direction * travel]), np.array([d]))
        return float(ahead[0]), float(ahead[1])

    def take_back(self, s: float, d: float, zone: str | None, now: float) -> LastSeen | None:
        """The journaled track that a new track starting at ``(s, d)`` is (the *Restart*
        rule above), taken out of the journaled ones; None if none is."""
        p = self._p
        if zone is None or not self._journaled:
            return None
        near = [j for j in self._journaled
                if j.zone == zone and 0 < now - j.t <= p.restart_window_s]
        if not near:
            return None
        age = np.array([now - j.t for j in near])
        speed = np.array([j.speed for j in near])
        heading = np.array([j.heading for j in near])
        seen = np.array([(j.x, j.y) for j in near])
        due = seen + (speed * age)[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
        # In view, or out of it by no more than the sighting was (drift at the frame edge).
        out_m = shapely.distance(self._view, shapely.points(due))
        in_view = out_m <= shapely.distance(self._view, shapely.points(seen))
        s_due, d_due = self._swarm.map.frame_of(zone).to_road(due)
        along = np.abs(s - s_due)
        limit = (p.continuation_along_m + p.continuation_along_s * speed
                 + p.restart_speed_error_mps * age)
        fits = in_view & (np.abs(d - d_due) < p.continuation_lateral_m) & (along < limit)
        if not fits.any():
            return None
        best = near[int(np.argmin(np.where(fits, along, np.inf)))]
        self._journaled.remove(best)
        return best

    def _flickered(self, successor: int, obs: Observation, now: float) -> bool:
        latest = self._tracks.get(successor)
        while latest is not None and latest.successor is not None:
            latest = self._tracks.get(latest.successor)
        if latest is None or latest.observation is None:
            return False
        last, p = latest.observation, self._p
        return (now - latest.last_t <= p.continuation_window_s
                and math.hypot(last.x - obs.x, last.y - obs.y) < p.continuation_lateral_m)

    def _stood_at(self, local_id: int, t_start: float, s: float, d: float,
                  zone: str | None, at: tuple[float, float] | None) -> LocalTrack | None:
        p = self._p
        if not self._reenters or zone is None and at is None:
            return None
        # A track seen since the new one started holds its ID: that one is the vehicle.
        live = {t.gid for t in self._tracks.values()
                if t.last_t >= t_start and t.local_id != local_id}
        best, best_along = None, p.reentry_along_m
        for track in [*self._parked.values(), *self._tracks.values()]:
            last = track.observation
            if (last is None or track.gid is None or track.gid in live
                    or track.successor is not None or track.zone is None
                    or zone is not None and track.zone != zone
                    or not 0 < t_start - track.last_t <= p.reentry_window_s
                    or last.speed > p.reentry_max_speed_mps):
                continue
            frame = self._swarm.map.frame_of(zone or track.zone)
            (s_last, s_new), (d_last, d_new) = frame.to_road(
                np.array([[last.x, last.y], at if zone is None else (0.0, 0.0)]))
            if zone is not None:
                s_new, d_new = s, d
            along = abs(s_new - s_last)
            if abs(d_new - d_last) < p.continuation_lateral_m and along < best_along:
                best, best_along = track, along
        return best
