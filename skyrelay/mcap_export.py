"""``skyrelay export --mcap OUT.mcap``: a run as an MCAP file that opens in Foxglove.

The messages and their topics are ``analysis.foxglove``'s; here they are written with the
``mcap`` library as JSON, one schema (``jsonschema`` encoding) per Foxglove type and one
channel per topic, zstd-compressed chunks with the summary and index Foxglove seeks with.
"""

from __future__ import annotations

import json
from pathlib import Path

from agent.command import CliError

PROFILE = ""  # no ROS profile: plain JSON channels
LIBRARY = "skyrelay export"


def write_mcap(messages, path: Path) -> int:
    """Write ``analysis.foxglove.Message``s (time-ordered) to ``path``; returns their count."""
    from mcap.writer import CompressionType, Writer

    from analysis.foxglove import SCHEMAS, TOPICS

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        stream = open(path, "wb")  # noqa: SIM115 (closed below, after the writer's end)
    except OSError as e:
        raise CliError(f"cannot write {path}: {e.strerror or e}") from e
    with stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile=PROFILE, library=LIBRARY)
        schema_ids = {name: writer.register_schema(name, "jsonschema",
                                                   json.dumps(schema).encode())
                      for name, schema in SCHEMAS.items()}
        channels = {topic: writer.register_channel(topic, "json", schema_ids[schema])
                    for topic, schema in TOPICS.items()}
        sequence = dict.fromkeys(channels, 0)
        for m in messages:
            writer.add_message(channels[m.topic], log_time=m.log_time_ns,
                               publish_time=m.log_time_ns,
                               data=json.dumps(m.data, separators=(",", ":")).encode(),
                               sequence=sequence[m.topic])
            sequence[m.topic] += 1
        writer.finish()
    return sum(sequence.values())
