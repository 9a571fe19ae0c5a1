"""Bad input, measured: seeded mutation of valid samples against every reader of outside data.

    python -m bench.fuzz --inputs 1000000 --seed 1            # the README's run
    python -m bench.fuzz --inputs 20000 --targets codec,inbox  # a quick one
    python -m bench.fuzz --replay codec:1234 --seed 1          # one input again, with traceback

Targets, each with the one error type it documents (anything else raised is a crash):

    codec       protocol.codec.decode(bytes)                          DecodeError
    inbox       protocol.inbox.ReceiveInbox -> HandoverEngine.step     (counts; nothing raises)
    swarm-file  agent.config (mapping and TOML text)                   ConfigError
    mot-det     sim_fleet.motformat.read_mot, agent.frames.DetectionReplay
                                                                  MotFormatError, FrameSourceError
    trajectory  sim_fleet.trajectories.read_trajectory_csv            TrajectoryFormatError
    mavlink     agent.telemetry.TelemetryReader on a .tlog            (counts; nothing raises)
    mavlink-udp agent.telemetry.TelemetryReader on udpin: datagrams   (counts; nothing raises)

Input ``i`` of target ``T`` comes from ``random.Random(f"{seed}:{T}:{i}")``, so any input can
be made again alone (``--replay``). Each input is a valid sample (a wire message, the swarm
file of deploy/, a det file, ...) then, mostly, 1-4 mutations: bit flips, byte overwrites,
truncation, insertions and deletions, type swaps, huge/NaN/negative/empty values, wrong or
missing keys, random bytes. A rejection must be one line of at most ``MAX_MESSAGE_CHARS``;
a longer or multi-line one is counted as ``unclear``. For the inbox, every payload offered
must end in exactly one counter (delivered, decode_errors, rate_limited, dropped); a
mismatch is a crash. Prints one table per target: inputs, accepted, rejected by reason class,
crashes (by exception and where), inputs/s.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import random
import re
import socket
import struct
import sys
import tempfile
import time
import tomllib
import traceback
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np

from agent.config import ConfigError, load_swarm_file, swarm_from_mapping
from agent.frames import DetectionReplay, FrameSourceError
from agent.telemetry import ReaderParams, TelemetryReader, mavlink2
from handover.engine import HandoverEngine
from handover.messages import (
    Claim,
    Offer,
    PeerState,
    ResyncFloor,
    TrackState,
    TrackUpdate,
    Watermark,
)
from handover.params import HandoverParams
from protocol.codec import decode, encode
from protocol.errors import DecodeError
from protocol.inbox import ReceiveInbox
from protocol.keys import buffer_key, claims_key, offers_key, tracks_key, watermark_key
from protocol.network import NetworkParams
from sim_fleet.motformat import MotFormatError, MotTable, read_mot, write_mot
from sim_fleet.trajectories import (
    TrajectoryFormatError,
    TrajectoryTable,
    read_trajectory_csv,
    write_trajectory_csv,
)

ROOT = Path(__file__).resolve().parents[1]
SWARM_FILE = ROOT / "deploy" / "swarm-3.toml"
MAX_MESSAGE_CHARS = 400
INBOX_BATCH = 64  # payloads offered between two loop steps
# Weight of each target's inputs relative to --inputs: the file targets are slower per input.
WEIGHTS = {"codec": 1.0, "inbox": 1.0, "swarm-file": 0.02, "mot-det": 0.02,
           "trajectory": 0.02, "mavlink": 0.02, "mavlink-udp": 0.01}

# -- mutation ---------------------------------------------------------------------------------

INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0xC0, 0xC1, 0xC2, 0xC3, 0xCA, 0xCB, 0xCF,
                     0xD3, 0xD9, 0xDB, 0xDC, 0xDD, 0xDE, 0xDF, 0x90, 0x80, 0xFE, 0xFD)
INTERESTING_VALUES = (None, True, False, 0, -1, 1, 2**31, 2**63 - 1, 2**63, 2**64 - 1, -2**63,
                      1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf, -0.0, 0.5, "", "x",
                      "uav1", "uav2", "ü", "a" * 65, "a/b", "*", "$", b"\x00\xff", [], {},
                      [1, 2], {"a": 1}, [[[[[]]]]], "1e400", "nan", "-1", "0x10")
INTERESTING_TEXT = ("", "nan", "NaN", "inf", "-inf", "1e400", "-1e400", "-1", "0", "1e308",
                    "9223372036854775808", "-9223372036854775809", "1.5", "x", "\x00", "ü",
                    " ", ",", "\"", "#", "[", "]", "=", "{", "}", "\n", "\\", "\ud800"[:0] + "é")


def _interesting(rng: random.Random) -> object:
    """One of INTERESTING_VALUES, copied: a mutation must not change the shared pool (the
    inputs would then depend on the ones before them and --replay would not find them)."""
    return copy.deepcopy(rng.choice(INTERESTING_VALUES))


def mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    """1-4 byte-level mutations of ``data``."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(9)
        n = len(buf)
        if op == 0 and n:
            i = rng.randrange(n)
            buf[i] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            buf[rng.randrange(n)] = rng.choice(INTERESTING_BYTES)
        elif op == 2 and n:
            buf[rng.randrange(n)] = rng.randrange(256)
        elif op == 3:
            del buf[rng.randrange(n + 1):]
        elif op == 4 and n:
            i = rng.randrange(n)
            del buf[i:i + rng.randint(1, 16)]
        elif op == 5:
            i = rng.randrange(n + 1)
            buf[i:i] = rng.randbytes(rng.randint(1, 16))
        elif op == 6 and n:
            i = rng.randrange(n)
            buf[i:i] = buf[i:i + rng.randint(1, 64)]
        elif op == 7:
            buf += rng.randbytes(rng.randint(1, 8))
        else:
            buf = bytearray(rng.randbytes(rng.randint(0, 64)))
    return bytes(buf)


