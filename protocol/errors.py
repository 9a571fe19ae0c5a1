"""Exceptions raised by the protocol package.

    ProtocolError           base of everything below; catch it to handle any protocol failure
     ├── EncodeError        a message that must not go on the wire: a field that peers would
     │                      reject (NaN, out of range, bad id), an oversize payload, or a
     │                      local-only type such as PeerState; raised to the publisher
     ├── DecodeError        bytes from the wire that are not a valid message; the receiver
     │                      counts and drops them and goes on
     └── BusClosedError     publish or receive on a bus endpoint after ``close()``

Every message names the offending field and its value, so one log line says what was wrong.
"""

from __future__ import annotations


class ProtocolError(Exception):
    """Base class of the protocol package's exceptions."""


class EncodeError(ProtocolError):
    """A message cannot be encoded: peers would reject it, or it is not a wire message."""


# What was wrong with a received payload, for the per-kind counts and summaries.
NOT_MSGPACK = "not msgpack"  # truncated, malformed or trailing bytes
OVERSIZED = "oversized"
NOT_A_MESSAGE = "not a message"  # not a map, or an unknown kind
WRONG_VERSION = "wrong version"
BAD_FIELD = "bad field"  # a field missing, of the wrong type or out of range
WRONG_KEY = "wrong key"  # the key names another swarm, sender, topic or receiver
TRANSPORT = "transport"  # a sample, query or reply the transport could not read


class DecodeError(ProtocolError):
    """Received bytes are not a valid wire message of this schema version; ``kind`` says
    which way (one of the constants above)."""

    def __init__(self, message: str, kind: str = BAD_FIELD) -> None:
        super().__init__(message)
        self.kind = kind


def reason(exc: BaseException) -> str:
    """An exception's message, or its type's name when it has none (so a log line never
    ends in an empty reason)."""
    return str(exc) or type(exc).__name__


class BusClosedError(ProtocolError):
    """The bus endpoint was closed; it neither sends nor receives any more."""
