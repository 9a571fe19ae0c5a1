"""MOTChallenge text files (gt, det, tracker results) as a columnar table.

One row per box: ``frame, id, x, y, w, h, conf, class_id, visibility, extra``, comma- or
whitespace-separated, 6 to 10 columns (missing trailing columns read as -1, the format's
"unused"). ``x, y`` is the top-left corner and ``w, h`` the size, in pixels, kept as written
(no 1-based shift). Columns 8-10 mean class, visibility and unused in MOT16+ files, but world
x, y, z in MOT15 files; the table keeps the raw values under the MOT16+ names.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

MIN_COLUMNS = 6
MAX_COLUMNS = 10
_NAMES = ("frame", "id", "x", "y", "w", "h", "conf", "class_id", "visibility", "extra")
_UNUSED = -1.0


class MotFormatError(ValueError):
    """A MOTChallenge file that cannot be read; the message names the file and line."""


@dataclass(frozen=True, eq=False)
class MotTable:
    """Boxes in columns: ``frame`` and ``id`` int64, everything else float64, all one length."""

    frame: np.ndarray
    id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    w: np.ndarray
    h: np.ndarray
    conf: np.ndarray
    class_id: np.ndarray
    visibility: np.ndarray
    extra: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.frame)
        for f in fields(self):
            dtype = np.int64 if f.name in ("frame", "id") else np.float64
            col = np.asarray(getattr(self, f.name))
            if col.ndim != 1 or len(col) != n:
                raise ValueError(f"MotTable column {f.name} has shape {col.shape}, expected ({n},)")
            if dtype is np.int64 and col.size and not np.array_equal(col, np.round(col)):
                raise ValueError(f"MotTable column {f.name} has non-integer values")
            object.__setattr__(self, f.name, col.astype(dtype, copy=False))
        bad = (self.w < 0) | (self.h < 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"MotTable row {i} has a negative size w={self.w[i]}, h={self.h[i]}")

    @classmethod
    def build(
        cls,
        frame: np.ndarray,
        id: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        w: np.ndarray,
        h: np.ndarray,
        conf: np.ndarray | None = None,
        class_id: np.ndarray | None = None,
        visibility: np.ndarray | None = None,
        extra: np.ndarray | None = None,
    ) -> MotTable:
        """A table whose optional columns default to -1 (the format's "unused")."""
        n = len(frame)

        def opt(col: np.ndarray | None) -> np.ndarray:
            return np.full(n, _UNUSED) if col is None else np.asarray(col)

        return cls(frame, id, x, y, w, h, opt(conf), opt(class_id), opt(visibility), opt(extra))

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, rows: np.ndarray) -> MotTable:
        """The rows picked by a boolean mask or an index array, e.g. ``t.select(t.conf >= 1)``."""
        return MotTable(*(getattr(self, f.name)[rows] for f in fields(self)))

    def xywh(self) -> np.ndarray:
        """Boxes as an (n, 4) array of ``x, y, w, h``."""
        return np.stack([self.x, self.y, self.w, self.h], axis=1)


def _shown(text: str, limit: int = 80) -> str:
    """``repr(text)``, cut: a line of garbage may be long, the message needs its start."""
    shown = repr(text)
    return shown if len(shown) <= limit else shown[:limit] + "..."


def _split(line: str) -> list[str]:
    if "," in line:
        return [p.strip() for p in line.split(",")]
    return line.split()


def _parse_line(parts: list[str], where: str) -> list[float]:
    values = []
    for k, part in enumerate(parts):
        try:
            v = float(part)
        except ValueError:
            raise MotFormatError(
                f"{where}: column {k + 1} ({_NAMES[k]}) is not a number: {_shown(part)}"
            ) from None
        if not np.isfinite(v):
            raise MotFormatError(
                f"{where}: column {k + 1} ({_NAMES[k]}) is not finite: {_shown(part)}"
            )
        if k < 2 and v != int(v):
            raise MotFormatError(
                f"{where}: column {k + 1} ({_NAMES[k]}) is not an integer: {_shown(part)}"
            )
        values.append(v)
    if values[4] < 0 or values[5] < 0:
        raise MotFormatError(f"{where}: negative box size w={values[4]}, h={values[5]}")
    return values


def read_mot(path: str | Path) -> MotTable:
    """Read a MOTChallenge gt/det/result file; blank lines are skipped.

    Every line must have the same number of columns, between 6 and 10. Raises
    ``MotFormatError`` naming the file and line for a non-numeric or non-finite value, a
    non-integer frame or id, a wrong column count or a negative width or height.
    """
    rows: list[list[float]] = []
    n_cols = 0
    with open(path, encoding="utf-8", errors="surrogateescape") as f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip():
                continue
            where = f"{path}:{lineno}"
            parts = _split(line.strip())
            if not MIN_COLUMNS <= len(parts) <= MAX_COLUMNS:
                raise MotFormatError(
                    f"{where}: {len(parts)} columns, expected {MIN_COLUMNS} to {MAX_COLUMNS}"
                )
            if n_cols and len(parts) != n_cols:
                raise MotFormatError(
                    f"{where}: {len(parts)} columns, but earlier lines have {n_cols}"
                )
            n_cols = len(parts)
            rows.append(_parse_line(parts, where))
    data = np.full((len(rows), MAX_COLUMNS), _UNUSED)
    if rows:
        data[:, :n_cols] = np.array(rows)
    return MotTable(*data.T)


def _fmt(v: float) -> str:
    # Shortest text that reads back to the same float; integral values without ".0".
    return np.format_float_positional(v, trim="-")


def write_mot(table: MotTable, path: str | Path, n_columns: int = MAX_COLUMNS) -> None:
    """Write ``table`` as comma-separated MOTChallenge text with its first ``n_columns``.

    Floats are written in their shortest exact form, so ``read_mot`` gives the table back.
    """
    if not MIN_COLUMNS <= n_columns <= MAX_COLUMNS:
        raise ValueError(f"n_columns={n_columns}, expected {MIN_COLUMNS} to {MAX_COLUMNS}")
    cols = [getattr(table, name) for name in _NAMES[:n_columns]]
    lines = []
    for i in range(len(table)):
        ints = f"{table.frame[i]},{table.id[i]},"
        lines.append(ints + ",".join(_fmt(c[i]) for c in cols[2:]) + "\n")
    with open(path, "w", encoding="utf-8") as f:
        f.writelines(lines)
