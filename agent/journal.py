"""The journal of an agent's outgoing state: a restarted agent loses no pending offer.

The engine decides what is pending; the journal only persists it, in an append-only JSON-lines
file under the agent's state folder. Every offer is written (and flushed to the OS, so a kill -9
cannot lose it) before it is published; every offer the engine retires (claimed or expired,
``HandoverEngine.take_retired``) is written when the engine says so. Lines, in wire-map form
(``protocol.codec.to_wire``)::

    {"start": 2}                         the agent's start number (its engine epoch)
    {"seq": {"uav2": 41}}                last sequence number used per downstream neighbour
    {"offer": {...wire map...}}          an offer as published
    {"retired": {"to": "uav2", "gid": "uav1-7"}}   uav1-7 is no longer pending for uav2

On open the file is replayed and compacted to the pending offers. The journal then:
- gives the next start number (``epoch``) and the previous run's outgoing state (``state``:
  sequence numbers and pending offers), both for ``HandoverEngine(epoch=..., restored=...)``;
- answers resync queries with ``answer(peer)`` (thread-safe: Zenoh's threads call it): the
  pending offers to ``peer``, then a ``ResyncFloor`` with the last sequence number used for it,
  both read under one lock, so the floor never covers an offer that is pending and not in the
  answer.

A line that does not parse (a torn write) is skipped and counted in ``bad_lines``.
"""

from __future__ import annotations

import json
import os
import threading
from collections import OrderedDict
from pathlib import Path

from handover.messages import Offer, ResyncFloor
from handover.outgoing import OutgoingState
from handover.params import HandoverParams
from protocol.codec import DecodeError, from_wire, to_wire

JOURNAL_FILE = "outgoing.jsonl"


class OutgoingJournal:
    def __init__(self, state_dir: str | Path, agent: str, params: HandoverParams, *,
                 compact_every_lines: int = 20_000, fsync: bool = False) -> None:
        """``compact_every_lines``: rewrite the file after this many appends (bounded size).
        ``fsync``: also force every line to disk (power loss, not only a crash)."""
        self.path = Path(state_dir) / JOURNAL_FILE
        self.agent = agent
        self._params = params
        self._compact_every = compact_every_lines
        self._fsync = fsync
        self._lock = threading.Lock()
        self._pending: dict[str, OrderedDict[str, list[Offer]]] = {}
        self._last_seq: dict[str, int] = {}
        self._now = 0.0  # the newest data time this journal was told (s), for floors
        self.bad_lines = 0
        self.epoch = self._replay()
        self.state = OutgoingState(dict(self._last_seq), tuple(
            o for offers in self._pending.values() for samples in offers.values() for o in samples))
        self.restored = sum(len(offers) for offers in self._pending.values())  # (peer, gid)
        self._appended = 0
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
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self._appended = 0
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

    def _pending_to(self, peer: str) -> list[Offer]:
        return [o for samples in self._pending.get(peer, {}).values() for o in samples]

    def _append(self, record: dict) -> None:
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._appended += 1
        if self._appended >= self._compact_every:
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
