"""The journal of an agent's outgoing state and tracks: a restarted agent loses no pending
offer, and takes its vehicles back.

The engine decides what is pending; the journal only persists it, in an append-only JSON-lines
file under the agent's state folder. Every offer is written (and flushed to the OS, so a kill -9
cannot lose it) before it is published; every offer the engine retires (claimed or expired,
``HandoverEngine.take_retired``) is written when the engine says so; the last sighting of every
track with an ID (``HandoverEngine.last_seen``) is written as a snapshot now and then (the
agent's ``TRACK_SNAPSHOT_S``), each replacing the one before. Lines, offers in wire-map form
(``protocol.codec.to_wire``)::

    {"start": 2}                         the agent's start number (its engine epoch)
    {"seq": {"uav2": 41}}                last sequence number used per downstream neighbour
    {"offer": {...wire map...}}          an offer as published
    {"retired": {"to": "uav2", "gid": "uav1-7"}}   uav1-7 is no longer pending for uav2
    {"tracks": [["uav1-9", t, x, y, speed, heading, zone, null], ...]}   the latest snapshot
                                         (a track still waiting for its ID: null, then its
                                         entry, ``ENTRY_FIELDS``, in place of null)
    {"own": [[t, key, x, y, heading], ...]}   samples of the drone's own pose correction
                                         (``HandoverEngine.take_own_samples``), the local id
                                         made a key no later run's ids meet (``_own_key``)
    {"aligned": {"uav1": [ds, a, b, s0, inliers, vehicles]}}   each upstream's latest
                                         alignment (``handover.alignment.Offset``), when it
                                         changed

On open the file is replayed and compacted to the pending offers and the latest snapshot, and
it is compacted again whenever ``compact_bytes`` were appended since: its size does not grow
with the run's length. The journal then:
- gives the next start number (``epoch``), the previous run's outgoing state (``state``:
  sequence numbers and pending offers), its tracks (``tracks``) and the samples its own pose
  correction learnt from over the last ``road_calibration.WINDOW_S`` (``own_samples``) and
  its upstreams' alignments (``offsets``), for ``HandoverEngine(epoch=..., restored=...,
  journaled=..., own_samples=..., offsets=...)``;
- answers resync queries with ``answer(peer)`` (thread-safe: Zenoh's threads call it): the
  pending offers to ``peer``, then a ``ResyncFloor`` with the last sequence number used for it,
  both read under one lock, so the floor never covers an offer that is pending and not in the
  answer.

A line that does not parse (a torn write) is skipped and counted in ``bad_lines``.
"""

from __future__ import annotations

import json
import math
import os
import threading
from collections import OrderedDict
from dataclasses import astuple
from pathlib import Path

from handover.alignment import Offset
from handover.pending_entry import PendingEntry
from handover.identity import LastSeen
from handover.road_calibration import WINDOW_S as OWN_WINDOW_S, Sample
from handover.messages import Offer, ResyncFloor
from handover.outgoing import OutgoingState
from handover.params import HandoverParams
from protocol.codec import DecodeError, from_wire, to_wire

JOURNAL_FILE = "outgoing.jsonl"
COMPACT_BYTES = 1 << 20  # appended since the last compaction: then the file is rewritten
OWN_KEY_STRIDE = 1_000_000  # local ids below this in every run (the fleet's EPOCH_TRACK_STRIDE)


