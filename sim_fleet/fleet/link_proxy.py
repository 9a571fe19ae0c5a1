"""A loopback TCP proxy in front of one agent's Zenoh endpoint: cut, heal and delay a link.

    proxy = LinkProxy(target_port=7448)         # listens on proxy.endpoint
    fleet.connect_via("uav1", "uav2", proxy.endpoint)
    proxy.cut(); ...; proxy.heal()               # connections closed and refused, then accepted
    proxy.set_delay(0.5, jitter_s=0.25)          # every byte held 0.5-0.75 s

A cut closes every connection through the proxy and refuses new ones until ``heal``: both
peers see the link drop at once (a radio link lost outright). Delay holds each chunk of bytes
``delay_s + U(0, jitter_s)`` before it is written on, never letting a chunk overtake the one
before (a TCP stream stays in order; jitter only bunches it). Each direction of each connection
has a reader and a writer thread; ``close`` stops them all.
"""

from __future__ import annotations

import math
import queue
import select
import socket
import threading
import time

import numpy as np

CHUNK_BYTES = 65536
POLL_S = 0.05  # how often blocked threads look at the stop flags


class LinkProxy:
    def __init__(self, target_port: int, *, delay_s: float = 0.0, jitter_s: float = 0.0,
                 seed: int = 0, host: str = "127.0.0.1") -> None:
        self.host = host
        self.target_port = target_port
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._connections: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._closed = threading.Event()
        self.set_delay(delay_s, jitter_s)
        self._listener = self._listen(0)
        self.port = self._listener.getsockname()[1]
        self.connections = 0  # accepted so far
        self._accepting()

    @property
    def endpoint(self) -> str:
        return f"tcp/{self.host}:{self.port}"

    def set_delay(self, delay_s: float, jitter_s: float = 0.0) -> None:
        for name, value in (("delay_s", delay_s), ("jitter_s", jitter_s)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"proxy {name} must be finite and >= 0 s, got {value!r}")
        with self._lock:
            self._delay, self._jitter = delay_s, jitter_s

    def cut(self) -> None:
        """Close every connection and refuse new ones until ``heal``."""
        with self._lock:
            listener, self._listener = self._listener, None
            connections, self._connections = self._connections, []
        if listener is not None:
            _close(listener)  # shutdown first: a listening socket stops taking connections
        for conn in connections:
            _close(conn)

    def heal(self) -> None:
        """Accept connections again, on the same port."""
        with self._lock:
            if self._listener is not None or self._closed.is_set():
                return
        listener = self._listen(self.port)
        with self._lock:
            self._listener = listener
        self._accepting()

    def close(self) -> None:
        self._closed.set()
        self.cut()
        for thread in self._threads:
            thread.join(timeout=2.0)

    def __enter__(self) -> LinkProxy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------

    def _listen(self, port: int) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((self.host, port))
        listener.listen(16)
        listener.settimeout(POLL_S)
        return listener

    def _spawn(self, target, *args) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True)
        thread.start()
        self._threads = [t for t in self._threads if t.is_alive()] + [thread]

    def _accepting(self) -> None:
        self._spawn(self._accept_loop, self._listener)

    def _accept_loop(self, listener: socket.socket) -> None:
        while not self._closed.is_set():
            try:
                client, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return  # cut or closed
            try:
                upstream = socket.create_connection((self.host, self.target_port), timeout=2.0)
            except OSError:
                _close(client)
                continue
            with self._lock:
                if self._listener is not listener:  # cut meanwhile
                    _close(client)
                    _close(upstream)
                    return
                self._connections += [client, upstream]
                self.connections += 1
            for conn in (client, upstream):
                conn.settimeout(None)  # blocking; reads wait in select, cuts shut them down
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._pipe(client, upstream)
            self._pipe(upstream, client)

    def _pipe(self, source: socket.socket, sink: socket.socket) -> None:
        chunks: queue.Queue[tuple[float, bytes] | None] = queue.Queue()
        self._spawn(self._read, source, sink, chunks)
        self._spawn(self._write, source, sink, chunks)

    def _release_at(self, last: float) -> float:
        with self._lock:
            delay = self._delay + self._jitter * float(self._rng.random())
        return max(last, time.monotonic() + delay)

    def _read(self, source: socket.socket, sink: socket.socket, chunks: queue.Queue) -> None:
        last = 0.0
        while not self._closed.is_set():
            try:
                readable, _, _ = select.select([source], [], [], POLL_S)
                if not readable:
                    continue
                data = source.recv(CHUNK_BYTES)
            except (OSError, ValueError):  # cut: closed under us
                break
            if not data:
                break
            last = self._release_at(last)
            chunks.put((last, data))
        chunks.put(None)

    def _write(self, source: socket.socket, sink: socket.socket, chunks: queue.Queue) -> None:
        while not self._closed.is_set():
            try:
                item = chunks.get(timeout=POLL_S)
            except queue.Empty:
                continue
            if item is None:
                break
            release, data = item
            wait = release - time.monotonic()
            if wait > 0 and self._closed.wait(wait):
                break
            try:
                sink.sendall(data)
            except OSError:
                break
        _close(source)
        _close(sink)


def _close(conn: socket.socket) -> None:
    try:
        conn.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    conn.close()
