"""The link proxy with real loopback sockets; every socket and thread closed at the end."""

import socket
import threading
import time

import pytest

from sim_fleet.fleet.link_proxy import LinkProxy


class Echo:
    """A TCP echo server on a free loopback port."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(0.1)
        self.port = self.server.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            threading.Thread(target=self._echo, args=(conn,), daemon=True).start()

    def _echo(self, conn: socket.socket) -> None:
        with conn:
            while data := conn.recv(4096):
                conn.sendall(data)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.server.close()


@pytest.fixture
def echo():
    server = Echo()
    yield server
    server.close()


def connect(proxy: LinkProxy) -> socket.socket:
    conn = socket.create_connection(("127.0.0.1", proxy.port), timeout=2.0)
    conn.settimeout(2.0)
    return conn


def roundtrip(conn: socket.socket, data: bytes) -> bytes:
    conn.sendall(data)
    got = b""
    while len(got) < len(data):
        chunk = conn.recv(4096)
        if not chunk:
            break
        got += chunk
    return got


def test_bytes_go_through_and_a_cut_drops_and_refuses_until_healed(echo):
    with LinkProxy(echo.port) as proxy:
        assert proxy.endpoint == f"tcp/127.0.0.1:{proxy.port}"
        conn = connect(proxy)
        assert roundtrip(conn, b"hello") == b"hello"
        proxy.cut()
        assert conn.recv(10) == b""  # closed under the peer
        conn.close()
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection(("127.0.0.1", proxy.port), timeout=1.0)
        proxy.heal()
        with connect(proxy) as again:
            assert roundtrip(again, b"back") == b"back"
        assert proxy.connections == 2


def test_delay_holds_every_byte_and_jitter_never_reorders(echo):
    with LinkProxy(echo.port, delay_s=0.1, jitter_s=0.05, seed=3) as proxy, \
            connect(proxy) as conn:
        start = time.monotonic()
        assert roundtrip(conn, b"x") == b"x"
        assert time.monotonic() - start >= 0.2  # both ways
        payload = bytes(range(256)) * 64
        sent = 0
        for i in range(0, len(payload), 512):
            conn.sendall(payload[i:i + 512])
            sent += 512
        got = b""
        while len(got) < len(payload):
            got += conn.recv(65536)
        assert got == payload  # in order


def test_bad_delays_are_refused_by_name(echo):
    with pytest.raises(ValueError, match="jitter_s"):
        LinkProxy(echo.port, jitter_s=-1.0)
