"""The drones' pose and timing errors: the model's statistics against its parameters, the
presets and the command line, and the believed pose reaching the agent through MAVLink."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.telemetry import TelemetryReader
from sim_fleet.drones.pose_error import (
    PoseErrorParams, believed_track, gauss_markov, latencies, parse_pose_error)
from sim_fleet.drones.poses import PoseTrack
from sim_fleet.drones.recording import EPOCH_UNIX_S, telemetry_emitter
from sim_fleet.world import WorldConfig, build_world
from skyrelay.cli import main as cli

ONLY = PoseErrorParams.none()


def straight_track(duration_s: float = 60.0, rate_hz: float = 10.0) -> PoseTrack:
    """A drone flying east at 10 m/s, climbing 1 m/s and turning 0.1 rad/s."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    return PoseTrack(t, 10.0 * t, np.zeros_like(t), 100.0 + t, 0.1 * t - 1.0)


def test_gauss_markov_bias_wanders_with_its_std_and_time_constant():
    std, tau, step = 1.5, 300.0, 30.0
    t = np.arange(0.0, 20_000 * step, step)  # 2 000 time constants
    x = gauss_markov(t, std, tau, np.random.default_rng(4))
    assert np.std(x) == pytest.approx(std, rel=0.08)
    lag = round(tau / step)
    assert np.corrcoef(x[:-lag], x[lag:])[0, 1] == pytest.approx(math.exp(-1.0), abs=0.06)
    # One step apart it has barely moved: a bias, not noise.
    assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(math.exp(-step / tau), abs=0.02)


def test_latency_is_uniform_within_its_jitter_around_its_mean():
    params = PoseErrorParams(latency_s=0.1, latency_jitter_s=0.05)
    lat = latencies(20_000, params, np.random.default_rng(1))
    assert lat.min() >= 0.05 and lat.max() <= 0.15
    assert lat.mean() == pytest.approx(0.1, abs=0.002)
    assert np.std(lat) == pytest.approx(0.05 / math.sqrt(3.0), rel=0.03)


def test_latency_reports_the_pose_of_that_long_ago():
    true = straight_track()
    params = PoseErrorParams(**{**ONLY.__dict__, "latency_s": 0.1, "latency_jitter_s": 0.05})
    believed = believed_track(true, params, np.random.default_rng(2))
    late = (true.x - believed.x)[1:] / 10.0  # from the first frame on, poses exist before
    assert late.min() >= 0.05 - 1e-9 and late.max() <= 0.15 + 1e-9
    assert late.mean() == pytest.approx(0.1, abs=0.01)
    np.testing.assert_allclose((true.altitude_m - believed.altitude_m)[1:], late, atol=1e-9)


def test_compass_bias_is_fixed_within_its_range_with_a_random_sign_plus_jitter():
    true = straight_track()
    params = PoseErrorParams(**{**ONLY.__dict__, "compass_bias_deg": (1.0, 3.0),
                                "compass_jitter_deg": 0.2})
    biases = []
    for seed in range(40):
        believed = believed_track(true, params, np.random.default_rng(seed))
        error = np.degrees(np.angle(np.exp(1j * (believed.yaw_rad - true.yaw_rad))))
        assert np.std(error) == pytest.approx(0.2, rel=0.15)
        biases.append(float(np.mean(error)))
    sizes = np.abs(biases)
    assert sizes.min() >= 1.0 - 0.05 and sizes.max() <= 3.0 + 0.05
    assert 10 <= sum(b > 0 for b in biases) <= 30  # either sign


def test_gnss_and_baro_errors_have_their_sizes_across_drones():
    true = straight_track(duration_s=2.0)
    params = PoseErrorParams(**{**ONLY.__dict__, "gnss_bias_m": 1.5, "gnss_noise_m": 0.1,
                                "baro_bias_m": 1.0})
    errors = [believed_track(true, params, np.random.default_rng(s)) for s in range(400)]
    dx = np.array([b.x - true.x for b in errors])
    dy = np.array([b.y - true.y for b in errors])
    horizontal_rms = math.sqrt(float(np.mean(dx[:, 0] ** 2 + dy[:, 0] ** 2)))
    assert horizontal_rms == pytest.approx(1.5, rel=0.1)
    # Over 2 s the bias stands still: what moves is the white noise (sqrt 2: two samples).
    assert np.std(np.diff(dx, axis=1)) == pytest.approx(0.1 * math.sqrt(2.0), rel=0.1)
    dz = np.array([b.altitude_m[0] - true.altitude_m[0] for b in errors])
    assert np.std(dz) == pytest.approx(1.0, rel=0.1)


def test_no_error_is_the_true_track_itself():
    true = straight_track()
    assert believed_track(true, ONLY, np.random.default_rng(0)) is true


@pytest.mark.parametrize("text, gnss, check", [
    ("standard", "standard", lambda p: p == PoseErrorParams()),
    ("none", "rtk", lambda p: p.is_none),
    ("standard", "rtk", lambda p: p.gnss_bias_m == 0.02 and p.compass_bias_deg == (1.0, 3.0)),
    ("2", "standard", lambda p: p.gnss_bias_m == 3.0 and p.latency_s == 0.2),
    ("none,gnss_bias_m=3", "standard", lambda p: p.gnss_bias_m == 3.0 and p.latency_s == 0.0),
    ("none,compass_bias_deg=5", "standard", lambda p: p.compass_bias_deg == (5.0, 5.0)),
    ("0,compass_bias_deg=1:3,latency_s=0.4", "standard",
     lambda p: p.compass_bias_deg == (1.0, 3.0) and p.latency_s == 0.4 and p.gnss_bias_m == 0),
])
def test_pose_error_specs(text, gnss, check):
    assert check(parse_pose_error(text, gnss))


@pytest.mark.parametrize("argv, message", [
    (["--pose-error", "huge"], "--pose-error 'huge'"),
    (["--pose-error", "-1"], "factor must be a finite number >= 0, got -1.0"),
    (["--pose-error", "none,wind=3"], "'wind=3' is not NAME=VALUE"),
    (["--pose-error", "none,latency_s=soon"], "latency_s needs a number, got 'soon'"),
    (["--pose-error", "none,compass_bias_deg=3:1"], "compass_bias_deg must be (lo, hi)"),
    (["--gnss", "ppp"], "unknown GNSS receiver 'ppp'"),
])
@pytest.mark.parametrize("command", ["eval", "fleet"])
def test_a_bad_pose_error_or_gnss_gives_one_line_and_exit_2(command, argv, message, capsys):
    assert cli([command, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_the_agent_reads_the_believed_pose_from_the_drones_mavlink(tmp_path):
    world = build_world(WorldConfig(scenario="overtaking", duration_s=5.0, seed=3))
    agent = sorted(world.swarm.agents)[1]
    true, believed = world.poses[agent], world.believed_poses[agent]
    offset = np.hypot(believed.x - true.x, believed.y - true.y)
    assert offset.min() > 0.0  # the standard errors are on by default
    path = tmp_path / "uav.tlog"
    telemetry_emitter(world, 1).write_tlog(path, believed.t, believed.poses())
    with TelemetryReader(str(path), world.swarm.origin) as reader:
        reader.poll()
        for k in range(0, len(believed), 7):
            read = reader.pose_at(EPOCH_UNIX_S + float(believed.t[k]))
            want = believed.pose(k)
            assert (read.x, read.y, read.altitude_m) == pytest.approx(
                (want.x, want.y, want.altitude_m), abs=1e-3)
            assert read.yaw_rad == pytest.approx(want.yaw_rad, abs=1e-5)
