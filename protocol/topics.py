"""The chunk of a key expression that names what the key carries (see ``protocol.keys``)."""

from __future__ import annotations

from enum import StrEnum


class Topic(StrEnum):
    """The topics of the built-in keys; a message kind (``protocol.registry``) names one."""

    OFFERS = "offers"
    CLAIMS = "claims"
    RENAMES = "renames"
    WATERMARK = "watermark"
    TRACKS = "tracks"
    TELEMETRY = "telemetry"
    CORRECTIONS = "corrections"
    BUFFER = "buffer"
    CLOCK = "clock"
    ALIVE = "alive"
