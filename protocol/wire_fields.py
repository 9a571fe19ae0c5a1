"""The fields of wire messages: each one's wire key, its value's rule, its way onto the wire.

Nothing from the wire is trusted: ``Fields`` reads one received map with typed, range-checked
getters whose errors name ``where.key`` and the value. A ``Field`` ties a dataclass attribute
to its wire key and the getter that checks it; ``id_map`` and ``records`` make the fields whose
value is a map keyed by ids or an array of nested records. The rows of ``protocol.registry``
list each message's fields; ``protocol.codec`` writes and reads them.

An id is a str of 1..MAX_ID_CHARS characters from [A-Za-z0-9_.-]. An int is accepted where a
float is expected; a bool is never a number.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from handover.messages import MAX_SPEED_MPS
from protocol.errors import DecodeError, EncodeError

MAX_ID_CHARS = 64
MAX_TRACKS = 2048
MAX_WATERMARK_PEERS = 256
TIME_LIMIT_S = 1e10
RATE_LIMIT_HZ = 1e4  # frames per second, far above any camera's
COORD_LIMIT_M = 1e7
# In road widths: a motion frame (an unbounded road) measures it across the whole area.
Y_REL_LIMIT = 1e4
SPEED_MAX_MPS = MAX_SPEED_MPS
HEADING_LIMIT_RAD = 2.0 * math.pi
INT_LIMIT = 2**63  # seq and local_id fit a signed 64-bit integer

_ID_RE = re.compile(rf"[A-Za-z0-9_.-]{{1,{MAX_ID_CHARS}}}")
_SHOWN_CHARS = 60  # a hostile value may be 64 KiB long; the log line needs only its start


def is_valid_id(value: object) -> bool:
    """True for a str of 1..MAX_ID_CHARS characters from [A-Za-z0-9_.-] (agents, gids, zones)."""
    return isinstance(value, str) and _ID_RE.fullmatch(value) is not None


def show(value: object) -> str:
    """``value`` for an error message, cut short."""
    text = repr(value)
    return text if len(text) <= _SHOWN_CHARS else text[:_SHOWN_CHARS] + "..."


def plain(value: object) -> object:
    # Engine outputs often hold numpy scalars (np.int64 ids, np.bool_ flags); msgpack and the
    # type checks want the Python built-ins they stand for.
    return value.item() if isinstance(value, np.generic) else value


class Fields:
    """Typed, range-checked reads from one received map; failures name ``where.key``."""

    def __init__(self, data: object, where: str) -> None:
        if not isinstance(data, dict):
            raise DecodeError(f"{where} must be a map, got {show(data)}")
        self.data = data
        self.where = where

    def get(self, key: str) -> object:
        if key not in self.data:
            raise DecodeError(f"{self.where}: missing field {key!r}")
        return self.data[key]

    def _bad(self, key: str, rule: str, value: object) -> DecodeError:
        return DecodeError(f"{self.where}.{key} must be {rule}, got {show(value)}")

    def ident(self, key: str) -> str:
        value = self.get(key)
        if not is_valid_id(value):
            raise self._bad(key, f"1..{MAX_ID_CHARS} chars of [A-Za-z0-9_.-]", value)
        return value  # type: ignore[return-value]

    def optional_ident(self, key: str) -> str | None:
        return None if self.get(key) is None else self.ident(key)

    def receiver(self, key: str) -> str:
        """An id other than the sender's (``from``)."""
        receiver = self.ident(key)
        if receiver == self.get("from"):
            raise DecodeError(f"{self.where}.{key} must differ from sender, got {show(receiver)}")
        return receiver

    def count(self, key: str) -> int:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < INT_LIMIT:
            raise self._bad(key, "an int in [0, 2**63)", value)
        return value

    def real(self, key: str, low: float, high: float, *, open_ends: bool = False) -> float:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self._bad(key, "a number", value)
        number = float(value)
        inside = low < number < high if open_ends else low <= number <= high
        if not (math.isfinite(number) and inside):
            ends = "()" if open_ends else "[]"
            raise self._bad(key, f"finite in {ends[0]}{low:g}, {high:g}{ends[1]}", value)
        return number

    def time(self, key: str) -> float:
        return self.real(key, -TIME_LIMIT_S, TIME_LIMIT_S)

    def time_until_t(self, key: str) -> float:
        """A time no later than the message's ``t``."""
        value, t = self.time(key), self.time("t")
        if value > t:
            raise DecodeError(f"{self.where}.{key} must be <= t={t!r}, got {value!r}")
        return value

    def duration(self, key: str) -> float:
        """A span of time, s >= 0."""
        return self.real(key, 0.0, TIME_LIMIT_S)

    def rate(self, key: str) -> float:
        """A rate, Hz in [0, RATE_LIMIT_HZ]."""
        return self.real(key, 0.0, RATE_LIMIT_HZ)

    def coord(self, key: str) -> float:
        return self.real(key, -COORD_LIMIT_M, COORD_LIMIT_M, open_ends=True)

    def y_rel(self, key: str) -> float:
        return self.real(key, -Y_REL_LIMIT, Y_REL_LIMIT)

    def speed(self, key: str) -> float:
        return self.real(key, 0.0, SPEED_MAX_MPS)

    def heading(self, key: str) -> float:
        return self.real(key, -HEADING_LIMIT_RAD, HEADING_LIMIT_RAD)

    def flag(self, key: str) -> bool:
        value = self.get(key)
        if not isinstance(value, bool):
            raise self._bad(key, "a bool", value)
        return value

    def array(self, key: str, max_len: int) -> list[object]:
        value = self.get(key)
        if not isinstance(value, list) or len(value) > max_len:
            raise self._bad(key, f"an array of at most {max_len} items", value)
        return value

    def mapping(self, key: str, max_len: int) -> dict[object, object]:
        value = self.get(key)
        if not isinstance(value, dict) or len(value) > max_len:
            raise self._bad(key, f"a map of at most {max_len} entries", value)
        return value


