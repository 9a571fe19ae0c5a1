"""The links of ``agent.telemetry``'s reader: live UDP, a serial device or a .tlog, with their
MAVLink 2 signature check. This is the only agent module that imports pymavlink.

``open_link(url, ...)`` opens one of ``udpin:HOST:PORT`` (every datagram parsed on its own),
a serial device (``/dev/ttyUSB0`` or ``/dev/ttyUSB0,57600``; needs pyserial) or a ``*.tlog``
(``agent.tlog``). Its ``read(limit)`` gives ``(timestamp or None, message)`` pairs and the
count of bad packets met, those refused by the signature check included.
``open_dataflash(path)`` opens an ArduPilot DataFlash log with pymavlink's reader
(``agent.log_dataflash``).
"""

from __future__ import annotations

import os
from functools import partial

from agent.tlog import REFUSED, TlogSource

os.environ["MAVLINK20"] = "1"  # before pymavlink: mavutil picks its dialect on import
from pymavlink import DFReader, mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

_SERIAL_READ_BYTES = 4096
Message = mavlink2.MAVLink_message


class TelemetryError(Exception):
    """A telemetry source cannot be opened; the message names it and says why."""


def _good(msg: Message) -> bool:
    return not isinstance(msg, (mavlink2.MAVLink_bad_data, mavlink2.MAVLink_unknown))


def signing_check(key: bytes | None) -> mavlink2.MAVLinkSigning:
    """The signature check shared by every parser of a link: with a key, a packet not signed
    with it is refused (pymavlink then counts it in ``reject_count``, and a bad signature in
    ``badsig_count`` too)."""
    signing = mavlink2.MAVLinkSigning()
    if key is not None:
        signing.secret_key = key
        signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    return signing


def _parser(signing: mavlink2.MAVLinkSigning) -> mavlink2.MAVLink:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    parser.signing = signing  # one per link: its replay check spans the parsers
    return parser


class _StreamSource:
    """UDP (a parser per datagram) or serial (one parser for the byte stream)."""

    def __init__(self, conn, per_datagram: bool, signing: mavlink2.MAVLinkSigning) -> None:
        self.conn = conn
        self._per_datagram = per_datagram
        self._signing = signing
        self._parser = _parser(signing)

    def read(self, limit: int) -> tuple[list[tuple[float | None, Message]], int]:
        out: list[tuple[float | None, Message]] = []
        bad = 0
        while len(out) < limit:
            data = self.conn.recv() if self._per_datagram else self.conn.recv(_SERIAL_READ_BYTES)
            if not data:
                break
            msg = self._parser.parse_char(data)
            while msg is not None:
                if _good(msg):
                    out.append((None, msg))
                else:
                    bad += 1
                msg = self._parser.parse_char(b"")
            if self._per_datagram and self._parser.buf_len() > 0:
                bad += 1  # a datagram ending inside a packet
                self._parser = _parser(self._signing)
        return out, bad

    def wait(self, timeout_s: float) -> None:
        self.conn.select(timeout_s)

    def close(self) -> None:
        self.conn.close()


def _decode_packet(decoder: mavlink2.MAVLink, packet: bytearray) -> Message | object | None:
    """The message of one whole packet, None when it fails its CRC or its id is unknown, or
    ``REFUSED`` when its signature does not pass."""
    refused = decoder.signing.reject_count
    try:
        msg = decoder.decode(packet)
    except mavlink2.MAVError:
        return REFUSED if decoder.signing.reject_count > refused else None
    return msg if _good(msg) else None


def open_link(url: str, baud: int, tlog_max_jump_s: float,
              signing: mavlink2.MAVLinkSigning) -> _StreamSource | TlogSource[Message]:
    """The source for ``url``."""
    if url.startswith("udpin:"):
        try:
            return _StreamSource(mavutil.mavlink_connection(url), True, signing)
        except (OSError, ValueError, IndexError) as e:
            raise TelemetryError(f"{url}: cannot listen: {e}") from e
    if url.lower().endswith(".tlog"):
        try:
            decode = partial(_decode_packet, _parser(signing))
            return TlogSource(url, tlog_max_jump_s, decode)
        except OSError as e:
            raise TelemetryError(f"{url}: cannot read tlog: {e.strerror or e}") from e
    if ":" in url.split(",")[0] and not url.startswith("/"):
        raise TelemetryError(f"{url}: unsupported telemetry url (udpin:HOST:PORT, a serial "
                             "device or a .tlog file)")
    device, _, baud_text = url.partition(",")
    if baud_text:
        if not baud_text.isdigit() or int(baud_text) < 1:
            raise TelemetryError(f"{url}: baud rate must be a positive integer, got {baud_text!r}")
        baud = int(baud_text)
    try:
        conn = mavutil.mavserial(device, baud=baud)
    except ModuleNotFoundError as e:
        raise TelemetryError(f"{url}: serial telemetry needs pyserial ({e})") from e
    except (OSError, ValueError) as e:  # pyserial's SerialException is an OSError
        raise TelemetryError(f"{url}: cannot open serial device: {e}") from e
    return _StreamSource(conn, False, signing)


def open_dataflash(path: str) -> DFReader.DFReader_binary:
    """pymavlink's reader of the DataFlash log at ``path`` (``recv_match`` messages)."""
    return DFReader.DFReader_binary(path, zero_time_base=True)
