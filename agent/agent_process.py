"""One drone's agent: frame source -> local stage -> handover engine -> bus, posed by telemetry.

    frame(t) -> detections -> ByteTrack -> ground via pose(telemetry_epoch + t) -> kinematics
             -> engine.step(observations, bus.receive(t), t) -> journal (offers) -> bus.publish

The loop owns all state; the bus's callbacks only enqueue, the journal answers resync queries
under its own lock. A replay is paced: data time ``t`` is processed at wall time
``start + t / speed``. Every agent of a swarm steps the same data times with the same
observations, and the engine's watermark then makes the result equal to the in-process run as
long as neighbours stay within ``max_wait_s`` of data time of each other: keep ``speed`` modest
(at 4x, 5 s of data is 1.25 s of wall time). After the last frame the agent keeps stepping with
no observations at the times of ``handover.drain.drain_times``, as the in-process reference
does, then flushes.

At start the agent opens the journal (a restart gets the next engine epoch, keeps the
pending offers and sequence numbers of the previous run, its new tracks take back the
IDs of the journaled ones where those should be: ``handover/identity.py``, *Restart*, and
its own pose correction and its alignments go on from what they had:
``handover/road_calibration.py``, ``handover/alignment.py``), waits
for its neighbours' liveliness, asks each live upstream for its buffer (resync: its pending
offers, then a floor telling the engine which older sequence numbers are not coming) and
republishes its own restored offers. A launcher can then hold every agent at a barrier
(``start_file``): each says it is
ready, and all start at the time the launcher writes. A frame due more than ``max_late_s`` ago
is skipped: a restarted or stalled agent resumes at the present (at 4x, 1 s of wall time is
4 s of data, inside the watermark's bound), and frames before its first pose sample on GPS
time are skipped too; a frame whose pose is stale is held (``agent.pose_feed``: no projection,
no handover from it; the engine still steps). Its telemetry's health goes out on
``<A>/telemetry`` about once a second. A stop request (SIGINT/SIGTERM in ``run_agent``) ends
the loop early; the agent still flushes, publishes, writes its summary and leaves the network
cleanly.

A drone that relieves this station (``relieves`` in the swarm file) is not waited for at
start; once its token is seen, the agent hands it the vehicles in view and leaves
(``agent.relief_handoff``, docs/relief.md): it drains, flushes and exits as after its last frame.

A neighbour whose liveliness comes back (a healed link, a neighbour that hung past its
lease) is asked for its buffer again, like at start: the offers it published while the link
was down are not lost. Without GPS time each agent's data clock may be off (``clock_offset_s``
simulates that error); with ``clock_sync`` the agent probes each neighbour's clock every
``clock_probe_s`` (``protocol.clock_offset``) and moves the neighbour's messages onto its own
clock before the engine sees them.

Outputs under ``out_dir``: ``tracks.csv`` (per frame and track: local id, global ID, box,
ground position, speed, heading, moving), ``assignments.jsonl`` (every ID decision) and
``summary.json`` (counters), all tagged with the epoch so restarts append.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from agent.agent_options import AgentOptions
from agent.agent_outputs import AgentOutputs
from agent.agent_stats import STATS_FILE, StatsLog
from agent.bad_messages import BadMessageReport
from agent.frames import Frame, FrameSource
from agent.journal import OutgoingJournal
from agent.relief_handoff import ReliefHandoff, wait_to_join
from agent.pose_feed import PoseFeed, PoseState
from perception.local_stage import LocalStage
from perception.road_regions import road_area, road_regions
from agent.telemetry import TelemetryReader
from handover.camera import NadirCamera, Pose
from handover.drain import drain_times
from handover.engine import HandoverEngine
from handover.messages import (
    Claim, InboxItem, Offer, PeerState, TrackUpdate, Watermark, WireMessage)
from handover.topology import Swarm
from protocol.clock_offset import OffsetEstimator, to_local_time
from protocol.codec import encode
from protocol.errors import EncodeError
from protocol.impaired_bus import ImpairedBus
from protocol.zenoh_bus import ZenohBus

PEER_POLL_S = 0.1  # how often a stop request is checked while waiting for the neighbours
START_POLL_S = 0.02  # how often the start file is looked for
LOGGED_ERRORS = 20  # bad messages logged one by one; the rest are only counted
KEPT_WATERMARK_LAGS = 100_000  # the newest watermark lags kept: a run's worth at 10 Hz
TRACK_SNAPSHOT_S = 0.5  # data s between the journal's track snapshots (what a restart loses)


class AgentProcess:
    def __init__(self, swarm: Swarm, agent_id: str, frames: FrameSource,
                 bus_factory: Callable[[], ZenohBus], *, out_dir: Path, state_dir: Path,
                 telemetry: TelemetryReader | None = None,
                 detect: Callable | None = None, options: AgentOptions | None = None,
                 frame_rate_hz: float | None = None, clock: Callable[[], float] = time.time,
                 log: Callable[[str], None] | None = None) -> None:
        """``detect(image) -> Detections`` for image sources; ``clock``: wall time (unix s)."""
        self.swarm = swarm
        self.agent = agent_id
        self.frames = frames
        self.options = options or AgentOptions()
        self.params = swarm.handover
        self._bus_factory = bus_factory
        self._detect = detect
        self._road_area = road_area(swarm.map) if self.options.roads_only else None
        self._clock = clock
        self._created = clock()
        self._log = log or (lambda line: print(f"{agent_id}: {line}", file=sys.stderr, flush=True))
        self._feed = PoseFeed(telemetry, swarm.agents[agent_id].pose,
                              telemetry_epoch_s=self.options.telemetry_epoch_s,
                              params=self.options.pose, clock=clock, log=self._log)
        self._stage = LocalStage(swarm.agents[agent_id].camera,
                                 frame_rate_hz or frames.frame_rate_hz,
                                 split_tracks=self.params.continues_tracks,
                                 identity=self.params.identity)
        self.journal = OutgoingJournal(state_dir, agent_id, self.params)
        self.engine = HandoverEngine(agent_id, swarm, self.params, epoch=self.journal.epoch,
                                     restored=self.journal.state, journaled=self.journal.tracks,
                                     own_samples=self.journal.own_samples,
                                     offsets=self.journal.offsets)
        self._next_snapshot = -math.inf
        self._stats = StatsLog(out_dir / STATS_FILE, self.options.stats_every_s, clock)
        self._out = AgentOutputs(out_dir, self.journal.epoch)
        self.counts = {"frames": 0, "frames_skipped_late": 0, "frames_bad": 0,
                       "encode_errors": 0, "decode_errors_logged": 0, "assignments": 0,
                       "handovers": 0, "resynced_offers": 0, "republished_offers": 0,
                       "reconnects": 0, "reconnect_resynced_offers": 0, "clock_probes": 0}
        self._seen_down: set[str] = set()  # neighbours whose liveliness went away
        self._relief = ReliefHandoff(agent_id, swarm)
        self._relieved_by: str | None = None  # the relief this agent left its station to
        self._offsets = {peer: OffsetEstimator() for peer in self._neighbours()}
        self._next_probe = -math.inf
        self.max_lag_s = 0.0
        self._watermark_lags: deque[float] = deque(maxlen=KEPT_WATERMARK_LAGS)
        self._start_at = self.options.start_at_unix_s
        self._bad = BadMessageReport(self._log, clock, first_lines=LOGGED_ERRORS)
        self.bus: ZenohBus | None = None

    def _neighbours(self) -> list[str]:
        return sorted({e.source for e in self.swarm.upstream_edges(self.agent)}
                      | {e.target for e in self.swarm.downstream_edges(self.agent)})

    # -- the run ----------------------------------------------------------------------

    def run(self, stop: threading.Event) -> dict:
        wall0 = self._clock()
        self._start_at = wait_to_join(self.options, self._start_at, self._clock, stop)
        self.bus = self._bus_factory()
        self.bus.set_buffer_provider(self.journal.answer)
        try:
            now = self._start(stop)
            now = self._replay(stop, now)
            if self.options.drain and not stop.is_set():
                now = self._drain(stop, now)
            if math.isfinite(now):
                self._publish(self.engine.flush(now))
                self._collect()
            if not stop.is_set():
                stop.wait(self.options.linger_s)
            self._bad.close(self.bus)
            self.counts["decode_errors_logged"] = self._bad.logged
            summary = self._summary(now, self._clock() - wall0)
            self._out.summary(summary)
            self._log(f"done: {summary['frames']} frames, {summary['handovers']} handovers, "
                      f"{summary['bus']['sent']} sent, {summary['bus']['delivered']} received, "
                      f"{summary['bus']['decode_errors']} bad messages, "
                      f"{summary['pending_offers']} offers pending")
            return summary
        finally:
            self.bus.close()
            self.journal.close()
            self._out.close()
            self.frames.close()

    def _start(self, stop: threading.Event) -> float:
        bus = self.bus
        neighbours = bus.config.neighbours - self._relief.awaited_later
        deadline = self._clock() + self.options.peer_wait_s
        while not stop.is_set() and self._clock() < deadline:
            if bus.wait_for_peers(neighbours, PEER_POLL_S):
                break
        if not neighbours <= bus.alive_peers:
            self._log(f"neighbours not up after {self.options.peer_wait_s:g} s: "
                      f"{sorted(neighbours - bus.alive_peers)}; going on")
        for upstream in sorted(bus.config.upstreams & bus.alive_peers):
            self.counts["resynced_offers"] += bus.resync(upstream)
        if self.journal.epoch > 0:
            for peer in sorted(bus.config.downstreams):
                for offer in self.journal.pending(peer):
                    bus.publish(offer)
                    self.counts["republished_offers"] += 1
            self._log(f"restart {self.journal.epoch}: {self.journal.restored} pending offers "
                      f"restored, {len(self.journal.tracks)} tracks journaled, "
                      f"{self.counts['resynced_offers']} resynced from upstream")
        self._feed.check_start()
        now = self._clock()
        self._log(f"ready at {now:.3f} ({now - self._created:.2f} s): neighbours up "
                  f"{sorted(bus.alive_peers)}, {self.counts['resynced_offers']} offers resynced")
        if self.options.start_file is not None:
            self._start_at = self._await_start(self.options.start_file, stop)
        if self.options.clock_sync and self.options.speed is not None:
            bus.serve_clock(self._data_clock)
        return -math.inf

    def _data_clock(self) -> float:
        """This agent's data time now, with its clock error: what its stamps are made of."""
        if self._start_at is None:
            return math.nan  # not started: a probe of it is dropped
        return ((self._clock() - self._start_at) * self.options.speed
                + self.options.clock_offset_s)

    def _await_start(self, path: Path, stop: threading.Event) -> float | None:
        """Say ready, then wait for the launcher's start time in ``path``."""
        (self._out.dir / "ready").write_text(f"{self._clock()!r}\n", encoding="utf-8")
        deadline = self._clock() + self.options.start_wait_s
        while not stop.is_set() and self._clock() < deadline:
            try:
                return float(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):  # not there yet (the launcher renames it in whole)
                stop.wait(START_POLL_S)
        self._log(f"no start time in {path} after {self.options.start_wait_s:g} s; starting now")
        return self._start_at

    def _due(self, t: float) -> float | None:
        """Wall time at which data time ``t`` is processed (None: unpaced)."""
        speed = self.options.speed
        if speed is None:
            return None
        if self._start_at is None:  # no start time given: the first frame is due now
            self._start_at = self._clock() - t / speed
        return self._start_at + t / speed

    def _wait_until(self, due: float | None, stop: threading.Event) -> bool:
        """Sleep until ``due``; False when asked to stop."""
        if due is None:
            return not stop.is_set()
        delay = due - self._clock()
        if delay > 0:
            return not stop.wait(delay)
        self.max_lag_s = max(self.max_lag_s, -delay)
        return not stop.is_set()

    def _replay(self, stop: threading.Event, now: float) -> float:
        for frame in self.frames:
            due = self._due(frame.t)
            if due is not None and due < self._clock() - self.options.max_late_s:
                self.counts["frames_skipped_late"] += 1  # catch up with the present
                continue
            if not self._wait_until(due, stop):
                break
            state, pose = self._feed.pose(frame.t)
            stamp = frame.t + self.options.clock_offset_s  # this drone's stamp of the frame
            self._publish(self._feed.health(self.agent, stamp))
            if state is PoseState.BEFORE:
                continue
            if state is PoseState.STALE:  # hold the tracks: nothing projected, nothing handed
                now = stamp
                self._step(now, [])
                continue
            try:
                detections = self._detections(frame, pose)
            except ValueError as e:  # a frame the camera model cannot take: skipped, counted
                if self.counts["frames_bad"] < LOGGED_ERRORS:
                    self._log(f"frame {frame.index} skipped: {e}")
                self.counts["frames_bad"] += 1
                continue
            now = stamp
            tracks = self._stage.step(now, detections, pose)
            self._step(now, tracks.observations)
            # The frame's own time, not this drone's stamp: tracks.csv is scored on it.
            self._out.tracks(frame.index, frame.t, tracks, self.engine.shown_gid)
            self.counts["frames"] += 1
            if self._relief.incoming is not None and self._relief.done(
                    {self.engine.gid_of(o.local_id) for o in tracks.observations} - {None}, now):
                self._log(self._relief.report())
                self._relieved_by = self._relief.incoming
                break
        return now

    def _drain(self, stop: threading.Event, now: float) -> float:
        if not math.isfinite(now):
            return now
        for t in drain_times(now, self.params):
            if not self._wait_until(self._due(t - self.options.clock_offset_s), stop):
                break
            now = t
            self._step(now, [])
        return now

    # -- one step ----------------------------------------------------------------------

    def _detections(self, frame: Frame, pose: Pose):
        if frame.detections is not None:
            return frame.detections
        import cv2  # images come from OpenCV sources only

        image = frame.image
        camera = self._stage.camera
        # A stream smaller than the calibrated camera (1080p of a 4K camera): boxes to camera px.
        scale = camera.scale_from(image.shape[1], image.shape[0])
        # The frame's GSD from this pose's altitude: the detector scales it to its model's,
        # and looks where the pose puts the roads.
        view = NadirCamera(camera, pose)
        regions = road_regions(self._road_area, view, (image.shape[1], image.shape[0]))
        return self._detect(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), gsd_m_per_px=view.gsd_m * scale,
                            regions=regions).scaled(scale)

    def _step(self, now: float, observations: list) -> None:
        inbox: list[InboxItem] = self.bus.receive(now)
        self._log_errors()
        if self.options.clock_sync:
            inbox = self._on_own_clock(inbox)
        for item in inbox:
            if isinstance(item, PeerState):
                self._peer_changed(item)
                self._relief.peer(item, now)
            elif isinstance(item, Claim):
                self._relief.claimed(item)
            elif isinstance(item, (Watermark, TrackUpdate)):
                self._relief.heard(item.sender, now)
        outbox = self.engine.step(observations, inbox, now)
        # How far the watermark trails the frame: vehicles still waiting for their ID hold it
        # back (max_hold_s at most), and the downstream neighbours wait that much longer.
        self._watermark_lags.extend(now - m.t for m in outbox if isinstance(m, Watermark))
        self._publish(outbox)
        decided = self._collect()
        self.journal.retire(self.engine.take_retired(), now)
        # Also at once when IDs were decided: an entry journaled as waiting whose offer this
        # run claimed would find no offer after a restart.
        if now >= self._next_snapshot or decided:
            self._next_snapshot = now + TRACK_SNAPSHOT_S
            self.journal.snapshot(self.engine.last_seen())
            self.journal.own(self.engine.take_own_samples())
            self.journal.aligned(self.engine.offsets())
        self._stats.step(self, now, len(inbox))

    def _peer_changed(self, state: PeerState) -> None:
        """An upstream back after it went away: ask for what it published meanwhile."""
        if not state.alive:
            self._seen_down.add(state.agent)
        elif state.agent in self._seen_down:
            self._seen_down.discard(state.agent)
            self.counts["reconnects"] += 1
            if state.agent in self.bus.config.upstreams:
                got = self.bus.resync(state.agent)
                self.counts["reconnect_resynced_offers"] += got
                self._log(f"{state.agent} is back: {got} offers resynced")

    def _on_own_clock(self, inbox: list[InboxItem]) -> list[InboxItem]:
        """Probe the neighbours' clocks now and then; their messages on this agent's clock."""
        bus, wall = self.bus, self._clock()
        for peer, t_sent, t_peer, t_back in bus.take_clock_probes():
            self._offsets[peer].add(t_sent, t_peer, t_back)
        if wall >= self._next_probe:
            self._next_probe = wall + self.options.clock_probe_s
            for peer in sorted(self._offsets.keys() & bus.alive_peers):
                bus.probe_clock(peer, self._data_clock)
                self.counts["clock_probes"] += 1
        return [item if isinstance(item, PeerState) or item.sender not in self._offsets
                else to_local_time(item, self._offsets[item.sender].offset_s) for item in inbox]

    def _publish(self, outbox: list[WireMessage]) -> None:
        for msg in outbox:
            try:
                encode(msg)  # never journal what peers would refuse
            except EncodeError as exc:
                self.counts["encode_errors"] += 1
                self._log(f"not sent: {exc}")
                continue
            if isinstance(msg, Offer):
                self.journal.record(msg)
            self.bus.publish(msg)

    def _collect(self) -> int:
        """Write the engine's new assignments; returns how many there were."""
        taken = self.engine.take_assignments()
        for a in taken:
            self._out.assignment(a)
            self.counts["assignments"] += 1
            self.counts["handovers"] += a.upstream is not None
        return len(taken)

    def _log_errors(self) -> None:
        self._bad.poll(self.bus)
        self.counts["decode_errors_logged"] = self._bad.logged

    def _summary(self, now: float, wall_s: float) -> dict:
        bus = self.bus
        return {
            "agent": self.agent, "epoch": self.journal.epoch, **self.counts, **self._feed.counts,
            "bad_frames": getattr(self.frames, "bad_frames", 0),
            "bad_det_lines": getattr(self.frames, "bad_lines", 0),
            "last_data_t": now if math.isfinite(now) else None,
            "wall_s": round(wall_s, 3), "max_lag_s": round(self.max_lag_s, 4),
            "bus": asdict(bus.stats), "bad_messages": self._bad.counts(bus),
            "one_hop_ms": _quantiles_ms(bus.one_hop_latencies_s()),
            "watermark_lag_ms": _quantiles_ms(list(self._watermark_lags)),
            "impaired": {"duplicated": bus.duplicated, "reordered": bus.reordered}
            if isinstance(bus, ImpairedBus) else None,
            "clock_offsets_s": {p: {"offset": round(e.offset_s, 6), "samples": e.samples,
                                    "error_bound": round(e.error_bound_s, 6)}
                                for p, e in self._offsets.items() if e.samples},
            "claims_unknown": self.engine.claims_unknown,
            "offers_lost": sum(v.offers_lost for v in self.engine.upstreams.values()),
            "pending_offers": self.journal.pending_count,
            "restored_offers": self.journal.restored,
            "journal_bad_lines": self.journal.bad_lines,
            "journaled_tracks": len(self.journal.tracks), "taken_back": self.engine.taken_back,
            "telemetry": self._feed.summary() or None,
            "relieved_by": self._relieved_by,
        }


def _quantiles_ms(seconds: list[float]) -> dict | None:
    """p50, p99 and max (ms) of latencies, with their count; None when there are none."""
    if not seconds:
        return None
    ordered = sorted(seconds)

    def at(q: float) -> float:
        return round(1e3 * ordered[min(len(ordered) - 1, int(q * len(ordered)))], 4)

    return {"n": len(ordered), "p50": at(0.5), "p99": at(0.99), "max": at(1.0)}

