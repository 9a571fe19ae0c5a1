"""The fuzz bench's mutations of valid samples and the tally of what each input did."""

from __future__ import annotations

import copy
import math
import random
import re
import traceback
from collections import Counter
from pathlib import Path



MAX_MESSAGE_CHARS = 400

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
