"""Loading configuration files at the edge: TOML in, validated frozen objects out.

Every problem with a file (unreadable, not TOML, invalid content, a bad ``[handover]`` or
``[network]`` value) raises ``ConfigError`` whose message starts with the file name and says
why, so a bad file stops an agent before anything starts.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from typing import Any

from handover.swarm_file import parse_swarm
from handover.topology import Swarm, TopologyError
from protocol.network import NetworkParams


class ConfigError(Exception):
    """A configuration file cannot be used; the message names the file and the reason."""


def load_swarm_file(path: str | os.PathLike[str], *, footprint_tolerance_m: float = 5.0) -> Swarm:
    """Read and validate a swarm file (layout: ``handover.topology``).

    ``footprint_tolerance_m``: how far (m) an overlap polygon may reach outside a drone's
    nominal footprint.
    """
    name = os.fspath(path)
    try:
        with open(name, "rb") as f:
            mapping = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"{name}: cannot read swarm file: {e.strerror or e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{name}: TOML syntax error: {e}") from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"{name}: not UTF-8 text: {e}") from e
    return swarm_from_mapping(mapping, name, footprint_tolerance_m=footprint_tolerance_m)


def swarm_from_mapping(mapping: Mapping[str, Any], name: str, *,
                       footprint_tolerance_m: float = 5.0) -> Swarm:
    """The swarm of a parsed swarm file named ``name``, its pass-through tables checked too."""
    try:
        swarm = parse_swarm(mapping, footprint_tolerance_m=footprint_tolerance_m)
    except TopologyError as e:
        raise ConfigError(f"{name}: invalid swarm: {e}") from e
    try:
        NetworkParams.from_mapping(swarm.network)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{name}: [network] {e}") from e
    return swarm


def detector_spec(swarm: Swarm, agent_id: str, swarm_path: str | os.PathLike[str]) -> str | None:
    """The detector the swarm file names for ``agent_id`` (None: none named), with a relative
    ``yolo:PATH`` (and ``names=PATH`` option) made relative to the swarm file's folder, where
    a user keeps them."""
    spec = swarm.agents[agent_id].detector
    if spec is None:
        return None
    folder = os.path.dirname(os.path.abspath(os.fspath(swarm_path)))

    def placed(path: str) -> str:
        path = path.strip()
        return path if os.path.isabs(os.path.expanduser(path)) else os.path.join(folder, path)

    head, *options = spec.strip().split(";")
    kind, sep, model = head.partition(":")
    if kind == "yolo" and sep:
        head = f"yolo:{placed(model)}"
    for i, option in enumerate(options):
        key, sep, value = option.partition("=")
        if key.strip() == "names" and sep:
            options[i] = f"names={placed(value)}"
    return ";".join([head, *options])
