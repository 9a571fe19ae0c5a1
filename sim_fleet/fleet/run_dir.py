"""A fleet run's folder, re-opened: its swarm, its world settings, what the agents wrote.

    <run>/run.json          the world's settings (``sim_fleet.fleet.launcher.run_manifest``)
    <run>/swarm.toml        the swarm file the agents had
    <run>/agents/<id>/      tracks.csv, assignments.jsonl, summary.json (``agent_process``)

``skyrelay fleet --work DIR`` leaves such a folder; ``export``, ``od`` and ``render-run``
read it. ``skyrelay replay`` leaves one too, of recorded flights (``"replay": true``): no
world, so only ``export`` reads it. The world (ground truth, scene, poses) of a fleet run is
rebuilt from the settings: SUMO and every random draw are seeded, so it is the world the run
had.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from agent.command import CliError
from agent.config import ConfigError, load_swarm_file


# What a fleet run writes in its folder (``sim_fleet.fleet.launcher.Fleet``, ``render-run``):
# ``--overwrite`` removes these and nothing else, so a folder given by mistake loses no more.
RUN_FILES = ("run.json", "swarm.toml", "start", "dashboard.mp4", "dashboard.png")
RUN_FOLDERS = ("agents", "drones")
RUN_GLOBS = ("swarm.*.toml",)


def holds_run(path: Path) -> bool:
    """Whether ``path`` already has a fleet run's files (its settings or its agents')."""
    path = Path(path)
    return (path / "run.json").exists() or (path / "agents").is_dir()


def claim_run_folder(path: Path, overwrite: bool, option: str) -> None:
    """A folder for a new run: one that holds an earlier run is refused (its agents would
    restart on their old journals and the old tracks would be scored with the new), or with
    ``overwrite`` emptied of that run's files. ``ValueError`` names ``option`` (``--work``)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path}: not a folder")
    if holds_run(path):
        if not overwrite:
            raise ValueError(f"{option} {path} already holds a run (run.json, agents/); give "
                             f"--overwrite to replace it, or another folder")
        clear_run(path)


def clear_run(path: Path) -> None:
    """Remove a previous run's files from ``path`` (``RUN_FILES``, ``RUN_FOLDERS``)."""
    path = Path(path)
    for name in RUN_FOLDERS:
        shutil.rmtree(path / name, ignore_errors=True)
    for name in RUN_FILES:
        (path / name).unlink(missing_ok=True)
    for pattern in RUN_GLOBS:
        for old in path.glob(pattern):
            old.unlink()


@dataclass
class RunDir:
    path: Path
    manifest: dict
    swarm: object  # handover.topology.Swarm
    tracks: dict  # agent -> sim_fleet.evaluation.local_tracking.DroneTracks
    output: object  # sim_fleet.fleet.launcher.FleetOutput

    def rows(self):
        """The agents' local tracks with their final global IDs (``TrackRows``)."""
        from sim_fleet.evaluation.analysis_inputs import stage_rows

        return stage_rows(self.tracks, self.output.all_gids())

    def world_config(self):
        from sim_fleet.drones.noise import DetectionNoise
        from sim_fleet.drones.pose_error import PoseErrorParams
        from sim_fleet.world import WorldConfig

        m = self.manifest
        if m.get("replay"):
            raise CliError(f"{self.path}: a replay of recorded flights (skyrelay replay) has no "
                           "ground truth; this needs a simulated run (skyrelay fleet)")
        try:
            noise = DetectionNoise(**{k: tuple(v) if isinstance(v, list) else v
                                      for k, v in m.get("noise", {}).items()})
            # A run from before pose errors had exact poses.
            pose_error = (PoseErrorParams(**{k: tuple(v) if isinstance(v, list) else v
                                             for k, v in m["pose_error"].items()})
                          if "pose_error" in m else PoseErrorParams.none())
            return WorldConfig(scenario=m["scenario"], duration_s=m["duration_s"],
                               seed=m["seed"], drones=m["drones"], overlap_m=m["overlap_m"],
                               misalign_m=m["misalign_m"], noise=noise,
                               pose_error=pose_error,
                               trajectories=Path(m["trajectories"]) if m.get("trajectories")
                               else None)
        except (KeyError, TypeError, ValueError) as e:
            raise CliError(f"{self.path / 'run.json'}: bad run settings: {e}") from e

    def build_world(self):
        from sim_fleet.world import build_world

        return build_world(self.world_config())


def open_run(path: Path) -> RunDir:
    """Read a run folder; ``CliError`` naming what is missing or unreadable."""
    from sim_fleet.fleet.fleet_results import read_output, station_tracks, with_reliefs_merged

    path = Path(path)
    manifest_path = path / "run.json"
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except OSError as e:
        raise CliError(f"{path}: not a fleet run folder (cannot read run.json: "
                       f"{e.strerror or e})") from e
    except ValueError as e:
        raise CliError(f"{manifest_path}: not JSON: {e}") from e
    if not isinstance(manifest, dict) or not isinstance(manifest.get("agents"), list):
        raise CliError(f"{manifest_path}: no agents list")
    tolerance = max(5.0, float(manifest.get("misalign_m", 0.0)) + 1.0)  # as the fleet's
    try:
        swarm = load_swarm_file(path / "swarm.toml", footprint_tolerance_m=tolerance)
    except ConfigError as e:
        raise CliError(str(e)) from e
    dirs = {a: path / "agents" / a for a in manifest["agents"]}
    relief_dirs = {r: path / "agents" / r for r in swarm.reliefs}  # a swap's (docs/relief.md)
    tracks = {}
    for agent, out_dir in dirs.items():
        try:
            tracks[agent] = station_tracks(out_dir, agent, {
                r: d for r, d in relief_dirs.items() if swarm.reliefs[r] == agent})
        except OSError as e:
            raise CliError(f"{out_dir / 'tracks.csv'}: cannot read: {e.strerror or e}") from e
        except (KeyError, ValueError) as e:
            raise CliError(f"{out_dir / 'tracks.csv'}: bad tracks file: {e}") from e
    return RunDir(path, manifest, swarm, tracks,
                  with_reliefs_merged(read_output({**dirs, **relief_dirs}), swarm.reliefs))
