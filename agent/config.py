"""Loading configuration files at the edge: TOML in, validated frozen objects out.

Every problem with a file (unreadable, not TOML, invalid content, a bad ``[handover]``,
``[network]`` or ``[telemetry]`` value) raises ``ConfigError`` whose message starts with the
file name and says why, so a bad file stops an agent before anything starts.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from handover.swarm_file import parse_swarm
from handover.topology import Swarm, TopologyError
from protocol.network import NetworkParams


class ConfigError(Exception):
    """A configuration file cannot be used; the message names the file and the reason."""


@dataclass(frozen=True)
class TelemetrySettings:
    """A swarm file's ``[telemetry]`` table: ``key_file`` (the MAVLink 2 signing key of every
    drone's link, ``agent.mavlink_key``; a relative path is from the swarm file's folder),
    ``max_pose_age_s`` and ``first_pose_wait_s`` (``agent.pose_feed.PoseFeedParams``); None
    where the table leaves them out."""

    key_file: str | None = None
    max_pose_age_s: float | None = None
    first_pose_wait_s: float | None = None


def telemetry_settings(swarm: Swarm, swarm_path: str | os.PathLike[str]) -> TelemetrySettings:
    """The ``[telemetry]`` table of the swarm file at ``swarm_path``; ``ConfigError`` naming
    the file and the key when a value is bad."""
    name = os.fspath(swarm_path)
    table = swarm.telemetry
    for key in table:
        if key not in _TELEMETRY_KEYS:
            raise ConfigError(f"{name}: [telemetry] unknown key {key!r} (expected: "
                              f"{', '.join(_TELEMETRY_KEYS)})")
    key_file = table.get("key_file")
    if key_file is not None:
        if not (isinstance(key_file, str) and key_file.strip()):
            raise ConfigError(f"{name}: [telemetry] key_file must be a path, got {key_file!r}")
        folder = os.path.dirname(os.path.abspath(name))
        key_file = os.path.join(folder, os.path.expanduser(key_file))
    bounds = {}
    for key in ("max_pose_age_s", "first_pose_wait_s"):
        value = table.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(value) or value < 0):
            raise ConfigError(f"{name}: [telemetry] {key} must be a number >= 0 s, "
                              f"got {value!r}")
        bounds[key] = None if value is None else float(value)
    return TelemetrySettings(key_file, **bounds)


_TELEMETRY_KEYS = ("key_file", "max_pose_age_s", "first_pose_wait_s")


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
    telemetry_settings(swarm, name)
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
