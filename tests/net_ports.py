"""Free loopback TCP endpoints for tests that start Zenoh peers (``from net_ports import``)."""

from __future__ import annotations

import socket


def ports(n: int, scheme: str = "tcp") -> list[str]:
    """``n`` Zenoh endpoints (``tcp``, ``tls``) on loopback ports free at the time of asking."""
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    endpoints = [f"{scheme}/127.0.0.1:{s.getsockname()[1]}" for s in sockets]
    for s in sockets:
        s.close()
    return endpoints
