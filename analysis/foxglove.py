"""A run as Foxglove messages: the scene, the location fixes and the map of a swarm's tracks.

    topic            schema                 what
    /swarm/scene     foxglove.SceneUpdate   footprints and overlap polygons as line loops, once
    /swarm/map       foxglove.GeoJSON       the same and the trajectories (``analysis.geojson``)
    /vehicles/scene  foxglove.SceneUpdate   per time step, each vehicle a box labelled with its
                                            global ID and speed, for one step and a half
    /vehicles/fix    foxglove.LocationFix   each global trajectory row, ``frame_id`` its ID
    /drones/fix      foxglove.LocationFix   each drone's nominal position, once per second

The scene is in the swarm's ENU metres (frame ``swarm``: x east, y north); the fixes need
lat/lon, hence the swarm's origin. Messages are JSON with Foxglove's schema names (Foxglove
recognises its types by name; the schemas here describe the fields written). Times are data
times plus ``epoch_unix_s``. Pure: ``skyrelay.mcap_export`` writes the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from analysis.colours import gid_colour
from analysis.geojson import swarm_geojson
from analysis.global_tracks import GlobalTrajectories
from handover.geodesy import enu_to_geodetic
from handover.topology import Swarm

FRAME_ID = "swarm"
VEHICLE_SIZE_M = (4.5, 1.8, 1.5)  # a car's box: length along its heading, width, height
LABEL_FONT_PX = 14.0
DRONE_FIX_STEP_S = 1.0
FOOTPRINT_RGBA = (0.3, 0.7, 1.0, 1.0)
OVERLAP_RGBA = (1.0, 0.84, 0.0, 1.0)
WHITE = (1.0, 1.0, 1.0, 1.0)
LINE_LOOP = 1  # foxglove.LineType


@dataclass(frozen=True)
class Message:
    topic: str
    log_time_ns: int  # unix ns: the data time plus the epoch
    data: dict


def _message(topic: str, when: dict, data: dict) -> Message:
    return Message(topic, when["sec"] * 1_000_000_000 + when["nsec"], data)


def _object(**properties) -> dict:
    return {"type": "object", "properties": properties}


NUMBER, STRING = {"type": "number"}, {"type": "string"}
TIME = _object(sec={"type": "integer", "minimum": 0}, nsec={"type": "integer", "minimum": 0})
VECTOR3 = _object(x=NUMBER, y=NUMBER, z=NUMBER)
POSE = _object(position=VECTOR3, orientation=_object(x=NUMBER, y=NUMBER, z=NUMBER, w=NUMBER))
COLOR = _object(r=NUMBER, g=NUMBER, b=NUMBER, a=NUMBER)
_LINE = _object(type={"type": "integer"}, pose=POSE, thickness=NUMBER,
                scale_invariant={"type": "boolean"}, points={"type": "array", "items": VECTOR3},
                color=COLOR)
_CUBE = _object(pose=POSE, size=VECTOR3, color=COLOR)
_TEXT = _object(pose=POSE, billboard={"type": "boolean"}, font_size=NUMBER,
                scale_invariant={"type": "boolean"}, color=COLOR, text=STRING)
_ENTITY = _object(timestamp=TIME, frame_id=STRING, id=STRING, lifetime=TIME,
                  frame_locked={"type": "boolean"},
                  metadata={"type": "array", "items": _object(key=STRING, value=STRING)},
                  lines={"type": "array", "items": _LINE},
                  cubes={"type": "array", "items": _CUBE},
                  texts={"type": "array", "items": _TEXT})
SCHEMAS = {
    "foxglove.SceneUpdate": _object(
        deletions={"type": "array", "items": _object(timestamp=TIME, type={"type": "integer"},
                                                     id=STRING)},
        entities={"type": "array", "items": _ENTITY}),
    "foxglove.LocationFix": _object(
        timestamp=TIME, frame_id=STRING, latitude=NUMBER, longitude=NUMBER, altitude=NUMBER,
        position_covariance={"type": "array", "items": NUMBER},
        position_covariance_type={"type": "integer"}),
    "foxglove.GeoJSON": _object(geojson=STRING),
}
TOPICS = {"/swarm/scene": "foxglove.SceneUpdate", "/swarm/map": "foxglove.GeoJSON",
          "/vehicles/scene": "foxglove.SceneUpdate", "/vehicles/fix": "foxglove.LocationFix",
          "/drones/fix": "foxglove.LocationFix"}


def stamp(t_unix_s: float) -> dict:
    if not (math.isfinite(t_unix_s) and t_unix_s >= 0):
        raise ValueError(f"foxglove time must be a finite unix time >= 0 s, got {t_unix_s!r}")
    ns = round(t_unix_s * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _rgba(values) -> dict:
    return dict(zip("rgba", (float(v) for v in values)))


def _pose(x: float, y: float, z: float = 0.0, yaw_rad: float = 0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2),
                            "w": math.cos(yaw_rad / 2)}}


def _loop(ring: np.ndarray, rgba, thickness_px: float) -> dict:
    ring = np.asarray(ring, dtype=float)[:-1]  # shapely closes rings; a loop closes itself
    return {"type": LINE_LOOP, "pose": _pose(0.0, 0.0), "thickness": thickness_px,
            "scale_invariant": True, "color": _rgba(rgba),
            "points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in ring]}


def _entity(entity_id: str, when: dict, lifetime_s: float = 0.0, **content) -> dict:
    return {"timestamp": when, "frame_id": FRAME_ID, "id": entity_id,
            "lifetime": stamp(lifetime_s), "frame_locked": False, "metadata": [],
            "lines": [], "cubes": [], "texts": [], **content}


def swarm_scene(swarm: Swarm, when: dict) -> dict:
    """Each drone's footprint (blue, named) and each edge's overlap polygon (yellow)."""
    entities = []
    for agent in sorted(swarm.agents):
        ring = np.asarray(swarm.footprint(agent).exterior.coords)
        pose = swarm.agents[agent].pose
        entities.append(_entity(
            f"footprint/{agent}", when, lines=[_loop(ring, FOOTPRINT_RGBA, 2.0)],
            texts=[{"pose": _pose(pose.x, pose.y), "billboard": True,
                    "font_size": LABEL_FONT_PX, "scale_invariant": True,
                    "color": _rgba(FOOTPRINT_RGBA), "text": agent}]))
    for edge in swarm.edges:
        ring = np.asarray(edge.polygon.exterior.coords)
        zones = ",".join(map(str, edge.zones))
        entities.append(_entity(f"overlap/{edge.name}", when,
                                lines=[_loop(ring, OVERLAP_RGBA, 2.0)],
                                metadata=[{"key": "zones", "value": zones}]))
    return {"deletions": [], "entities": entities}


def _fix(when: dict, frame_id: str, lat: float, lon: float, alt: float) -> dict:
    return {"timestamp": when, "frame_id": frame_id, "latitude": float(lat),
            "longitude": float(lon), "altitude": float(alt), "position_covariance": [0.0] * 9,
            "position_covariance_type": 0}


def vehicle_scenes(tr: GlobalTrajectories, epoch_unix_s: float) -> list[Message]:
    """One scene per distinct time: a box and a label per vehicle seen then."""
    order = np.lexsort((tr.gid, tr.t))
    times = tr.t[order]
    steps = np.diff(np.unique(times))
    lifetime_s = 1.5 * float(np.median(steps)) if len(steps) else 1.0
    out = []
    starts = np.flatnonzero(np.r_[True, times[1:] != times[:-1]])
    for a, b in zip(starts, np.r_[starts[1:], len(times)]):
        t = float(times[a])
        when = stamp(epoch_unix_s + t)
        entities = []
        for i in order[a:b].tolist():
            gid = str(tr.gid[i])
            yaw = math.radians(90.0 - float(tr.heading_deg[i]))  # compass bearing -> ENU
            rgba = (*gid_colour(gid), 1.0)
            speed = float(tr.speed_kmh[i])
            label = f"{gid}  {speed:.0f} km/h" + ("" if tr.moving[i] else " stopped")
            entities.append(_entity(
                gid, when, lifetime_s,
                cubes=[{"pose": _pose(tr.x[i], tr.y[i], VEHICLE_SIZE_M[2] / 2, yaw),
                        "size": dict(zip("xyz", VEHICLE_SIZE_M)), "color": _rgba(rgba)}],
                texts=[{"pose": _pose(tr.x[i], tr.y[i], VEHICLE_SIZE_M[2] + 1.0),
                        "billboard": True, "font_size": LABEL_FONT_PX,
                        "scale_invariant": True, "color": _rgba(WHITE), "text": label}],
                metadata=[{"key": "drone", "value": str(tr.drone[i])},
                          {"key": "speed_kmh", "value": f"{speed:.1f}"},
                          {"key": "lane", "value": str(int(tr.lane[i]))}]))
        out.append(_message("/vehicles/scene", when, {"deletions": [], "entities": entities}))
    return out


def run_messages(swarm: Swarm, tr: GlobalTrajectories, epoch_unix_s: float) -> list[Message]:
    """Every message of a run's export, in time order. ``ValueError`` without an origin or
    without rows."""
    if swarm.origin is None:
        raise ValueError("Foxglove's location fixes need lat/lon: the swarm file has no "
                         "origin (give --origin LAT,LON)")
    if len(tr) == 0:
        raise ValueError("no global trajectory rows to export")
    t0, t1 = float(tr.t.min()), float(tr.t.max())
    start = stamp(epoch_unix_s + t0)
    out = [_message("/swarm/scene", start, swarm_scene(swarm, start)),
           _message("/swarm/map", start, {"geojson": _geojson_text(swarm, tr)})]
    out += vehicle_scenes(tr, epoch_unix_s)
    lat, lon = (tr.lat, tr.lon) if tr.lat is not None else enu_to_geodetic(
        tr.x, tr.y, np.zeros(len(tr)), swarm.origin)[:2]
    alt0 = swarm.origin[2]
    for i in range(len(tr)):
        when = stamp(epoch_unix_s + float(tr.t[i]))
        out.append(_message("/vehicles/fix", when,
                            _fix(when, str(tr.gid[i]), lat[i], lon[i], alt0)))
    for agent in sorted(swarm.agents):
        pose = swarm.agents[agent].pose
        d_lat, d_lon, d_alt = enu_to_geodetic(pose.x, pose.y, pose.altitude_m, swarm.origin)
        for t in np.arange(t0, t1 + 1e-9, DRONE_FIX_STEP_S).tolist():
            when = stamp(epoch_unix_s + t)
            out.append(_message("/drones/fix", when, _fix(when, agent, d_lat, d_lon, d_alt)))
    out.sort(key=lambda m: m.log_time_ns)  # stable: the swarm's first at t0
    return out


def _geojson_text(swarm: Swarm, tr: GlobalTrajectories) -> str:
    return json.dumps(swarm_geojson(swarm, tr))
