"""The monitor's table and event stream (fed by an in-memory listener: what a SwarmListener's
``poll`` returns)."""

from __future__ import annotations

import io
import threading

from agent.monitor import Monitor, table_rows, watch
from handover.messages import Claim, Correction, PeerState, TrackState, TrackUpdate


class ScriptedListener:
    """Hands out one batch per poll, then nothing."""

    def __init__(self, batches) -> None:
        self.batches = list(batches)

    def poll(self):
        return self.batches.pop(0) if self.batches else []


class StepClock:
    def __init__(self, step_s: float) -> None:
        self.t, self.step_s = 0.0, step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


def vehicles(n: int, speed: float = 12.0, moving: bool = True):
    return tuple(TrackState(i, f"uav1-{i}", 10.0 * i, 0.0, speed, 0.0, moving)
                 for i in range(1, n + 1))


def test_a_standing_vehicle_reads_stopped_whatever_its_fresh_track_says():
    monitor = Monitor()
    monitor.ingest([TrackUpdate("uav1", 1.0, (TrackState(1, "uav1-1", 0, 0, 0.0, 0.0, True),
                                              TrackState(2, "uav1-2", 9, 0, 14.0, 0.0, True)))])
    rows = monitor.table().splitlines()
    assert "stopped" in rows[1] and "0.0" in rows[1]
    assert "moving" in rows[2]


def test_the_table_keeps_its_header_on_a_45_row_terminal_with_33_vehicles():
    monitor = Monitor()
    monitor.ingest([TrackUpdate("uav1", 1.0, vehicles(33))])
    rows = monitor.table(max_rows=table_rows(45)).splitlines()
    assert rows[0].startswith("global ID")
    assert len(rows) + 1 + 12 + 1 <= 45  # a blank line, 12 events and the cursor's line
    assert rows[-2].startswith("... ") and "more vehicles" in rows[-2]
    assert rows[-1].startswith("33 vehicles in view")
    shown = sum(r.startswith("uav1-") for r in rows)
    assert shown + int(rows[-2].split()[1]) == 33


def test_events_print_in_data_time_order_though_claims_arrive_out_of_it():
    late = [Claim("uav3", "uav2", "uav1-4", 12.0, 8)]  # decided later, entered earlier
    batches = [[Claim("uav2", "uav1", "uav1-1", 14.0, 3)], late,
               [PeerState("uav1", False)], [Claim("uav2", "uav1", "uav1-2", 13.0, 5)]]
    out = io.StringIO()
    watch(ScriptedListener(batches), Monitor(), threading.Event(), out=out,
          duration_s=3.0, clock=StepClock(0.1))
    lines = out.getvalue().splitlines()
    times = [float(line[2:].split()[0]) for line in lines if line.startswith("t=")]
    assert times == [12.0, 13.0, 14.0]
    assert len(lines) == 4 and "uav1 went away" in lines[-1]  # at the newest time seen


def test_a_provisional_id_is_marked_and_its_correction_printed_in_time_order():
    monitor = Monitor()
    guessed = TrackState(6, "uav1-9", 160.0, -1.75, 10.0, 0.0, True, True)
    batches = [[TrackUpdate("uav2", 10.5, (guessed,))],
               [Correction("uav2", 11.0, 6, "uav1-9", "uav1-3", 10.0)],
               [Claim("uav2", "uav1", "uav1-3", 10.0, 6)]]
    out = io.StringIO()
    watch(ScriptedListener(batches), monitor, threading.Event(), out=out,
          duration_s=3.0, clock=StepClock(0.1))
    lines = [line for line in out.getvalue().splitlines() if line.startswith("t=")]
    assert "handover uav1-3" in lines[0]
    assert "correction uav1-9 -> uav1-3 on uav2 (local track 6, entered at t=10.00)" in lines[1]
    rows = monitor.table().splitlines()
    assert rows[1].startswith("uav1-9?")
    assert "1 corrections" in rows[-1]
