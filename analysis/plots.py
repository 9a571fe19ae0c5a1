"""The analysis figures (matplotlib, headless): each function returns a ``Figure`` and leaves
saving it to the caller.

- ``time_space``: position along the corridor against time, one line per global ID coloured by
  it, the drones' footprints shaded (their overlaps show darker): how traffic engineers read a
  corridor at a glance. Only sightings on the road are drawn (side roads are not on ``s``).
- ``hosr_by_regime``: HOSR per handover method, grouped by traffic regime (scenario).
- ``latency_histogram``: handover latency (decision time minus entry time), per method.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.colours import gid_colour  # noqa: E402
from analysis.global_tracks import OFF_ROAD_LANE, GlobalTrajectories  # noqa: E402

FOOTPRINT_ALPHA = 0.10
MAX_GAP_S = 1.0
LATENCY_BIN_S = 0.1  # a longer gap in one ID's sightings is not drawn as a line


def time_space(trajectories: GlobalTrajectories, footprints: dict[str, tuple[float, float]],
               title: str) -> Figure:
    """``footprints``: drone -> (s_min, s_max) of its footprint along the road (m)."""
    fig, ax = plt.subplots(figsize=(9, 4.8), dpi=110)
    for drone, (s0, s1) in sorted(footprints.items()):
        ax.axhspan(s0, s1, color="tab:blue", alpha=FOOTPRINT_ALPHA, lw=0)
        ax.text(1.005, (s0 + s1) / 2.0, drone, transform=ax.get_yaxis_transform(),
                va="center", fontsize=8, color="tab:blue")
    tr = trajectories
    for gid, a, b in tr.spans():
        t, s = tr.t[a:b].copy(), tr.s[a:b].copy()
        off = tr.lane[a:b] == OFF_ROAD_LANE
        gap = np.r_[False, np.diff(t) > MAX_GAP_S]
        s[off | gap] = np.nan  # breaks the line
        ax.plot(t, s, lw=0.9, color=gid_colour(gid))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position along the corridor s (m)")
    ax.set_title(title, fontsize=10)
    if len(tr):
        ax.set_xlim(float(tr.t.min()), float(tr.t.max()))
    if footprints:
        ax.set_ylim(min(v[0] for v in footprints.values()),
                    max(v[1] for v in footprints.values()))
    fig.tight_layout()
    return fig


def hosr_by_regime(hosr: dict[str, dict[str, float | None]], title: str) -> Figure:
    """``hosr[regime][method]``: a rate in [0, 1] (None: nothing to count)."""
    regimes = list(hosr)
    methods = list(dict.fromkeys(m for r in hosr.values() for m in r))
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
    width = 0.8 / max(len(methods), 1)
    for i, method in enumerate(methods):
        values = [100.0 * (hosr[r].get(method) or 0.0) for r in regimes]
        bars = ax.bar([j + (i - (len(methods) - 1) / 2) * width for j in range(len(regimes))],
                      values, width, label=method)
        ax.bar_label(bars, fmt="%.0f", fontsize=6, padding=1)
    ax.set_xticks(range(len(regimes)), regimes)
    ax.set_ylim(0, 110)
    ax.set_ylabel("HOSR %")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=len(methods), loc="upper center", bbox_to_anchor=(0.5, -0.1))
    fig.tight_layout()
    return fig


def latency_histogram(latencies_s: dict[str, list[float]], title: str) -> Figure:
    """``latencies_s[method]``: one latency (s) per handover."""
    fig, ax = plt.subplots(figsize=(6, 3.4), dpi=110)
    values = [v for vs in latencies_s.values() for v in vs]
    # Bins of LATENCY_BIN_S up to the 99th percentile: a rare long wait would squash the rest.
    top = float(np.percentile(values, 99)) + 2 * LATENCY_BIN_S if values else 1.0
    bins = np.arange(0.0, top + LATENCY_BIN_S, LATENCY_BIN_S)
    for method, vs in latencies_s.items():
        if vs:
            beyond = sum(v > bins[-1] for v in vs)
            ax.hist(np.minimum(vs, bins[-1]), bins=bins, alpha=0.6, label=(
                f"{method} (median {np.median(vs):.2f} s, n={len(vs)}"
                + (f", {beyond} beyond {bins[-1]:.1f} s in the last bin)" if beyond else ")")))
    ax.set_xlabel("handover latency: decision time - entry time (s, data time)")
    ax.set_ylabel("handovers")
    ax.set_title(title, fontsize=10)
    if values:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
