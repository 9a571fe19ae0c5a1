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


class DecodeError(ProtocolError):
    """Received bytes are not a valid wire message of this schema version."""


class BusClosedError(ProtocolError):
    """The bus endpoint was closed; it neither sends nor receives any more."""