def _nodes(obj: object, path: tuple = ()) -> list[tuple]:
    """Paths to every container element of a nest of dicts and lists."""
    out = [path]
    if isinstance(obj, dict):
        for key, value in obj.items():
            out += _nodes(value, (*path, key))
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            out += _nodes(value, (*path, i))
    return out


def _swap_type(rng: random.Random, value: object) -> object:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float):
        return rng.choice([str(value), [value], {"v": value}, float(value) * 1e300])
    if isinstance(value, str):
        return rng.choice([len(value), value.encode(), [value], value * 100])
    if isinstance(value, list):
        return rng.choice([{str(i): v for i, v in enumerate(value)}, tuple(value) and None, ""])
    if isinstance(value, dict):
        return rng.choice([list(value.values()), list(value), 0])
    return _interesting(rng)


def mutate_obj(rng: random.Random, obj: object) -> object:
    """1-3 structural mutations of a nest of dicts and lists (a copy)."""
    obj = copy.deepcopy(obj)
    for _ in range(rng.randint(1, 3)):
        path = rng.choice(_nodes(obj))
        if not path:
            obj = rng.choice([_swap_type(rng, obj), obj])
            continue
        parent = obj
        for step in path[:-1]:
            parent = parent[step]
        last = path[-1]
        op = rng.randrange(6)
        if op == 0:
            parent[last] = _interesting(rng)
        elif op == 1:
            parent[last] = _swap_type(rng, parent[last])
        elif op == 2 and isinstance(parent, dict):
            del parent[last]
        elif op == 3 and isinstance(parent, dict):
            value = parent.pop(last)
            new = rng.choice([last + "_", last[:-1], last.upper(), "", "unknown", 7])
            parent[new if new not in parent else f"{new}x"] = value
        elif op == 4 and isinstance(parent, list):
            parent.insert(rng.randrange(len(parent) + 1), copy.deepcopy(parent[last]))
        elif op == 5 and isinstance(parent, list):
            del parent[last]
        else:
            value = parent[last]
            if isinstance(value, int | float) and not isinstance(value, bool):
                parent[last] = rng.choice([-value, value * 1e6, value + 1e-9, math.nan])
            else:
                parent[last] = _interesting(rng)
    return obj


