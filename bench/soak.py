"""Hours of running: the three-drone fleet over hours of data time, sped up, all of it flat.

    nice -n 10 .venv/bin/python -m bench.soak --hours 2 --speed 6 --plot docs/soak.png

Three real agent processes over Zenoh on loopback (``sim_fleet.fleet.launcher``, detections
mode) on free-flow lane traffic as in ``bench.fleet`` (120 m footprints, 40 m overlaps), for
``--hours`` of data time at ``--speed`` times real time. Each agent writes its sizes every
``--every`` wall seconds (``skyrelay agent --stats-every``, ``agent.agent_stats``): resident
memory, the journal's bytes on disk (it compacts itself: ``agent.journal``), its pending
offers, the engine's live tracks and copies of the upstreams' offers, the largest inbox a
step took in, and the bus's counters, whose differences give the message rates (per second
of data time).

Flat: over the last half of the run (the last hour of two), the least-squares slope of each
series, times an hour, is within ``FLAT_SHARE`` of its mean there or within its standard
deviation there (a trend smaller than the series' own noise: the journal saws between a few
KB and ``agent.journal.COMPACT_BYTES``, traffic comes in bursts), and at least
``FLAT_FLOOR``. The table gives, per series, the mean over the first and the last
half (all agents pooled; RSS per agent is the largest), the slope per hour and whether it is
flat; ``--plot`` draws every agent's series against data time.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from agent.agent_stats import STATS_FILE
from bench.markdown import markdown_table
from sim_fleet.fleet.launcher import Fleet, FleetConfig
from sim_fleet.traffic.lane_traffic import free_flow, road_length_for
from sim_fleet.traffic.trajectories import write_trajectory_csv
from sim_fleet.world import WorldConfig, build_world

FOOTPRINT_M, OVERLAP_M = 120.0, 40.0
# Agents read hours of detections and telemetry before they are ready: minutes when loaded.
STARTUP_S = 900.0
FLAT_SHARE = 0.10  # |slope| x 1 h within this share of the mean over the last half, or
FLAT_FLOOR = 1.0  # ... its standard deviation there, or this (counts about 0)

# series name -> its label (the rates are differences of the bus counters)
SERIES = {
    "rss_mb": "RSS (MB)",
    "journal_kb": "journal (KB)",
    "tracks": "live tracks",
    "pending_offers": "pending offers",
    "upstream_offers": "upstream offers held",
    "inbox_max": "largest inbox",
    "sent_per_s": "messages sent / data s",
    "received_per_s": "messages received / data s",
}


def columns(lines: list[dict]) -> dict[str, np.ndarray]:
    """One agent's stats lines as series against data time ``t_h`` (hours); the rates are
    per second of data time between consecutive lines (the first line has none)."""
    lines = [line for line in lines if line["t"] is not None and np.isfinite(line["t"])]
    t = np.array([line["t"] for line in lines], dtype=float)
    out = {"t_h": t / 3600.0,
           "rss_mb": np.array([line["rss_mb"] or np.nan for line in lines], dtype=float),
           "journal_kb": np.array([line["journal_bytes"] for line in lines]) / 1024.0}
    for name in ("tracks", "pending_offers", "upstream_offers", "inbox_max"):
        out[name] = np.array([line[name] for line in lines], dtype=float)
    dt = np.diff(t, prepend=np.nan)
    for name, counter in (("sent_per_s", "sent"), ("received_per_s", "delivered")):
        count = np.array([line[counter] for line in lines], dtype=float)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[name] = np.where(dt > 0, np.diff(count, prepend=np.nan) / dt, np.nan)
    return out


def slope_per_hour(t_h: np.ndarray, values: np.ndarray) -> float:
    keep = np.isfinite(values)
    if keep.sum() < 3 or np.ptp(t_h[keep]) == 0:
        return float("nan")
    return float(np.polyfit(t_h[keep], values[keep], 1)[0])


def summarise(per_agent: dict[str, dict[str, np.ndarray]]) -> list[dict]:
    """Per series: first-half and last-half means, the last half's slope per hour (the
    steepest agent's), and whether every agent's is flat (agents that stopped before the
    last half are left out)."""
    end_h = max(float(np.nanmax(c["t_h"])) for c in per_agent.values())
    half_h = end_h / 2
    rows = []
    for name, label in SERIES.items():
        first, last, slopes, flat = [], [], [], True
        for c in per_agent.values():
            early, late = c["t_h"] < half_h, c["t_h"] >= half_h
            if not late.any():  # an agent that stopped early: judged by the others
                continue
            first.append(np.nanmean(c[name][early]))
            mean_late = np.nanmean(c[name][late])
            last.append(mean_late)
            slope = slope_per_hour(c["t_h"][late], c[name][late])
            slopes.append(slope)
            noise = float(np.nanstd(c[name][late]))
            flat &= bool(abs(slope) <= max(FLAT_SHARE * abs(mean_late), noise, FLAT_FLOOR))
        pool = np.nanmax if name == "rss_mb" else np.nanmean
        rows.append({"series": name, "label": label, "first": float(pool(first)),
                     "last": float(pool(last)),
                     "slope_per_h": max(slopes, key=lambda s: abs(s) if np.isfinite(s) else -1),
                     "flat": flat})
    return rows


def table(rows: list[dict]) -> str:
    body = [["series", "first half", "last half", "slope / h (last half)", "flat"]]
    body += [[r["label"], f"{r['first']:.1f}", f"{r['last']:.1f}", f"{r['slope_per_h']:+.2f}",
              "yes" if r["flat"] else "NO"] for r in rows]
    return markdown_table(body, label_column=True)


def plot(per_agent: dict[str, dict[str, np.ndarray]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, figsize=(11, 10), sharex=True)
    for ax, (name, label) in zip(axes.flat, SERIES.items()):
        for agent, c in sorted(per_agent.items()):
            ax.plot(c["t_h"], c[name], lw=0.8, label=agent)
        ax.set_title(label, fontsize=10)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("data time (h)")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_soak(hours: float, speed: float, every_s: float, seed: int, work: Path,
             say=lambda line: print(line, file=sys.stderr, flush=True)) -> tuple[dict, dict]:
    """The fleet over ``hours`` of traffic; returns each agent's stats lines up to the last
    frame and the run's facts (exit codes, wall times, handovers, lag)."""
    duration = hours * 3600.0
    csv_path = work / "traffic.csv"
    t0 = time.time()
    say(f"soak: {duration:g} s of free-flow traffic, building the world")
    write_trajectory_csv(free_flow(road_length_for(3, FOOTPRINT_M, OVERLAP_M), duration,
                                   np.random.default_rng(seed)), csv_path)
    world = build_world(WorldConfig(duration_s=duration, seed=seed, drones=3,
                                    overlap_m=OVERLAP_M, trajectories=csv_path))
    built = time.time()
    config = FleetConfig(work / "fleet", speed=speed, startup_timeout_s=STARTUP_S,
                         common_args=("--stats-every", repr(float(every_s))))
    say(f"soak: world built in {built - t0:.0f} s; three agents at {speed:g}x "
        f"(about {duration / speed / 60:.0f} min)")
    with Fleet(world, config) as fleet:
        fleet.start()
        codes = fleet.wait()
        stats = {a: [json.loads(line) for line in
                     (r.out_dir / STATS_FILE).read_text(encoding="utf-8").splitlines()]
                 for a, r in fleet.runs.items()}
        summaries = {a: json.loads((r.out_dir / "summary.json").read_text(encoding="utf-8"))
                     for a, r in fleet.runs.items() if (r.out_dir / "summary.json").exists()}
    last_t = float(world.frame_times[-1])  # the drain after it is no steady state
    stats = {a: [line for line in lines if line["t"] is not None and line["t"] <= last_t]
             for a, lines in stats.items()}
    facts = {"codes": codes, "build_s": round(built - t0, 1),
             "run_s": round(time.time() - built, 1), "hours": hours, "speed": speed,
             "handovers": {a: s["handovers"] for a, s in summaries.items()},
             "max_lag_s": {a: s["max_lag_s"] for a, s in summaries.items()},
             "frames_skipped_late": {a: s["frames_skipped_late"] for a, s in summaries.items()}}
    return stats, facts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hours", type=float, default=2.0, help="data hours (default 2)")
    parser.add_argument("--speed", type=float, default=6.0, help="replay pace (default 6)")
    parser.add_argument("--every", type=float, default=5.0, metavar="S",
                        help="wall s between an agent's stats lines (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plot", type=Path, metavar="PNG")
    parser.add_argument("--json", type=Path, metavar="OUT", help="the stats lines and facts")
    parser.add_argument("--work", type=Path, metavar="DIR",
                        help="keep the run (agents' logs, journals, stats) in DIR (default: a "
                        "temporary folder, deleted)")
    args = parser.parse_args(argv)
    if not (args.hours > 0 and args.speed > 0 and args.every > 0):
        parser.error(f"--hours, --speed and --every must be > 0, got {args.hours!r}, "
                     f"{args.speed!r}, {args.every!r}")
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
        stats, facts = run_soak(args.hours, args.speed, args.every, args.seed, args.work)
    else:
        with tempfile.TemporaryDirectory(prefix="skyrelay-bench-soak-") as tmp:
            stats, facts = run_soak(args.hours, args.speed, args.every, args.seed, Path(tmp))
    per_agent = {a: columns(lines) for a, lines in stats.items()}
    rows = summarise(per_agent)
    print(f"soak: 3 drones, {args.hours:g} h of free-flow traffic at {args.speed:g}x "
          f"({facts['run_s'] / 60:.1f} min wall, world {facts['build_s']:.0f} s), exit codes "
          f"{facts['codes']}, handovers {facts['handovers']}, max lag {facts['max_lag_s']} s, "
          f"frames skipped late {facts['frames_skipped_late']}")
    print(table(rows))
    if args.plot:
        plot(per_agent, args.plot, f"bench.soak: 3 agents, {args.hours:g} h of data at "
             f"{args.speed:g}x ({facts['run_s'] / 60:.0f} min wall)")
    if args.json:
        args.json.write_text(json.dumps({"facts": facts, "rows": rows, "stats": stats}) + "\n",
                             encoding="utf-8")
    ok = all(r["flat"] for r in rows) and all(c == 0 for c in facts["codes"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
