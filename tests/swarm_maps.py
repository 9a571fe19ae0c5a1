"""Swarm files the tests share (``from swarm_maps import``): the deployed corridor, and variants."""

from __future__ import annotations

import tomllib
from pathlib import Path

from handover.swarm_file import parse_swarm
from handover.topology import Swarm

SWARM_3 = Path(__file__).resolve().parents[1] / "deploy" / "swarm-3.toml"


def corridor_with_an_unbounded_road() -> Swarm:
    """The corridor as road ``main``, plus an unbounded frame ``frame`` with a zone of its own
    (``anywhere``): a map where every point lies on some road."""
    mapping = tomllib.loads(SWARM_3.read_text())
    road = mapping.pop("road")
    mapping["roads"] = [{"id": "main", **road},
                        {"id": "frame", "centreline": [[0, 50], [10, 50]], "width_m": 5.0,
                         "bounded": False}]
    for zone in mapping["zones"]:
        zone["road"] = "main"
    mapping["zones"].append({"id": "anywhere", "side": 0, "direction": 1, "road": "frame"})
    return parse_swarm(mapping)