def mutate_text_lines(rng: random.Random, text: str, sep: str = ",") -> str:
    """Field-level mutations of delimited text: a field replaced, dropped or added, a line
    duplicated, dropped or cut."""
    lines = text.split("\n")
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(lines))
        fields = lines[i].split(sep)
        op = rng.randrange(6)
        if op == 0:
            fields[rng.randrange(len(fields))] = rng.choice(INTERESTING_TEXT)
        elif op == 1 and len(fields) > 1:
            del fields[rng.randrange(len(fields))]
        elif op == 2:
            fields.insert(rng.randrange(len(fields) + 1), rng.choice(INTERESTING_TEXT))
        elif op == 3:
            lines.insert(i, lines[i])
        elif op == 4:
            del lines[i]
            if not lines:
                lines = [""]
            continue
        else:
            lines[i] = lines[i][:rng.randrange(len(lines[i]) + 1)]
            continue
        lines[i] = sep.join(fields)
    return "\n".join(lines)


# -- the tally ----------------------------------------------------------------------------------


class Tally:
    def __init__(self, name: str) -> None:
        self.name = name
        self.inputs = 0
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.unclear: Counter[str] = Counter()
        self.crashes: Counter[str] = Counter()
        self.first_crash: dict[str, int] = {}
        self.examples: dict[str, str] = {}
        self.unclear_examples: dict[str, str] = {}
        self.seconds = 0.0

    def reject(self, reason: str, message: str) -> None:
        self.rejected[reason] += 1
        self.examples.setdefault(reason, message)
        if "\n" in message or len(message) > MAX_MESSAGE_CHARS or not message.strip():
            self.unclear[reason] += 1
            self.unclear_examples.setdefault(reason, message)

    def counted(self, reason: str, count: int) -> None:
        """Rejections a reader counts and skips without a message (bad det lines, packets)."""
        self.rejected[reason] += count

    def crash(self, index: int, exc: BaseException) -> None:
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{type(exc).__name__} at {Path(frame.filename).name}:{frame.lineno}"
        self.crashes[where] += 1
        self.first_crash.setdefault(where, index)

    def print(self, examples: bool = False) -> None:
        rate = self.inputs / self.seconds if self.seconds else 0.0
        print(f"\n{self.name}: {self.inputs} inputs, {self.accepted} accepted, "
              f"{sum(self.rejected.values())} rejected, {sum(self.crashes.values())} crashes, "
              f"{rate:,.0f} inputs/s")
        print("| reason | count | unclear messages |\n| --- | --- | --- |")
        for reason, count in self.rejected.most_common():
            shown = self.unclear[reason] if reason in self.examples else "(counted)"
            print(f"| {reason} | {count} | {shown} |")
            if examples and reason in self.examples:
                print(f"|   e.g. {self.examples[reason][:200]} | | |")
            if examples and reason in self.unclear_examples:
                print(f"|   unclear: {self.unclear_examples[reason][:600]!r} | | |")
        for where, count in self.crashes.most_common():
            print(f"| CRASH {where} (first: input {self.first_crash[where]}) | {count} | |")


def classify(message: str, patterns: tuple[tuple[str, str], ...]) -> str:
    for pattern, reason in patterns:
        if re.search(pattern, message):
            return reason
    return "other"


# -- wire messages ----------------------------------------------------------------------------

