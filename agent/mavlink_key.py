"""The MAVLink 2 signing key of a telemetry link, read from a key file.

A key file holds the link's 32-byte secret key as 32 raw bytes or as 64 hexadecimal characters
(whitespace around them, a trailing newline, is ignored). Make one with
``python -c "import secrets; print(secrets.token_hex(32))" > swarm.key``. The autopilot gets the
same key through a ground station (MAVProxy's ``signing setup PASSPHRASE`` installs SHA-256 of
the passphrase: the key file is then that digest in hex).
"""

from __future__ import annotations

import os
import string

KEY_BYTES = 32  # MAVLink 2 signing: SHA-256 over a 32-byte secret
_HEX_DIGITS = frozenset(string.hexdigits.encode())


class KeyFileError(Exception):
    """A key file cannot be used; the message names the file and says why."""


def read_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in the file at ``path`` (see the module doc)."""
    name = os.fspath(path)
    try:
        with open(name, "rb") as f:
            data = f.read(4 * KEY_BYTES + 1)  # enough to tell a key from anything else
    except OSError as e:
        raise KeyFileError(f"{name}: cannot read MAVLink key file: {e.strerror or e}") from e
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and set(text) <= _HEX_DIGITS:
        return bytes.fromhex(text.decode("ascii"))
    raise KeyFileError(f"{name}: a MAVLink key file holds 32 raw bytes or 64 hex characters, "
                       f"got {len(data)} bytes")
