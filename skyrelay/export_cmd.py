"""``skyrelay export``: the swarm's global trajectories as CSV, Parquet and GeoJSON.

    skyrelay export RUN_DIR --out traj                 # a `skyrelay fleet --work` folder
    skyrelay export --live --swarm deploy/swarm-3.toml --duration 60 --out traj

writes ``traj.csv``, ``traj.parquet`` (the same rows) and ``traj.geojson`` (footprints,
overlap polygons, zones, one LineString per global ID; ``analysis.geojson``). ``--mcap
OUT.mcap`` (with or without ``--out``) writes the run for Foxglove: the vehicles with their IDs
as a 3D scene, drones and vehicles as location fixes, footprints and overlaps as lines and as
a map layer (``analysis.foxglove``, ``skyrelay.mcap_export``). Columns, one
row per global ID and time (``analysis.global_tracks``): ``gid``, ``t`` (s, data time),
``x``, ``y`` (m, the swarm's ENU frame), ``lat``, ``lon`` (deg, only when the swarm file has
an origin, or with ``--origin``), ``s``, ``d`` (m, road frame), ``speed_kmh``,
``heading_deg`` (compass bearing), ``lane`` (0 = rightmost of its direction, -1 off the
road), ``moving`` (0/1), ``drone`` (whose sighting it is).

From a run folder every frame of the agents' ``tracks.csv`` is used, with each track's final
global ID. ``--live`` listens to the agents' track updates over Zenoh (every
``track_update_interval_s``, 1 s by default) for ``--duration`` wall seconds and keeps the
tracks that had a final global ID when they were sent (a provisional one may still change).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from agent.command import CliError

NAME = "export"
HELP = "write the global trajectories as CSV, Parquet and GeoJSON"
POLL_S = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", nargs="?", type=Path, help="a fleet run folder")
    parser.add_argument("--live", action="store_true",
                        help="listen to the swarm over Zenoh instead of reading a folder")
    parser.add_argument("--swarm", help="--live: the swarm file (its agents' endpoints)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="--live: Zenoh endpoint of an agent (repeatable)")
    parser.add_argument("--duration", type=float, metavar="S", help="--live: wall seconds")
    parser.add_argument("--origin", metavar="LAT,LON[,ALT]",
                        help="ENU origin for lat/lon when the swarm file has none")
    parser.add_argument("--out", type=Path, metavar="PREFIX",
                        help="writes PREFIX.csv, PREFIX.parquet and PREFIX.geojson")
    parser.add_argument("--mcap", type=Path, metavar="OUT.mcap",
                        help="writes the run as MCAP for Foxglove (scene, fixes, map)")


def write_csv(columns: dict[str, np.ndarray], path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        values = [c.astype(np.int64).tolist() if c.dtype == bool else c.tolist()
                  for c in columns.values()]
        writer.writerows(zip(*values))


def write_parquet(columns: dict[str, np.ndarray], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({k: pa.array(v) for k, v in columns.items()}), path)


def export(trajectories, swarm, prefix: Path) -> list[Path]:
    from analysis.geojson import swarm_geojson

    prefix.parent.mkdir(parents=True, exist_ok=True)
    paths = [prefix.with_name(prefix.name + ext) for ext in (".csv", ".parquet", ".geojson")]
    columns = trajectories.columns()
    write_csv(columns, paths[0])
    write_parquet(columns, paths[1])
    paths[2].write_text(json.dumps(swarm_geojson(swarm, trajectories)) + "\n", encoding="utf-8")
    return paths


def origin_arg(text: str) -> tuple[float, float, float]:
    """``--origin LAT,LON[,ALT]`` as a checked origin (``CliError`` naming the bad value)."""
    from handover.topology import check_origin

    try:
        values = [float(v) for v in text.split(",")]
        if len(values) not in (2, 3):
            raise ValueError("want LAT,LON or LAT,LON,ALT")
        return check_origin(tuple(values + [0.0] * (3 - len(values))))
    except ValueError as e:
        raise CliError(f"--origin {text!r}: {e}") from e


def live_rows(listener, duration_s: float):
    """Every track with a final global ID in the track updates received for ``duration_s``."""
    from analysis.global_tracks import TrackRows
    from handover.messages import TrackUpdate

    cols: dict[str, list] = {k: [] for k in ("drone", "t", "local_id", "gid", "x", "y",
                                             "speed_mps", "heading_rad", "moving")}
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for item in listener.poll():
            if not isinstance(item, TrackUpdate):
                continue
            for s in item.tracks:
                if s.gid and not s.provisional:
                    for key, value in zip(cols, (item.sender, item.t, s.local_id, s.gid, s.x,
                                                 s.y, s.speed, s.heading, s.moving)):
                        cols[key].append(value)
        time.sleep(POLL_S)
    return TrackRows(**{k: np.array(v) for k, v in cols.items()})


def _live(args):
    from agent.config import ConfigError, load_swarm_file
    from protocol.zenoh_bus import SwarmListener, ZenohOpenError

    if not args.swarm:
        raise CliError("--live needs --swarm SWARM.toml (the road and footprints to export)")
    if args.duration is None or not args.duration > 0:
        raise CliError(f"--live needs --duration S > 0, got {args.duration!r}")
    try:
        swarm = load_swarm_file(args.swarm)
    except ConfigError as e:
        raise CliError(str(e)) from e
    connect = args.connect or [a.endpoint for _, a in sorted(swarm.agents.items()) if a.endpoint]
    if not connect:
        raise CliError("nothing to connect to: give --connect ENDPOINT or agent endpoints")
    try:
        listener = SwarmListener(swarm.name, connect)
    except (ValueError, ZenohOpenError) as e:
        raise CliError(str(e)) from e
    try:
        return live_rows(listener, args.duration), swarm
    finally:
        listener.close()


def run(args: argparse.Namespace) -> int:
    from analysis.global_tracks import global_trajectories

    if args.live == (args.run_dir is not None):
        raise CliError("give a run folder or --live, one of the two")
    if args.out is None and args.mcap is None:
        raise CliError("nothing to write: give --out PREFIX, --mcap OUT.mcap or both")
    epoch = None
    if args.live:
        rows, swarm = _live(args)
    else:
        from sim_fleet.fleet.run_dir import open_run

        run_dir = open_run(args.run_dir)
        rows, swarm = run_dir.rows(), run_dir.swarm
        epoch = run_dir.manifest.get("epoch_unix_s")
    if args.origin:
        swarm = replace(swarm, origin=origin_arg(args.origin))
    try:
        trajectories = global_trajectories(rows, swarm)
    except ValueError as e:
        raise CliError(str(e)) from e
    paths = export(trajectories, swarm, args.out) if args.out is not None else []
    if args.mcap is not None:
        paths.append(_export_mcap(swarm, trajectories, args.mcap, live=args.live, epoch=epoch))
    print(f"{len(trajectories)} rows, {len(trajectories.gids())} global IDs: "
          + ", ".join(str(p) for p in paths))
    return 0


def _export_mcap(swarm, trajectories, path: Path, live: bool, epoch: float | None) -> Path:
    """A live export's times are the agents' data clock, taken as unix seconds; a run
    folder's are the flight's, whose data time 0 is ``epoch`` (a replay's run.json), else the
    simulated telemetry's epoch."""
    from analysis.foxglove import run_messages
    from skyrelay.mcap_export import write_mcap

    if live:
        epoch = 0.0
    elif epoch is None:
        from sim_fleet.drones.recording import EPOCH_UNIX_S as epoch
    try:
        messages = run_messages(swarm, trajectories, epoch)
    except ValueError as e:
        raise CliError(f"--mcap {path}: {e}") from e
    write_mcap(messages, path)
    return path