AGENTS = ("uav1", "uav2", "uav3")
CODEC_REASONS = (
    (r"over MAX_PAYLOAD_BYTES|over max_payload_bytes", "oversized"),
    (r"truncated msgpack|malformed msgpack|trailing bytes|payload must be bytes", "not msgpack"),
    (r"message must be a map|message\.k must be", "not a message"),
    (r"schema version", "wrong version"),
    (r"missing field", "missing field"),
    (r"chars of \[", "bad id"),
    (r"must be finite|must be a number|an int in|must be a bool|t0 must be", "bad value"),
    (r"must be an array|must be a map|a map of at most|key must be an id|array of at most",
     "bad shape"),
    (r"must differ from sender", "bad receiver"),
    (r"on key|key ", "key mismatch"),
)


def valid_message(rng: random.Random) -> Offer | Claim | Watermark | TrackUpdate | ResyncFloor:
    sender, receiver = rng.sample(AGENTS, 2)
    t = rng.uniform(0, 600)
    kind = rng.randrange(5)
    if kind == 0:
        return Offer(sender, receiver, rng.randint(1, 10_000), f"{sender}-{rng.randint(1, 999)}",
                     rng.choice(("eastbound", "westbound")), t - rng.uniform(0, 5), t,
                     rng.uniform(0, 500), rng.uniform(-1, 1), rng.uniform(0, 40),
                     rng.uniform(-math.pi, math.pi))
    if kind == 1:
        return Claim(sender, receiver, f"{receiver}-{rng.randint(1, 999)}", t,
                     rng.randint(0, 10_000))
    if kind == 2:
        return Watermark(sender, t, {peer: rng.randint(0, 10_000) for peer in AGENTS
                                     if peer != sender and rng.random() < 0.7})
    if kind == 3:
        return ResyncFloor(sender, receiver, t, rng.randint(0, 10_000))
    tracks = tuple(TrackState(rng.randint(0, 999), rng.choice((None, f"{sender}-{i}")),
                              rng.uniform(0, 500), rng.uniform(-7, 7), rng.uniform(0, 40),
                              rng.uniform(-math.pi, math.pi), rng.random() < 0.8)
                   for i in range(rng.randint(0, 8)))
    return TrackUpdate(sender, t, tracks)


def fuzzed_payload(rng: random.Random) -> bytes:
    """A wire payload: valid, mutated as a map, mutated as bytes, or random."""
    msg = valid_message(rng)
    roll = rng.random()
    if roll < 0.2:
        return encode(msg)
    if roll < 0.6:
        wire = msgpack.unpackb(encode(msg), raw=False)
        for _ in range(3):  # a mutation msgpack cannot pack (an int over 64 bits) is redrawn
            try:
                return msgpack.packb(mutate_obj(rng, wire), use_bin_type=True)
            except (OverflowError, TypeError, ValueError):
                continue
        return encode(msg)
    if roll < 0.97:
        return mutate_bytes(rng, encode(msg))
    return rng.randbytes(rng.choice((0, 1, 8, 64, 1024, 70_000)))


def codec_target() -> Callable[[random.Random, Tally], None]:
    def one(rng: random.Random, tally: Tally) -> None:
        try:
            decode(fuzzed_payload(rng))
        except DecodeError as exc:
            tally.reject(classify(str(exc), CODEC_REASONS), str(exc))
            return
        tally.accepted += 1
    return one


