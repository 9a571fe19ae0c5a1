"""``--report DIR``: a markdown summary and PNG plots of an evaluation (matplotlib, headless)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RATE_KEYS = ("hosr", "idf1", "mota")


def _pct(value) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else f"{100 * value:.1f} %"


def _seconds(value) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.2f}"


def results_table(results: dict[str, dict]) -> list[str]:
    """Rows of method x (HOSR, IDF1, online IDF1, MOTA, HOTA, handovers, false, missed,
    provisional IDs corrected, decision latency p50 / p99), as printed and in markdown; n/a
    where a result has none (an offline method has no online view and no latency)."""
    header = f"{'method':<10} {'HOSR':>8} {'IDF1':>8} {'online':>8} {'MOTA':>8} {'HOTA':>8} " \
             f"{'handovers':>10} {'false':>6} {'missed':>7} {'corr.':>7} {'p50/p99 s':>11}"
    rows = [header, "-" * len(header)]
    for method, m in results.items():
        latency = m.get("latency") or {}
        rows.append(
            f"{method:<10} {_pct(m['hosr']):>8} {_pct(m['idf1']):>8} "
            f"{_pct(m.get('online_idf1')):>8} {_pct(m['mota']):>8} {_pct(m.get('hota')):>8} "
            f"{m['handovers']:>10} {m['false_handovers']:>6} {m['missed_handovers']:>7} "
            f"{_pct(m.get('corrected')):>7} "
            f"{_seconds(latency.get('p50_s')) + '/' + _seconds(latency.get('p99_s')):>11}"
        )
    return rows


def write_report(directory: Path, scenario: str, results: dict[str, dict], settings: dict) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    lines = [f"# skyrelay evaluation: {scenario}", "", "Settings: " + ", ".join(
        f"{k}={v}" for k, v in settings.items()), "", "```", *results_table(results), "```", ""]
    lines += ["## Per edge (HOSR, transits)", ""]
    for method, m in results.items():
        edges = ", ".join(f"{name}: {_pct(e['hosr'])} of {e['transits']}"
                          for name, e in m["per_edge"].items())
        lines.append(f"- {method}: {edges}")
    lines += ["", "![HOSR by method](hosr_by_method.png)", "",
              "![HOSR per edge](hosr_per_edge.png)", ""]
    (directory / "report.md").write_text("\n".join(lines))
    _bar_by_method(directory / "hosr_by_method.png", scenario, results)
    _bars_per_edge(directory / "hosr_per_edge.png", results)


def _bar_by_method(path: Path, scenario: str, results: dict[str, dict]) -> None:
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    methods = list(results)
    width = 0.27
    for i, key in enumerate(RATE_KEYS):
        values = [100 * (results[m][key] or 0.0) for m in methods]
        ax.bar([j + (i - 1) * width for j in range(len(methods))], values, width, label=key.upper())
    ax.set_xticks(range(len(methods)), methods)
    ax.set_ylim(0, 100)
    ax.set_ylabel("%")
    ax.set_title(f"{scenario}: HOSR, IDF1 and MOTA by method")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _bars_per_edge(path: Path, results: dict[str, dict]) -> None:
    edges = sorted({e for m in results.values() for e in m["per_edge"]})
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    width = 0.8 / max(len(results), 1)
    for i, (method, m) in enumerate(results.items()):
        values = [100 * (m["per_edge"].get(e, {}).get("hosr") or 0.0) for e in edges]
        ax.bar([j + i * width for j in range(len(edges))], values, width, label=method)
    ax.set_xticks([j + 0.4 - width / 2 for j in range(len(edges))], edges, fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel("HOSR %")
    ax.legend(fontsize=7, ncol=len(results))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
