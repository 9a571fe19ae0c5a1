"""The live web map's server: ``skyrelay monitor --web [HOST:]PORT``.

Python's ``ThreadingHTTPServer`` in a daemon thread, three routes:

    GET /              the page (agent/web/map.html: HTML, CSS and JS in one file, no CDN)
    GET /api/swarm     the swarm's geometry, once: roads, each drone's footprint, overlaps
    GET /api/state     the live state (``agent.live_map.LiveMap.state``)

The page polls ``/api/state`` every 500 ms. The geometry comes from the swarm file; a monitor
given only a swarm name serves empty geometry and the page draws the vehicles alone. Roads
that are frames without edges (``RoadNetwork.unbounded``) are no carriageway and are left out.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from handover.road_network import RoadNetwork
from handover.topology import Swarm

DEFAULT_HOST = "127.0.0.1"
PAGE = Path(__file__).resolve().parent / "web" / "map.html"  # package data
NDIGITS = 2


def parse_web_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` to ``(host, port)``; ``ValueError`` naming the value otherwise."""
    host, sep, port_text = text.rpartition(":")
    host = host if sep else DEFAULT_HOST
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535 or (sep and not host):
        raise ValueError(f"--web must be [HOST:]PORT with a port 0..65535, got {text!r}")
    return host, int(port_text)


def _ring(coords) -> list[list[float]]:
    return [[round(x, NDIGITS), round(y, NDIGITS)] for x, y in coords]


def swarm_geometry(swarm: Swarm | None) -> dict:
    """Roads (bounded segments only), footprints per drone and overlap polygons per edge."""
    if swarm is None:
        return {"swarm": None, "roads": [], "footprints": [], "overlaps": []}
    roads: RoadNetwork = swarm.roads
    return {
        "swarm": swarm.name,
        "roads": [{"id": name, "width_m": frame.width_m, "centreline": _ring(frame.centreline)}
                  for name, frame in roads.segments.items() if name not in roads.unbounded],
        "footprints": [{"drone": a, "polygon": _ring(swarm.footprint(a).exterior.coords)}
                       for a in sorted(swarm.agents)],
        "overlaps": [{"edge": e.name, "polygon": _ring(e.polygon.exterior.coords)}
                     for e in swarm.edges],
    }


class WebMap:
    """Serves the page, the geometry and ``state()`` until ``close``."""

    def __init__(self, address: tuple[str, int], geometry: dict,
                 state: Callable[[], dict]) -> None:
        page = PAGE.read_bytes()
        geometry_bytes = json.dumps(geometry).encode()

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(page, "text/html; charset=utf-8")
                elif path == "/api/swarm":
                    self._send(geometry_bytes, "application/json")
                elif path == "/api/state":
                    self._send(json.dumps(state()).encode(), "application/json")
                else:
                    self.send_error(HTTPStatus.NOT_FOUND, f"no such page: {path}")

            def _send(self, body: bytes, content_type: str) -> None:
                self.send_response(HTTPStatus.OK)
                self.send_header("Content-Type", content_type)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format, *args) -> None:  # noqa: A002
                pass  # a request per 500 ms per open page: not for the monitor's output

        try:
            self._server = ThreadingHTTPServer(address, Handler)
        except OSError as e:
            raise ValueError(f"--web {address[0]}:{address[1]}: cannot listen: "
                             f"{e.strerror or e}") from e
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True,
                                        name="skyrelay-web-map")
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5.0)