def inbox_target() -> Callable[[random.Random, Tally], None]:
    """Payloads on (mostly) the right keys into the inbox of uav2, then its engine's step."""
    swarm = load_swarm_file(SWARM_FILE)
    me = "uav2"
    params = NetworkParams(inbox_capacity=48, sender_rate_msgs_per_s=100.0, sender_burst_msgs=20)
    state = {"now": 0.0, "batch": 0, "offered": 0}
    clock = [0.0]
    inbox = ReceiveInbox(swarm.name, params, frozenset({"uav1", "uav3"}), lambda: clock[0])
    engine = HandoverEngine(me, swarm, HandoverParams.from_mapping(swarm.handover_params))
    seen = Counter()

    def key_for(rng: random.Random, payload: bytes) -> str:
        try:
            msg = msgpack.unpackb(payload, raw=False)
            sender, kind, to = msg.get("from"), msg.get("k"), msg.get("to")
        except Exception:  # noqa: BLE001 (any junk: pick a plausible key)
            sender, kind, to = None, None, None
        sender = sender if isinstance(sender, str) and rng.random() < 0.9 else rng.choice(AGENTS)
        to = to if isinstance(to, str) and rng.random() < 0.9 else me
        name = swarm.name if rng.random() < 0.97 else "other"
        try:
            if kind == "floor" or kind == "offer" and rng.random() < 0.1:  # a resync's answer
                return buffer_key(name, sender, to)
            if kind == "offer":
                return offers_key(name, sender, to)
            if kind == "claim":
                return claims_key(name, sender, to)
            if kind == "watermark":
                return watermark_key(name, sender)
            return tracks_key(name, sender)
        except ValueError:
            return f"skyrelay/{name}/{sender}/tracks".replace("//", "/x/")

    def one(rng: random.Random, tally: Tally) -> None:
        payload = fuzzed_payload(rng)
        inbox.accept(key_for(rng, payload), payload)
        clock[0] += rng.expovariate(400.0)  # faster than the senders' 100/s budget, at times
        state["offered"] += 1
        if rng.random() < 0.01:
            inbox.push_event(PeerState(rng.choice(("uav1", "uav3")), rng.random() < 0.5))
        state["batch"] += 1
        if state["batch"] == INBOX_BATCH:
            step(tally)

    def step(tally: Tally) -> None:
        """One loop step: decode what is queued, feed the engine, check the counters."""
        state["batch"] = 0
        items = inbox.decoded(me)
        errors = inbox.take_errors()  # at most one batch: all of them are kept
        for exc in errors:
            tally.reject(classify(str(exc), CODEC_REASONS), str(exc))
        state["now"] += 0.1
        engine.step([], items, state["now"])
        engine.take_assignments()
        stats = inbox.stats()
        ends = stats.delivered + stats.decode_errors + stats.rate_limited + stats.dropped
        if ends != state["offered"]:
            raise AssertionError(f"inbox counted {ends} payloads, {state['offered']} offered")
        if stats.decode_errors - seen["decode_errors"] != len(errors):
            raise AssertionError(f"{stats.decode_errors - seen['decode_errors']} decode errors "
                                 f"counted, {len(errors)} reported")
        seen["decode_errors"] = stats.decode_errors
        for reason, total in (("rate limited", stats.rate_limited), ("inbox full", stats.dropped)):
            tally.counted(reason, total - seen[reason])
            seen[reason] = total
        tally.accepted += stats.delivered - seen["delivered"]
        seen["delivered"] = stats.delivered
    one.finish = step  # type: ignore[attr-defined]  # the last, partial batch
    return one


# -- files ------------------------------------------------------------------------------------

SWARM_REASONS = (
    (r"TOML syntax|not UTF-8", "not TOML"),
    (r"unknown key|unknown .*parameter|did you mean", "unknown key"),
    (r"missing", "missing key"),
    (r"\[handover\]|\[network\]", "bad parameter"),
    (r"polygon|footprint|self-intersect|area", "bad polygon"),
    (r"must be|expected|not a|got", "bad value"),
    (r"duplicate|unknown agent|unknown zone|no such|edge", "bad reference"),
)


def swarm_file_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    text = SWARM_FILE.read_text(encoding="utf-8")
    mapping = tomllib.loads(text)
    path = tmp / "swarm.toml"

    def one(rng: random.Random, tally: Tally) -> None:
        try:
            if rng.random() < 0.7:
                swarm_from_mapping(mutate_obj(rng, mapping), "swarm.toml")
            else:
                data = text.encode()
                if rng.random() < 0.5:
                    data = mutate_text_lines(rng, text, sep=rng.choice((",", " ", "="))).encode()
                path.write_bytes(mutate_bytes(rng, data) if rng.random() < 0.5 else data)
                load_swarm_file(path)
        except ConfigError as exc:
            tally.reject(classify(str(exc), SWARM_REASONS), str(exc))
            return
        tally.accepted += 1
    return one


