"""Wire codec: the wire messages as msgpack maps, validated in both directions.

Nothing from the wire is trusted: ``decode`` raises ``DecodeError`` and nothing else for any
input. ``encode`` applies the same rules and raises ``EncodeError``, so an agent never sends
what its peers would drop. Every message is one msgpack map:

    key     field       rule
    v       -           schema version, int, == SCHEMA_VERSION
    k       -           kind: the tag of its row in the registry (``protocol.registry``)
    from    sender      id
    t       t           time the data refers to, s, finite, |t| <= TIME_LIMIT_S
    ...                 the fields of its row, in the row's order

Unknown keys are ignored, so a newer peer may add fields, but they count toward
MAX_PAYLOAD_BYTES. Error messages use the wire keys.
"""

from __future__ import annotations

from typing import Any

import msgpack

from handover.messages import InboxItem, ResyncFloor, WireMessage
from protocol.errors import (
    NOT_A_MESSAGE,
    NOT_MSGPACK,
    OVERSIZED,
    WRONG_VERSION,
    DecodeError,
    EncodeError,
    reason,
)
from protocol.registry import MESSAGES, MessageKind, MessageRegistry
from protocol.wire_fields import (
    MAX_TRACKS,
    MAX_WATERMARK_PEERS,
    Fields,
    plain,
    read_fields,
    show,
    write_fields,
)

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 64 * 1024


def to_wire(msg: InboxItem, registry: MessageRegistry = MESSAGES) -> dict[str, Any]:
    """The validated wire map of a message; ``EncodeError`` for anything peers would reject."""
    kind = registry.kind_of(msg)
    if kind is None:
        raise EncodeError(f"not a wire message: {show(msg)}")
    wire = {"v": SCHEMA_VERSION, "k": kind.tag, "from": msg.sender, "t": plain(msg.t)}
    wire.update(write_fields(msg, kind.fields, kind.tag))
    try:  # the receiver's checks, so we never send what peers would drop
        _read(kind, wire)
    except DecodeError as exc:
        raise EncodeError(str(exc)) from None
    return wire


def from_wire(data: object, registry: MessageRegistry = MESSAGES) -> WireMessage | ResyncFloor:
    """The message a received map stands for; ``DecodeError`` for anything invalid."""
    if not isinstance(data, dict):
        raise DecodeError(f"message must be a map, got {show(data)}", NOT_A_MESSAGE)
    tag = data.get("k")
    kind = registry.by_tag(tag) if isinstance(tag, str) else None
    if kind is None:
        raise DecodeError(f"message.k must be one of {registry.tags}, got {show(tag)}",
                          NOT_A_MESSAGE)
    return _read(kind, data)


def _read(kind: MessageKind, data: dict[str, Any]) -> Any:
    fields = Fields(data, kind.tag)
    version = fields.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError(f"{kind.tag}.v: unsupported schema version {show(version)}, "
                          f"this build speaks {SCHEMA_VERSION}", WRONG_VERSION)
    return kind.cls(sender=fields.ident("from"), t=fields.time("t"),
                    **read_fields(fields, kind.fields))


def encode(msg: InboxItem, registry: MessageRegistry = MESSAGES) -> bytes:
    """msgpack bytes of a wire message; ``EncodeError`` if peers would reject it."""
    data = msgpack.packb(to_wire(msg, registry), use_bin_type=True)
    if len(data) > MAX_PAYLOAD_BYTES:
        raise EncodeError(f"encoded {type(msg).__name__} is {len(data)} bytes, "
                          f"over MAX_PAYLOAD_BYTES={MAX_PAYLOAD_BYTES}")
    return data


def decode(data: bytes | bytearray | memoryview,
           registry: MessageRegistry = MESSAGES) -> WireMessage | ResyncFloor:
    """The wire message in ``data``; ``DecodeError`` (and never another exception) otherwise."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError(f"payload must be bytes, got {type(data).__name__}", NOT_MSGPACK)
    size = memoryview(data).nbytes
    if size > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"payload is {size} bytes, over MAX_PAYLOAD_BYTES={MAX_PAYLOAD_BYTES}",
                          OVERSIZED)
    # The array and map limits bound what a hostile payload can make us allocate.
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=True, max_buffer_size=MAX_PAYLOAD_BYTES,
                                max_array_len=MAX_TRACKS, max_map_len=MAX_WATERMARK_PEERS)
    try:
        unpacker.feed(data)
        obj = unpacker.unpack()
    except msgpack.OutOfData:
        raise DecodeError(f"truncated msgpack payload ({size} bytes)", NOT_MSGPACK) from None
    except Exception as exc:  # the C unpacker raises many types (ValueError, StackError, ...)
        raise DecodeError(f"malformed msgpack payload ({size} bytes): {reason(exc)}",
                          NOT_MSGPACK) from exc
    if unpacker.tell() != size:
        raise DecodeError(f"{size - unpacker.tell()} trailing bytes after the message",
                          NOT_MSGPACK)
    return from_wire(obj, registry)
