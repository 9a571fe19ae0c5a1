"""skyrelay's wire: message codec, key expressions and the Bus between agents.

    from protocol import InMemoryNetwork, decode, encode, key_for

``protocol.zenoh_bus`` (the Zenoh transport) is imported on its own, so that the rest of the
package does not need zenoh.
"""

from protocol.bus import Bus, BusStats
from protocol.codec import (
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    decode,
    encode,
    from_wire,
    to_wire,
)
from protocol.errors import BusClosedError, DecodeError, EncodeError, ProtocolError
from protocol.keys import KeyParts, Topic, key_for, parse_key
from protocol.memory_bus import InMemoryBus, InMemoryNetwork, LinkConditions
from protocol.wire_fields import is_valid_id

__all__ = [
    "MAX_PAYLOAD_BYTES",
    "SCHEMA_VERSION",
    "Bus",
    "BusClosedError",
    "BusStats",
    "DecodeError",
    "EncodeError",
    "InMemoryBus",
    "InMemoryNetwork",
    "KeyParts",
    "LinkConditions",
    "ProtocolError",
    "Topic",
    "decode",
    "encode",
    "from_wire",
    "is_valid_id",
    "key_for",
    "parse_key",
    "to_wire",
]