MOT_REASONS = (
    (r"not a number|not finite|not an integer", "bad number"),
    (r"columns", "column count"),
    (r"negative", "negative size"),
    (r"frame times|frames must count|expected 'frame,t'", "bad frame times"),
    (r"UTF-8|codec can't decode|not UTF-8|not text", "not text"),
)


def mot_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    rng0 = np.random.default_rng(0)
    n = 40
    table = MotTable.build(np.repeat(np.arange(1, 11), 4), np.tile(np.arange(1, 5), 10),
                           rng0.uniform(0, 1000, n).round(2), rng0.uniform(0, 700, n).round(2),
                           rng0.uniform(5, 80, n).round(2), rng0.uniform(5, 80, n).round(2),
                           rng0.uniform(0.2, 1, n).round(3), rng0.integers(0, 4, n),
                           np.ones(n))
    (tmp / "det").mkdir(exist_ok=True)
    det, times = tmp / "det" / "det.txt", tmp / "frame_times.csv"
    write_mot(table, det)
    det_text = det.read_text()
    times_text = "frame,t\n" + "".join(f"{i},{(i - 1) * 0.1!r}\n" for i in range(1, 11))

    def one(rng: random.Random, tally: Tally) -> None:
        data = det_text
        if rng.random() < 0.8:
            data = mutate_text_lines(rng, data, sep=rng.choice((",", ",", " ")))
        raw = data.encode()
        det.write_bytes(mutate_bytes(rng, raw) if rng.random() < 0.4 else raw)
        t_data = times_text.encode()
        if rng.random() < 0.15:
            t_data = mutate_bytes(rng, mutate_text_lines(rng, times_text).encode())
        times.write_bytes(t_data)
        try:
            read_mot(det)
            tally.accepted += 1
        except MotFormatError as exc:
            tally.reject("read_mot: " + classify(str(exc), MOT_REASONS), str(exc))
        try:
            replay = DetectionReplay(det, times)
            boxes = sum(len(frame.detections) for frame in replay)
            if replay.bad_lines:
                tally.counted("replay: det lines skipped", replay.bad_lines)
            tally.accepted += boxes >= 0
        except FrameSourceError as exc:
            tally.reject("replay: " + classify(str(exc), MOT_REASONS), str(exc))
    return one


TRAJECTORY_REASONS = (
    (r"not a number|not finite|not an integer", "bad number"),
    (r"fields, header has|header", "bad header or row length"),
    (r"missing", "missing column"),
    (r"before|sorted", "unsorted time"),
    (r"duplicate", "duplicate row"),
    (r"class|#rrggbb", "bad class or colour"),
    (r"positive|must be", "bad value"),
    (r"UTF-8|NUL|not text|CSV", "not text"),
)


def trajectory_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    rng0 = np.random.default_rng(0)
    t = np.repeat(np.arange(10) * 0.5, 3)
    vid = np.tile(np.arange(1, 4), 10)
    n = len(t)
    table = TrajectoryTable.from_unsorted(
        t=t, vehicle_id=vid, x=vid * 10.0 + t * 12.0, y=rng0.uniform(-5, 5, n).round(3),
        heading=np.zeros(n), speed=np.full(n, 12.0), length=np.full(n, 4.5),
        width=np.full(n, 1.8), vehicle_class=np.array(["car", "bus", "truck"] * 10),
        lane=np.zeros(n, dtype=int), colour=np.tile([200, 10, 10], (n, 1)))
    path = tmp / "trajectories.csv"
    write_trajectory_csv(table, path)
    full = path.read_text()
    required_only = "\n".join(",".join(line.split(",")[:4]) for line in full.splitlines())

    def one(rng: random.Random, tally: Tally) -> None:
        data = full if rng.random() < 0.7 else required_only
        if rng.random() < 0.8:
            data = mutate_text_lines(rng, data)
        raw = data.encode()
        path.write_bytes(mutate_bytes(rng, raw) if rng.random() < 0.4 else raw)
        try:
            read_trajectory_csv(path)
        except TrajectoryFormatError as exc:
            tally.reject(classify(str(exc), TRAJECTORY_REASONS), str(exc))
            return
        tally.accepted += 1
    return one


