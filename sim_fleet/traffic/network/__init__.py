"""The corridor road network: its SUMO sources and the netconvert build.

The sources (``corridor.nod.xml``, ``corridor.edg.xml``) are in ground ENU metres and are built
with offset normalisation off, so SUMO coordinates are ground coordinates. ``build_network``
runs the netconvert of the eclipse-sumo wheel into a cache directory, once per content of the
sources (the file name carries their hash), and is deterministic.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import subprocess
from pathlib import Path

NETWORK_DIR = Path(__file__).resolve().parent
NODES_FILE = NETWORK_DIR / "corridor.nod.xml"
EDGES_FILE = NETWORK_DIR / "corridor.edg.xml"
VTYPES_FILE = NETWORK_DIR / "corridor.vtypes.xml"
NETCONVERT_OPTIONS = ("--offset.disable-normalization", "true", "--no-turnarounds", "true")
NETCONVERT_TIMEOUT_S = 60.0

EASTBOUND_EDGES = ("eb0", "eb1", "eb2", "eb3")
WESTBOUND_EDGES = ("wb0", "wb1", "wb2", "wb3")
SIDE_EDGES = ("side_in", "side_out")
# Route name -> edges. Main-road demand enters at the corridor's ends, side demand from the north.
ROUTES = {
    "eb_through": EASTBOUND_EDGES,
    "eb_turn_off": ("eb0", "eb1", "side_out"),
    "wb_through": WESTBOUND_EDGES,
    "wb_turn_off": ("wb0", "wb1", "side_out"),
    "side_to_east": ("side_in", "eb2", "eb3"),
    "side_to_west": ("side_in", "wb2", "wb3"),
}
# Bottleneck signal id -> the approach edge it stops (the other direction always has green).
BOTTLENECK_SIGNALS = {"sig_e": "eb2", "sig_w": "wb2"}
JUNCTION_SIGNAL = "junction"  # the side-road junction; its side approach is SIDE_EDGES[0]


def netconvert_binary() -> Path:
    """The netconvert executable installed by the eclipse-sumo wheel (package ``sumo``)."""
    spec = importlib.util.find_spec("sumo")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("the eclipse-sumo package (module 'sumo') is not installed")
    binary = Path(next(iter(spec.submodule_search_locations))) / "bin" / "netconvert"
    if not binary.is_file():
        raise RuntimeError(f"netconvert not found at {binary}")
    return binary


def build_network(cache_dir: Path) -> Path:
    """Path of the built ``.net.xml`` in ``cache_dir``, running netconvert if it is not there."""
    cache_dir = Path(cache_dir)
    digest = hashlib.sha256()
    for source in (NODES_FILE, EDGES_FILE):
        digest.update(source.read_bytes())
    digest.update(" ".join(NETCONVERT_OPTIONS).encode())
    digest.update(importlib.metadata.version("eclipse-sumo").encode())
    net = cache_dir / f"corridor-{digest.hexdigest()[:16]}.net.xml"
    if net.exists():
        return net
    cache_dir.mkdir(parents=True, exist_ok=True)
    partial = cache_dir / f".{net.name}.{os.getpid()}.partial"  # renamed once complete
    command = [
        str(netconvert_binary()),
        "--node-files",
        str(NODES_FILE),
        "--edge-files",
        str(EDGES_FILE),
        "--output-file",
        str(partial),
        *NETCONVERT_OPTIONS,
    ]
    done = subprocess.run(
        command, capture_output=True, text=True, check=False, timeout=NETCONVERT_TIMEOUT_S
    )
    if done.returncode != 0:
        raise RuntimeError(f"netconvert failed ({done.returncode}): {done.stderr.strip()}")
    os.replace(partial, net)
    return net