def _as_plain(value: object, where: str) -> object:
    return plain(value)


@dataclass(frozen=True)
class Field:
    """Attribute ``attr`` of a message, on the wire as ``key``.

    ``read(fields, key)``: the receiver's check, a ``Fields`` getter such as ``Fields.time``.
    ``write(value, where)``: the wire value (``where`` names the field in an ``EncodeError``).
    ``optional``: None stays off the wire, and an absent or nil key reads as None.
    """

    attr: str
    key: str
    read: Callable[[Fields, str], object]
    write: Callable[[object, str], object] = _as_plain
    optional: bool = False


def write_fields(obj: object, parts: tuple[Field, ...], where: str) -> dict[str, Any]:
    """The wire map of ``parts`` of ``obj``, in their order."""
    wire: dict[str, Any] = {}
    for part in parts:
        value = getattr(obj, part.attr)
        if not (part.optional and value is None):
            wire[part.key] = part.write(value, f"{where}.{part.key}")
    return wire


def read_fields(fields: Fields, parts: tuple[Field, ...]) -> dict[str, object]:
    """The attributes of ``parts``, read and checked from ``fields``."""
    return {part.attr: None if part.optional and fields.data.get(part.key) is None
            else part.read(fields, part.key) for part in parts}


def id_map(attr: str, key: str, value: Callable[[Fields, str], object], *,
           optional: bool = False) -> Field:
    """A map from ids to values that ``value`` checks, of at most MAX_WATERMARK_PEERS entries."""

    def read(fields: Fields, key: str) -> dict[str, object]:
        where = f"{fields.where}.{key}"
        entries = Fields(fields.mapping(key, MAX_WATERMARK_PEERS), where)
        checked: dict[str, object] = {}
        for peer in entries.data:
            if not is_valid_id(peer):
                raise DecodeError(f"{where} key must be an id, got {show(peer)}")
            checked[peer] = value(entries, peer)  # type: ignore[index, arg-type]
        return checked

    def write(mapping: object, where: str) -> dict[object, object]:
        if not isinstance(mapping, Mapping):
            raise EncodeError(f"{where} must be a map, got {show(mapping)}")
        return {plain(peer): plain(item) for peer, item in mapping.items()}

    return Field(attr, key, read, write, optional)


def records(attr: str, key: str, cls: type, parts: tuple[Field, ...], max_len: int) -> Field:
    """An array of at most ``max_len`` ``cls`` records, each a map of ``parts``."""

    def read(fields: Fields, key: str) -> tuple[object, ...]:
        items = fields.array(key, max_len)
        return tuple(cls(**read_fields(Fields(item, f"{fields.where}.{key}[{i}]"), parts))
                     for i, item in enumerate(items))

    def write(items: object, where: str) -> list[dict[str, Any]]:
        if not isinstance(items, tuple | list):
            raise EncodeError(f"{where} must be a tuple, got {show(items)}")
        for item in items:
            if not isinstance(item, cls):
                raise EncodeError(f"{where} items must be {cls.__name__}, got {show(item)}")
        return [write_fields(item, parts, where) for item in items]

    return Field(attr, key, read, write)