# -- MAVLink ----------------------------------------------------------------------------------

_FLOATS = (0.0, -0.0, 1.0, -1e30, 1e30, math.nan, math.inf, -math.inf, 3.4e38)


def mavlink_packets(rng: random.Random) -> list[bytes]:
    """A few seconds of one drone's telemetry; some fields hostile (NaN, huge) with good CRCs."""
    mav = mavlink2.MAVLink(None, srcSystem=rng.choice((1, 1, 1, 2)), srcComponent=1)
    hostile = rng.random() < 0.3

    def f(value: float) -> float:
        return rng.choice(_FLOATS) if hostile and rng.random() < 0.2 else value

    out, boot_ms, unix_us = [], rng.randint(0, 10**6), 1_767_225_600_000_000
    for k in range(rng.randint(1, 30)):
        boot_ms += rng.choice((100, 100, 100, 0, -50, 10**7 if hostile else 100))
        boot_ms = max(0, min(boot_ms, 2**32 - 1))
        kind = rng.randrange(5)
        if kind == 0:
            msg = mavlink2.MAVLink_system_time_message(unix_us + boot_ms * 1000, boot_ms)
        elif kind == 1:
            msg = mavlink2.MAVLink_attitude_message(boot_ms, f(0.0), f(0.0), f(0.3), f(0.0),
                                                    f(0.0), f(0.01))
        elif kind == 2:
            msg = mavlink2.MAVLink_local_position_ned_message(boot_ms, f(10.0), f(100.0),
                                                              f(-110.0), f(1.0), f(0.0), f(0.0))
        elif kind == 3:
            msg = mavlink2.MAVLink_global_position_int_message(
                boot_ms, rng.choice((351856000, 2**31 - 1, -2**31)), 333823000, 270000,
                rng.choice((110000, -5, 2**31 - 1)), 0, 0, 0, rng.choice((9000, 65535, 36000)))
        else:
            msg = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)
        out.append(bytes(msg.pack(mav)))
    return out


def mavlink_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    path = tmp / "flight.tlog"
    origin = (35.1856, 33.3823, 160.0)

    def one(rng: random.Random, tally: Tally) -> None:
        stamp = 1_767_225_600_000_000
        records = bytearray()
        for packet in mavlink_packets(rng):
            stamp += rng.choice((100_000, 100_000, 0, -1, 2**40))
            records += struct.pack(">Q", stamp % 2**64) + packet
        data = mutate_bytes(rng, bytes(records)) if rng.random() < 0.7 else bytes(records)
        path.write_bytes(data)
        source = rng.choice(("auto", "local", "global"))
        with TelemetryReader(str(path), origin, params=ReaderParams(position_source=source)) as r:
            for _ in range(100):
                if not r.poll() and r.samples is not None and _at_end(r):
                    break
            r.pose_at(rng.uniform(1.7e9, 1.8e9))
        _count_stream(tally, r)
    return one


def _at_end(reader: TelemetryReader) -> bool:
    return getattr(reader._source, "_eof", True)  # a .tlog read through


def _count_stream(tally: Tally, reader: TelemetryReader) -> None:
    tally.accepted += len(reader.samples)
    if reader.bad_packets:
        tally.counted("bad packets", reader.bad_packets)
    if reader.rejected_samples:
        tally.counted("rejected poses", reader.rejected_samples)


