"""``skyrelay plan``: lay drones over recorded traffic and write their swarm file.

    skyrelay plan --trajectories junction.csv --out swarm.toml --picture plan.png
    skyrelay plan --roads block.osm --drones 6 --out swarm.toml

From a road map (a SUMO ``.net.xml`` or an OpenStreetMap ``.osm``:
``sim_fleet.traffic.net_import``) or a trajectory CSV (the format ``eval`` reads; its roads
fitted to the traffic where no map is given: one road along a corridor, motion frames over
anything that turns or crosses, ``sim_fleet.traffic.real_roads``), the number of drones and
the camera, it places the drones (along a corridor's road, or in the grid that covers the
traffic or the map's roads at about the lowest altitude: ``sim_fleet.planning``), computes
every footprint and overlap polygon from those poses, and writes the swarm file the agents
read, each agent with a Zenoh endpoint. ``--picture`` draws the plan.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agent.command import CliError
from skyrelay.export_cmd import origin_arg

NAME = "plan"
HELP = "lay drones over a road map or recorded traffic and write their swarm file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from sim_fleet.evaluation.eval_cmd import frame_size

    parser.add_argument("--trajectories", type=Path, metavar="FILE.csv",
                        help="recorded traffic (skyrelay trajectory CSV), ground metres (of "
                        "the map's frame where --roads is given too)")
    parser.add_argument("--roads", type=Path, metavar="MAP",
                        help="road map: SUMO .net.xml or OpenStreetMap .osm (netconvert "
                        "imports it), georeferenced to --origin (default: its centre)")
    parser.add_argument("--out", type=Path, required=True, metavar="SWARM.toml")
    parser.add_argument("--drones", type=int, default=None,
                        help="default: 3 along a corridor, 4 (a grid) over other traffic")
    parser.add_argument("--overlap", type=float, default=None, metavar="M",
                        help="least overlap of neighbouring footprints (default 50 / 30 m)")
    parser.add_argument("--camera", type=frame_size, default=(3840, 2160), metavar="WxH",
                        help="image size in pixels (default 3840x2160)")
    parser.add_argument("--hfov", type=float, default=84.0, metavar="DEG",
                        help="horizontal field of view (default 84)")
    parser.add_argument("--name", default="planned", help="swarm name (key expressions)")
    parser.add_argument("--base-port", type=int, default=7447,
                        help="agent i listens on tcp/127.0.0.1:<base-port + i>")
    parser.add_argument("--origin", metavar="LAT,LON[,ALT]",
                        help="the ground frame's geodetic origin, written to the file")
    parser.add_argument("--picture", type=Path, metavar="PLAN.png",
                        help="draw the traffic, footprints and overlaps")


def run(args: argparse.Namespace) -> int:
    from handover.camera import CameraSpec
    from handover.swarm_file import parse_swarm
    from handover.topology import TopologyError
    from sim_fleet.drones.swarm_layout import toml_text
    from sim_fleet.planning import plan_swarm
    from sim_fleet.traffic.net_import import import_roads
    from sim_fleet.traffic.real_roads import fit_roads
    from sim_fleet.traffic.trajectories import read_trajectory_csv

    if args.trajectories is None and args.roads is None:
        raise CliError("give --roads MAP, --trajectories FILE.csv or both")
    if args.trajectories is not None and not args.trajectories.is_file():
        raise CliError(f"cannot read trajectory file {args.trajectories}")
    origin = origin_arg(args.origin) if args.origin else None
    source = args.roads or args.trajectories
    try:
        camera = CameraSpec(*args.camera, args.hfov)
        traffic = read_trajectory_csv(args.trajectories) if args.trajectories else None
        if args.roads is not None:
            imported = import_roads(args.roads, origin)
            roads, zones, origin = imported.network, imported.zones, imported.origin
            fit = f"map {args.roads.name}, {len(roads.segments)} roads"
        else:
            roads, zones, fit = fit_roads(traffic)
        plan = plan_swarm(traffic, roads, zones, args.drones, args.overlap, camera=camera,
                          name=args.name, base_port=args.base_port, origin=origin)
        swarm = parse_swarm(plan.mapping)
    except (ValueError, TopologyError) as error:  # a bad file, camera or layout
        raise CliError(f"{source}: {error}") from None
    args.out.write_text(toml_text(plan.mapping), encoding="utf-8")
    layout = plan.layout
    where = (layout.describe() if hasattr(layout, "describe")
             else f"along the road at {layout.altitude_m:.0f} m, overlap {layout.overlap_m:g} m")
    print(f"wrote {args.out}: {len(swarm.agents)} drones {where}, roads: {fit}, "
          f"{len(swarm.edges)} edges")
    if args.picture:
        _draw(args.picture, traffic, swarm)
        print(f"wrote {args.picture}")
    return 0


def _draw(path: Path, traffic, swarm) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(8, 6), dpi=120)
    if traffic is not None:
        step = max(1, len(traffic) // 20_000)  # a sample is enough to show the streams
        ax.scatter(traffic.x[::step], traffic.y[::step], s=0.5, c="0.6", label="traffic")
    for road_id, frame in swarm.roads.segments.items():
        if road_id not in swarm.roads.unbounded:
            ax.plot(*frame.centreline.T, "k--", lw=0.8)
    for edge in swarm.edges:
        ax.fill(*np.asarray(edge.polygon.exterior.coords).T, alpha=0.12, color="tab:orange")
    for agent in swarm.agents:
        outline = np.asarray(swarm.footprint(agent).exterior.coords)
        ax.plot(*outline.T, lw=1.2)
        centre = outline[:-1].mean(axis=0)
        ax.annotate(agent, centre, ha="center", fontsize=9, weight="bold")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title(f"{swarm.name}: {len(swarm.agents)} drones, {len(swarm.edges)} edges "
                 "(overlaps shaded)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