class OutgoingJournal:
    def __init__(self, state_dir: str | Path, agent: str, params: HandoverParams, *,
                 compact_bytes: int = COMPACT_BYTES, fsync: bool = False) -> None:
        """``compact_bytes``: rewrite the file once this much was appended (bounded size).
        ``fsync``: also force every line to disk (power loss, not only a crash)."""
        self.path = Path(state_dir) / JOURNAL_FILE
        self.agent = agent
        self._params = params
        self._compact_bytes = compact_bytes
        self._fsync = fsync
        self._lock = threading.Lock()
        self._pending: dict[str, OrderedDict[str, list[Offer]]] = {}
        self._last_seq: dict[str, int] = {}
        self._tracks: list[list] = []  # the latest snapshot's rows, as written
        self._last_seen: list[LastSeen] = []  # ... and as read
        self._own: list[Sample] = []  # own-correction samples, keyed, oldest first
        self._offsets: dict[str, Offset] = {}  # the latest alignment of each upstream
        self.compactions = 0  # since this open, the one at open included
        self._now = 0.0  # the newest data time this journal was told (s), for floors
        self.bad_lines = 0
        self.epoch = self._replay()
        self.state = OutgoingState(dict(self._last_seq), tuple(
            o for offers in self._pending.values() for samples in offers.values() for o in samples))
        self.restored = sum(len(offers) for offers in self._pending.values())  # (peer, gid)
        self.tracks = tuple(self._last_seen)
        self._prune_own()
        self.own_samples = tuple(self._own)
        self.offsets = dict(self._offsets)
        self._appended = 0  # bytes since the last compaction
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self._compact()

    # -- replay and compaction ----------------------------------------------------------

    def _replay(self) -> int:
        """Load the file; return this start's number (0 for the first)."""
        if not self.path.exists():
            return 0
        starts = 0
        with open(self.path, encoding="utf-8", errors="replace") as f:
            for line in f:
                try:
                    record = json.loads(line)
                    if "start" in record:
                        starts = max(starts, int(record["start"]) + 1)
                    elif "seq" in record:
                        for peer, seq in record["seq"].items():
                            self._note_seq(str(peer), int(seq))
                    elif "offer" in record:
                        self._add(self._offer(record["offer"]))
                    elif "retired" in record:
                        self._drop(str(record["retired"]["to"]), str(record["retired"]["gid"]))
                    elif "tracks" in record:
                        self._last_seen = [_parse_track(row) for row in record["tracks"]]
                        self._tracks = record["tracks"]
                    elif "own" in record:
                        self._own += [_parse_own(row) for row in record["own"]]
                    elif "aligned" in record:
                        self._offsets = {str(u): _parse_offset(row)
                                         for u, row in record["aligned"].items()}
                    else:
                        self.bad_lines += 1
                except (ValueError, TypeError, KeyError, AttributeError, DecodeError):
                    self.bad_lines += 1
        return starts

    def _offer(self, wire: object) -> Offer:
        offer = from_wire(wire)
        if not isinstance(offer, Offer) or offer.sender != self.agent:
            raise ValueError(f"not an offer of {self.agent!r}: {offer!r}")
        return offer

    def _compact(self):
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(json.dumps({"start": self.epoch}) + "\n")
            f.write(json.dumps({"seq": self._last_seq}) + "\n")
            for offers in self._pending.values():
                for samples in offers.values():
                    f.writelines(json.dumps({"offer": to_wire(o)}) + "\n" for o in samples)
            if self._tracks:
                f.write(json.dumps({"tracks": self._tracks}) + "\n")
            self._prune_own()
            if self._own:
                f.write(json.dumps({"own": self._own}) + "\n")
            if self._offsets:
                f.write(json.dumps({"aligned": _offset_rows(self._offsets)}) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self._appended = 0
        self.compactions += 1
        return open(self.path, "a", encoding="utf-8")  # kept open for appends

    # -- state --------------------------------------------------------------------------

    def _note_seq(self, peer: str, seq: int) -> None:
        self._last_seq[peer] = max(self._last_seq.get(peer, 0), seq)

    def _add(self, offer: Offer) -> None:
        self._note_seq(offer.receiver, offer.seq)
        self._now = max(self._now, offer.t)
        offers = self._pending.setdefault(offer.receiver, OrderedDict())
        offers.setdefault(offer.gid, []).append(offer)
        del offers[offer.gid][: -self._params.max_samples_per_offer]
        while len(offers) > self._params.max_offers_per_upstream:
            offers.popitem(last=False)  # bounded like the receiver's copy: the oldest goes

    def _drop(self, peer: str, gid: str) -> None:
        self._pending.get(peer, {}).pop(gid, None)

    def _prune_own(self) -> None:
        """Only the samples an estimate still looks at (bounded size)."""
        if self._own:
            newest = max(row[0] for row in self._own)
            self._own = [row for row in self._own if row[0] >= newest - OWN_WINDOW_S]

    def _own_key(self, local_id: int) -> int:
        """A key for a local id of this run: negative, apart for every run (a later run's
        own ids are positive, and its samples of this run's vehicles stay apart)."""
        return -1 - (self.epoch * OWN_KEY_STRIDE + local_id)

    def _pending_to(self, peer: str) -> list[Offer]:
        return [o for samples in self._pending.get(peer, {}).values() for o in samples]

    def _append(self, record: dict) -> None:
        line = json.dumps(record) + "\n"
        self._file.write(line)
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._appended += len(line)
        if self._appended >= self._compact_bytes:
            self._file.close()
            self._file = self._compact()

    # -- the agent loop's calls ---------------------------------------------------------

    def record(self, offer: Offer) -> None:
        """Write ``offer`` ahead of its publication."""
        with self._lock:
            self._add(offer)
            self._append({"offer": to_wire(offer)})

    def retire(self, retired: list[tuple[str, str]], now: float) -> None:
        """The engine's ``(peer, gid)`` offers no longer pending at data time ``now`` (s)."""
        with self._lock:
            self._now = max(self._now, now)
            for peer, gid in retired:
                if gid in self._pending.get(peer, {}):
                    self._drop(peer, gid)
                    self._append({"retired": {"to": peer, "gid": gid}})

    def snapshot(self, tracks: list[LastSeen]) -> None:
        """The last sightings of the tracks with an ID now; replaces the previous snapshot."""
        with self._lock:
            self._tracks = [_track_row(j) for j in tracks]
            self._append({"tracks": self._tracks})

    def own(self, samples: list[Sample]) -> None:
        """Samples of the engine's own pose correction (``take_own_samples``), as taken."""
        if not samples:
            return
        with self._lock:
            rows = [(t, self._own_key(int(i)), x, y, h) for t, i, x, y, h in samples]
            self._own += rows
            self._append({"own": rows})

    def aligned(self, offsets: dict[str, Offset]) -> None:
        """The engine's alignments (``HandoverEngine.offsets``), written when they changed."""
        if offsets == self._offsets:
            return
        with self._lock:
            self._offsets = dict(offsets)
            self._append({"aligned": _offset_rows(offsets)})

    def pending(self, peer: str) -> list[Offer]:
        """Every sample of the offers to ``peer`` that were not claimed or expired."""
        with self._lock:
            return self._pending_to(peer)

    def answer(self, peer: str) -> list[Offer | ResyncFloor]:
        """A resync's answer to ``peer``: ``pending(peer)``, then the floor that closes it."""
        with self._lock:
            return [*self._pending_to(peer),
                    ResyncFloor(self.agent, peer, self._now, self._last_seq.get(peer, 0))]

    @property
    def pending_count(self) -> int:
        with self._lock:
            return sum(len(v) for v in self._pending.values())

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()



# A journaled entry's row (``PendingEntry`` less its id).
ENTRY_FIELDS = ("t", "s", "d", "y_rel", "segment", "upstreams", "x", "y", "narrowed", "zone",
                "heading", "speed", "frames")


def _track_row(j: LastSeen) -> list:
    entry = None if j.entry is None else list(astuple(j.entry)[1:])  # JSON: tuples as lists
    return [j.gid, j.t, j.x, j.y, j.speed, j.heading, j.zone, entry]


def _parse_track(row: object) -> LastSeen:
    """A snapshot row checked (ValueError or TypeError if it is not one)."""
    gid, t, x, y, speed, heading, zone, entry = row
    values = [float(v) for v in (t, x, y, speed, heading)]
    if not (all(map(math.isfinite, values)) and isinstance(zone, str)
            and (isinstance(gid, str) or gid is None and entry is not None)):
        raise ValueError(f"not a journaled track: {row!r}")
    return LastSeen(gid, *values, zone, None if entry is None else _parse_entry(entry))


def _parse_own(row: object) -> Sample:
    """An own-correction sample checked (ValueError or TypeError if it is not one)."""
    t, key, x, y, heading = row
    values = [float(v) for v in (t, x, y, heading)]
    if not (all(map(math.isfinite, values)) and isinstance(key, int) and key < 0):
        raise ValueError(f"not an own-correction sample: {row!r}")
    return values[0], key, *values[1:]


def _offset_rows(offsets: dict[str, Offset]) -> dict[str, list]:
    return {u: list(astuple(o)) for u, o in sorted(offsets.items())}


def _parse_offset(row: object) -> Offset:
    """An alignment row checked (ValueError or TypeError if it is not one)."""
    ds, a, b, s0, inliers, vehicles = row
    values = [float(v) for v in (ds, a, b, s0)]
    if not (all(map(math.isfinite, values)) and isinstance(inliers, int)
            and isinstance(vehicles, int)):
        raise ValueError(f"not an alignment: {row!r}")
    return Offset(*values, inliers, vehicles)


def _parse_entry(row: list) -> PendingEntry:
    if isinstance(row, list) and len(row) == len(ENTRY_FIELDS) - 1:
        row = [*row, 1]  # written before an entry's settling frames were kept
    fields = dict(zip(ENTRY_FIELDS, row, strict=True))
    upstreams = fields.pop("upstreams")
    if not (isinstance(upstreams, list) and all(isinstance(u, str) for u in upstreams)
            and isinstance(fields["narrowed"], bool)
            and isinstance(fields["frames"], int) and fields["frames"] >= 1
            and (fields["zone"] is None or isinstance(fields["zone"], str))):
        raise ValueError(f"not a journaled entry: {row!r}")
    numbers = {k: float(fields[k]) for k in ("t", "s", "d", "y_rel", "x", "y")}
    optional = {k: None if fields[k] is None else float(fields[k]) for k in ("heading", "speed")}
    given = [*numbers.values(), *(v for v in optional.values() if v is not None)]
    if not all(map(math.isfinite, given)):
        raise ValueError(f"not a journaled entry: {row!r}")
    return PendingEntry(0, segment=int(fields["segment"]), upstreams=tuple(upstreams),
                        narrowed=fields["narrowed"], zone=fields["zone"], **numbers, **optional,
                        frames=fields["frames"])