def mavlink_udp_target(tmp: Path) -> Callable[[random.Random, Tally], None]:
    reader = TelemetryReader("udpin:127.0.0.1:0", (35.1856, 33.3823, 160.0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = ("127.0.0.1", reader.local_port)

    def one(rng: random.Random, tally: Tally) -> None:
        before = (len(reader.samples), reader.bad_packets, reader.rejected_samples)
        for packet in mavlink_packets(rng):
            if rng.random() < 0.5:
                packet = mutate_bytes(rng, packet)
            if packet:
                sender.sendto(packet, address)
        for _ in range(50):
            if not reader.poll(timeout_s=0.001):
                break
        tally.accepted += max(0, len(reader.samples) - before[0])  # history is bounded
        if reader.bad_packets > before[1]:
            tally.counted("bad datagrams", reader.bad_packets - before[1])
        if reader.rejected_samples > before[2]:
            tally.counted("rejected poses", reader.rejected_samples - before[2])
    return one


# -- running ----------------------------------------------------------------------------------

TARGETS: dict[str, Callable[[Path], Callable[[random.Random, Tally], None]]] = {
    "codec": lambda tmp: codec_target(),
    "inbox": lambda tmp: inbox_target(),
    "swarm-file": swarm_file_target,
    "mot-det": mot_target,
    "trajectory": trajectory_target,
    "mavlink": mavlink_target,
    "mavlink-udp": mavlink_udp_target,
}


def run_target(name: str, inputs: int, seed: int, tmp: Path) -> Tally:
    tally = Tally(name)
    one = TARGETS[name](tmp)
    started = time.perf_counter()
    for i in range(inputs):
        rng = random.Random(f"{seed}:{name}:{i}")
        tally.inputs += 1
        try:
            one(rng, tally)
        except Exception as exc:  # noqa: BLE001 (that is what we are looking for)
            tally.crash(i, exc)
    finish = getattr(one, "finish", None)
    if finish is not None:
        try:
            finish(tally)
        except Exception as exc:  # noqa: BLE001
            tally.crash(inputs, exc)
    tally.seconds = time.perf_counter() - started
    return tally


def run(inputs: int, seed: int, targets: list[str],
        report: Callable[[Tally], None] | None = None) -> list[Tally]:
    np.seterr(all="ignore")  # readers must check values, not rely on warnings
    tallies = []
    with tempfile.TemporaryDirectory(prefix="skyrelay-fuzz-") as tmp:
        for name in targets:
            count = max(1, round(inputs * WEIGHTS[name]))
            tallies.append(run_target(name, count, seed, Path(tmp)))
            if report is not None:
                report(tallies[-1])
    return tallies


def replay(spec: str, seed: int) -> None:
    name, index = spec.split(":")
    with tempfile.TemporaryDirectory(prefix="skyrelay-fuzz-") as tmp:
        one = TARGETS[name](Path(tmp))
        one(random.Random(f"{seed}:{name}:{index}"), Tally(name))
    print("no crash")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", type=int, default=20_000,
                        help="inputs of the codec and inbox targets; the file targets get "
                        "their WEIGHTS share")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--targets", default=",".join(TARGETS))
    parser.add_argument("--replay", metavar="TARGET:INDEX", help="run one input, show its crash")
    parser.add_argument("--examples", action="store_true", help="one message per reason")
    args = parser.parse_args()
    if args.replay:
        replay(args.replay, args.seed)
        return 0
    targets = args.targets.split(",")
    unknown = set(targets) - set(TARGETS)
    if unknown:
        parser.error(f"unknown targets {sorted(unknown)}; known: {list(TARGETS)}")
    print(f"python -m bench.fuzz --inputs {args.inputs} --seed {args.seed} "
          f"(pid {os.getpid()}, python {sys.version.split()[0]})")
    tallies = run(args.inputs, args.seed, targets,
                  lambda tally: (tally.print(args.examples), sys.stdout.flush()))
    crashes = sum(sum(t.crashes.values()) for t in tallies)
    print(f"\ntotal: {sum(t.inputs for t in tallies)} inputs, {crashes} crashes")
    return 1 if crashes else 0


if __name__ == "__main__":
    sys.exit(main())
