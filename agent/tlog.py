"""A recorded MAVLink .tlog read record by record, resynchronising after garbage.

A .tlog is a run of records: an 8-byte big-endian unix-microsecond timestamp, then one MAVLink
v1 or v2 packet. ``TlogSource`` frames each record from the packet header and hands the whole
packet to the ``decode`` it was given (pymavlink's, from ``agent.mavlink_links``: this module
does not import pymavlink). After garbage it resumes at the next record whose timestamp is
plausible and whose packet decodes. A whole packet that ``decode`` refuses (``REFUSED``: its
signature) is skipped whole and counted as bad.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

Message = TypeVar("Message")

_CHUNK_BYTES = 1 << 16
_TIMESTAMP_BYTES = 8
# MAVLink wire format, fixed by the protocol (pymavlink's PROTOCOL_MARKER_V1/V2, HEADER_LEN_V1/V2,
# MAVLINK_IFLAG_SIGNED, MAVLINK_SIGNATURE_BLOCK_LEN).
_MARKER_V1, _MARKER_V2 = 0xFE, 0xFD
_HEADER_LEN_V1, _HEADER_LEN_V2 = 6, 10
_CRC_BYTES = 2
_IFLAG_SIGNED = 0x01
_SIGNATURE_BYTES = 13
REFUSED = object()  # what ``decode`` returns for a well-formed packet it will not take


class TlogSource(Generic[Message]):
    """A .tlog at ``path``, read in ``read`` batches (the reader's source interface).

    ``max_jump_s``: a timestamp further than this (s) from the last good record's is taken for
    garbage. ``decode``: one whole packet's message, None when it fails its CRC or its message
    id is unknown, or ``REFUSED``. Opening the file raises ``OSError``.
    """

    _IN_SYNC, _SKIP_COUNTED, _SKIP_UNCOUNTED = range(3)

    def __init__(
        self, path: str, max_jump_s: float, decode: Callable[[bytearray], Message | None]
    ) -> None:
        self._f = open(path, "rb")  # noqa: SIM115 (open across polls, closed by close())
        self._buf = bytearray()
        self._pos = 0
        self._eof = False
        self._max_jump_s = max_jump_s
        self._last_s: float | None = None
        self._state = self._IN_SYNC
        self._decode = decode

    def _fill(self, n: int) -> bool:
        """Whether ``n`` bytes are buffered from the current position (reading if needed)."""
        while len(self._buf) - self._pos < n and not self._eof:
            chunk = self._f.read(_CHUNK_BYTES)
            if not chunk:
                self._eof = True
                break
            del self._buf[:self._pos]
            self._pos = 0
            self._buf += chunk
        return len(self._buf) - self._pos >= n

    def _record(self) -> tuple[str, int, float, Message | None]:
        """("good"|"bad"|"none"|"eof", record length, timestamp s, message) at the position."""
        stamp = _TIMESTAMP_BYTES
        if not self._fill(1):
            return "eof", 0, 0.0, None
        if not self._fill(stamp + 3):
            return "none", 0, 0.0, None
        p, buf = self._pos, self._buf
        usec = int.from_bytes(buf[p:p + stamp], "big")
        t = usec * 1e-6
        magic = buf[p + stamp]
        if (magic not in (_MARKER_V1, _MARKER_V2) or usec == 0
                or (self._last_s is not None and abs(t - self._last_s) > self._max_jump_s)):
            return "none", 0, 0.0, None
        if magic == _MARKER_V2:
            flags = buf[p + stamp + 2]
            if flags & ~_IFLAG_SIGNED:
                return "none", 0, 0.0, None
            signed = flags & _IFLAG_SIGNED
            size = _HEADER_LEN_V2 + buf[p + stamp + 1] + _CRC_BYTES
            size += _SIGNATURE_BYTES if signed else 0
        else:
            size = _HEADER_LEN_V1 + buf[p + stamp + 1] + _CRC_BYTES
        if not self._fill(stamp + size):
            return "bad", 0, 0.0, None  # truncated at the end of the file
        p = self._pos  # filling may have moved the buffer
        msg = self._decode(bytearray(self._buf[p + stamp:p + stamp + size]))
        if msg is None:
            return "bad", 0, 0.0, None
        if msg is REFUSED:
            return "refused", stamp + size, t, None
        return "good", stamp + size, t, msg

    def read(self, limit: int) -> tuple[list[tuple[float | None, Message]], int]:
        """Up to ``limit`` (timestamp s, message) pairs from here, and the bad records met."""
        out: list[tuple[float | None, Message]] = []
        bad = 0
        while len(out) < limit:
            status, size, t, msg = self._record()
            if status != "none" and self._state == self._SKIP_UNCOUNTED:
                bad += 1  # the garbage run that ends here
            if status == "eof":
                self._state = self._IN_SYNC
                break
            if status in ("good", "refused"):
                self._state = self._IN_SYNC
                self._last_s = t
                self._pos += size
                if status == "good":
                    out.append((t, msg))
                else:
                    bad += 1
                continue
            if status == "bad":
                bad += 1
                self._state = self._SKIP_COUNTED  # the bytes skipped next are this record's
            elif self._state == self._IN_SYNC:
                self._state = self._SKIP_UNCOUNTED
            self._pos += 1
        return out, bad

    def wait(self, timeout_s: float) -> None:
        """A file has all its data already: nothing to wait for."""

    def close(self) -> None:
        self._f.close()
