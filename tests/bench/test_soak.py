"""bench.soak's plumbing: stats lines to series, the flatness verdict, the plot; and, slow, a
short soak of three real agents that writes those lines."""

from __future__ import annotations

import numpy as np
import pytest

from bench.soak import SERIES, columns, plot, run_soak, summarise, table


def stats_lines(hours: float, pending_per_h: float, every_s: float = 60.0) -> list[dict]:
    """An agent's lines: steady noisy counts, a sawing journal, pending offers that grow by
    ``pending_per_h`` an hour, messages at 13 a second of data time."""
    rng = np.random.default_rng(1)
    out = []
    for k, t in enumerate(np.arange(0.0, hours * 3600.0, every_s)):
        out.append({"wall": t / 6, "t": t, "rss_mb": 400.0 + rng.normal(0, 0.5),
                    "journal_bytes": (k * 37_000) % (1 << 20),
                    "journal_compactions": k * 37_000 // (1 << 20),
                    "pending_offers": 5 + pending_per_h * t / 3600 + rng.integers(0, 3),
                    "tracks": 16 + rng.integers(-4, 5), "upstream_offers": 18,
                    "inbox_max": 20 + rng.integers(-5, 5), "sent": 13 * t, "delivered": 12 * t})
    return out


def test_steady_series_are_flat_and_a_growing_one_is_not(tmp_path):
    per_agent = {"uav1": columns(stats_lines(2.0, 0.0)), "uav2": columns(stats_lines(2.0, 12.0))}
    assert per_agent["uav1"]["sent_per_s"][1:] == pytest.approx(13.0)
    rows = {r["series"]: r for r in summarise(per_agent)}
    assert set(rows) == set(SERIES)
    assert not rows["pending_offers"]["flat"]
    assert rows["pending_offers"]["slope_per_h"] == pytest.approx(12.0, abs=1.0)
    assert all(r["flat"] for name, r in rows.items() if name != "pending_offers")
    assert "| pending offers" in table(list(rows.values()))
    # An agent that stopped in the first hour is left out of the verdict.
    per_agent["uav3"] = columns(stats_lines(0.3, 100.0))
    assert {r["series"] for r in summarise(per_agent) if not r["flat"]} == {"pending_offers"}
    plot(per_agent, tmp_path / "soak.png", "test")
    assert (tmp_path / "soak.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_short_soak_of_three_agents_writes_their_stats(tmp_path):
    stats, facts = run_soak(hours=60 / 3600, speed=4.0, every_s=1.0, seed=0, work=tmp_path,
                            say=lambda line: None)
    assert facts["codes"] == {"uav1": 0, "uav2": 0, "uav3": 0}
    for lines in stats.values():
        assert len(lines) >= 5 and lines[-1]["t"] <= 60.0
        assert lines[-1]["journal_bytes"] > 0 and lines[-1]["rss_mb"] > 50
        assert lines[-1]["sent"] > lines[0]["sent"]
