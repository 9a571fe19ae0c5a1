"""Bad input, measured: seeded mutation of valid samples against every reader of outside data.

    python -m bench.fuzz --inputs 1000000 --seed 1            # the README's run
    python -m bench.fuzz --inputs 20000 --targets codec,inbox  # a quick one
    python -m bench.fuzz --replay codec:1234 --seed 1          # one input again, with traceback

Targets, each with the one error type it documents (anything else raised is a crash):

    codec       protocol.codec.decode(bytes)                          DecodeError
    inbox       protocol.inbox.ReceiveInbox -> HandoverEngine.step     (counts; nothing raises)
    swarm-file  agent.config (mapping and TOML text)                   ConfigError
    mot-det     sim_fleet.evaluation.motformat.read_mot, agent.frames.DetectionReplay
                                                                  MotFormatError, FrameSourceError
    trajectory  sim_fleet.traffic.trajectories.read_trajectory_csv            TrajectoryFormatError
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
crashes (by exception and where), inputs/s. The mutations and the tally are in
``bench.fuzz_mutate``, the file and MAVLink targets in ``bench.fuzz_files``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np

from agent.config import load_swarm_file
from bench.fuzz_files import (
    SWARM_FILE,
    mavlink_target,
    mavlink_udp_target,
    mot_target,
    swarm_file_target,
    trajectory_target,
)
from bench.fuzz_mutate import Tally, classify, mutate_bytes, mutate_obj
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
from protocol.codec import decode, encode
from protocol.errors import DecodeError
from protocol.inbox import ReceiveInbox
from protocol.keys import buffer_key, claims_key, offers_key, tracks_key, watermark_key
from protocol.network import NetworkParams

INBOX_BATCH = 64  # payloads offered between two loop steps
# Weight of each target's inputs relative to --inputs: the file targets are slower per input.
WEIGHTS = {"codec": 1.0, "inbox": 1.0, "swarm-file": 0.02, "mot-det": 0.02,
           "trajectory": 0.02, "mavlink": 0.02, "mavlink-udp": 0.01}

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
    engine = HandoverEngine(me, swarm, swarm.handover)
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
