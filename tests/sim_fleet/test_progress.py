"""Progress lines of the fleet's long phases: one every so often, and a closing one."""

from __future__ import annotations

from sim_fleet.fleet.progress import FrameProgress


def test_a_long_phase_says_how_far_it_is_every_interval_and_when_it_is_done():
    now = [0.0]
    lines: list[str] = []
    counter = FrameProgress(lines.append, "detecting", total=300, every_s=10.0,
                            clock=lambda: now[0])
    for frame in range(1, 301):
        now[0] = frame / 10  # 10 frames a second: 30 s in all
        counter.add()
    counter.done()
    assert lines == ["detecting: 100/300 frames, 10 s", "detecting: 200/300 frames, 20 s",
                     "detecting: 300/300 frames, 30 s", "detecting: 300 frames in 30 s"]
