"""The benchmarks' tables: markdown, cells padded so that the terminal shows columns too."""

from __future__ import annotations


def markdown_table(rows: list[list[str]], label_column: bool = False) -> str:
    """``rows[0]`` is the header. Cells are right-aligned (numbers), the first column left-
    aligned when ``label_column`` (names)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]

    def line(row: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) if label_column and i == 0 else c.rjust(w)
                                 for i, (c, w) in enumerate(zip(row, widths))) + " |"

    lines = [line(r) for r in rows]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)
