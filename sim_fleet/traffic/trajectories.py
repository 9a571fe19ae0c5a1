"""Ground-truth vehicle trajectories: a columnar table and skyrelay's trajectory CSV format.

Frame: ground ENU metres (``x`` east, ``y`` north); headings in radians, ``atan2(dy, dx)``;
``(x, y)`` is the vehicle's centre. Rows are sorted by ``(t, vehicle_id)``, one row per vehicle
per time.

CSV format: a header row, then one row per vehicle and time. Required columns ``t`` (s),
``vehicle_id`` (integer), ``x``, ``y`` (m). Optional: ``heading`` (rad), ``speed`` (m/s),
``length``, ``width`` (m), ``class`` (a name of ``VEHICLE_CLASSES``, or an NGSIM ``v_class``
code 1, 2, 3), ``lane`` (integer; 0 = rightmost lane of its direction in SUMO runs, taken as
written otherwise, e.g. NGSIM's 1 = leftmost), ``colour`` (``#rrggbb``). Unknown columns are
ignored. Rows must come in non-decreasing ``t``; a ``(t, vehicle_id)`` pair may appear once.
Missing optional columns are derived: speed and heading from finite differences per vehicle,
length and width from ``DEFAULT_DIMENSIONS_M`` by class, class ``car``, lane -1 and colour
``DEFAULT_COLOUR``.
"""

from __future__ import annotations

import csv
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

VEHICLE_CLASSES = ("car", "van", "truck", "bus", "motorcycle")
# (length, width) in metres; the SUMO vehicle types in sim_fleet/network use the same values.
DEFAULT_DIMENSIONS_M = {
    "car": (4.5, 1.8),
    "van": (5.5, 2.0),
    "truck": (11.0, 2.5),
    "bus": (12.0, 2.55),
    "motorcycle": (2.2, 0.8),
}
NGSIM_CLASS_CODES = {"1": "motorcycle", "2": "car", "3": "truck"}
DEFAULT_COLOUR = (128, 128, 128)
UNKNOWN_LANE = -1
_CSV_CHUNK_ROWS = 65536
# Below this displacement speed a heading from finite differences is noise: keep the last one.
MIN_SPEED_FOR_HEADING_MPS = 0.2

REQUIRED_COLUMNS = ("t", "vehicle_id", "x", "y")
# CSV column -> table attribute, in the order the writer puts them.
CSV_COLUMNS = {
    **{name: name for name in REQUIRED_COLUMNS + ("heading", "speed", "length", "width")},
    "class": "vehicle_class",
    "lane": "lane",
    "colour": "colour",
}


class TrajectoryFormatError(ValueError):
    """A trajectory CSV that cannot be read; the message names the file, line and column."""


@dataclass(frozen=True, eq=False)
class TrajectoryTable:
    """Columns of equal length, one row per vehicle and time, sorted by ``(t, vehicle_id)``.

    ``t`` s, ``x``/``y`` m (vehicle centre), ``heading`` rad (ENU, math), ``speed`` m/s,
    ``length``/``width`` m, ``vehicle_class`` names from ``VEHICLE_CLASSES``, ``lane`` int,
    ``colour`` RGB ``uint8`` of shape ``(N, 3)``. Arrays are read-only.
    """

    t: np.ndarray
    vehicle_id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    vehicle_class: np.ndarray
    lane: np.ndarray
    colour: np.ndarray

    def __post_init__(self) -> None:
        kinds = {
            "vehicle_id": np.int64,
            "lane": np.int64,
            "vehicle_class": np.str_,
            "colour": np.uint8,
        }
        for f in fields(self):
            value = getattr(self, f.name)
            arr = np.asarray(value, dtype=kinds.get(f.name, np.float64))
            # Copy only a caller's writable array (the table must not change under us).
            if (
                arr.flags.writeable
                and isinstance(value, np.ndarray)
                and np.may_share_memory(arr, value)
            ):
                arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)
        n = self.t.shape[0]
        for f in fields(self):
            arr = getattr(self, f.name)
            want = (n, 3) if f.name == "colour" else (n,)
            if arr.shape != want:
                raise ValueError(f"trajectory column {f.name} has shape {arr.shape}, want {want}")
        for name in ("t", "x", "y", "heading", "speed", "length", "width"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                raise ValueError(f"trajectory column {name} is not finite at row {_first(bad)}")
        for name in ("length", "width"):
            bad = getattr(self, name) <= 0.0
            if bad.any():
                raise ValueError(f"trajectory column {name} must be positive, row {_first(bad)}")
        bad = ~np.isin(self.vehicle_class, VEHICLE_CLASSES)
        if bad.any():
            raise ValueError(
                f"trajectory class {self.vehicle_class[_first(bad)]!r} not in {VEHICLE_CLASSES}"
            )
        later = (self.t[1:] > self.t[:-1]) | (
            (self.t[1:] == self.t[:-1]) & (self.vehicle_id[1:] > self.vehicle_id[:-1])
        )
        if not later.all():
            row = _first(~later) + 1
            raise ValueError(
                f"trajectory rows not sorted by unique (t, vehicle_id) at row {row}: "
                f"t={self.t[row]}, vehicle_id={self.vehicle_id[row]}"
            )

    @classmethod
    def from_unsorted(cls, **columns: np.ndarray) -> TrajectoryTable:
        """Build a table from columns in any row order (sorted here by ``(t, vehicle_id)``)."""
        order = np.lexsort((np.asarray(columns["vehicle_id"]), np.asarray(columns["t"])))
        ordered = {name: np.asarray(col)[order] for name, col in columns.items()}
        for col in ordered.values():
            col.setflags(write=False)  # fresh arrays: the table may keep them uncopied
        return cls(**ordered)

    @classmethod
    def empty(cls) -> TrajectoryTable:
        cols = {f.name: np.zeros((0, 3) if f.name == "colour" else 0) for f in fields(cls)}
        cols["vehicle_class"] = np.zeros(0, dtype=np.str_)
        return cls(**cols)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __getitem__(self, index: np.ndarray | slice) -> TrajectoryTable:
        """Rows selected by a boolean mask, a slice or increasing row indices."""
        columns = {f.name: getattr(self, f.name)[index] for f in fields(self)}
        if isinstance(index, slice) or np.asarray(index).dtype == bool:
            # A slice or mask of a valid table is valid: skip the checks (frames() is hot).
            table = object.__new__(TrajectoryTable)
            for name, column in columns.items():
                column.setflags(write=False)
                object.__setattr__(table, name, column)
            return table
        return TrajectoryTable(**columns)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TrajectoryTable):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self)
        )

    __hash__ = None  # type: ignore[assignment]

    def times(self) -> np.ndarray:
        """The distinct times, increasing."""
        return np.unique(self.t)

    def vehicle_ids(self) -> np.ndarray:
        """The distinct vehicle IDs, increasing."""
        return np.unique(self.vehicle_id)

    def frames(self) -> Iterator[tuple[float, TrajectoryTable]]:
        """``(t, rows at t)`` for every distinct time, in time order."""
        starts = np.flatnonzero(np.r_[True, self.t[1:] != self.t[:-1]])
        ends = np.r_[starts[1:], len(self)]
        for start, end in zip(starts.tolist(), ends.tolist()):
            yield float(self.t[start]), self[start:end]

    def at(self, t: float, tolerance_s: float = 1e-6) -> TrajectoryTable:
        """The rows less than ``tolerance_s`` from time ``t`` (a binary search: rows are
        sorted by time)."""
        start = int(np.searchsorted(self.t, t - tolerance_s, side="right"))
        end = int(np.searchsorted(self.t, t + tolerance_s, side="left"))
        return self[start:max(start, end)]

    def for_vehicle(self, vehicle_id: int) -> TrajectoryTable:
        """The rows of one vehicle, in time order (empty if it is absent)."""
        return self[self.vehicle_id == vehicle_id]


def _shown(text: str, limit: int = 80) -> str:
    """``repr(text)``, cut: an unclosed quote can make one field of the rest of the file."""
    shown = repr(text)
    return shown if len(shown) <= limit else shown[:limit] + "..."


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def write_trajectory_csv(table: TrajectoryTable, path: Path) -> None:
    """Write every column of ``table``; floats in their shortest exact form (lossless)."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for start in range(0, len(table), _CSV_CHUNK_ROWS):  # bounded memory for big tables
            part = table[start : start + _CSV_CHUNK_ROWS]
            values = [getattr(part, attr).tolist() for attr in CSV_COLUMNS.values()]
            values[-1] = [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in values[-1]]  # colour
            writer.writerows(zip(*values))


def read_trajectory_csv(path: Path) -> TrajectoryTable:
    """Read a trajectory CSV (see the module docstring); raise ``TrajectoryFormatError``."""
    path = Path(path)
    # A byte that is not UTF-8 stays in its field and is rejected there, with its line.
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise TrajectoryFormatError(f"{path}: empty file, expected a header row")
        header = [name.strip() for name in header]
        missing = [name for name in REQUIRED_COLUMNS if name not in header]
        if missing:
            raise TrajectoryFormatError(
                f"{path}: line 1: missing required column(s) {', '.join(missing)}"
            )
        index = {name: header.index(name) for name in CSV_COLUMNS if name in header}
        where = _Where(path, array("q"))
        parsed: dict[str, list[np.ndarray]] = {name: [] for name in index}
        chunk: list[list[str]] = []
        for row in reader:
            if not row:
                continue
            if len(row) != len(header):
                raise TrajectoryFormatError(
                    f"{path}: line {reader.line_num}: {len(row)} fields, header has {len(header)}"
                )
            where.lines.append(reader.line_num)
            chunk.append(row)
            if len(chunk) == _CSV_CHUNK_ROWS:  # parse as we go: strings are big
                _parse_chunk(where, index, chunk, parsed)
                chunk = []
        _parse_chunk(where, index, chunk, parsed)
    columns = {name: np.concatenate(parts) for name, parts in parsed.items()}
    return _table_from_columns(where, columns)


@dataclass(frozen=True)
class _Where:
    """Names the file and line of a data row in messages."""

    path: Path
    lines: array  # the file line of each data row

    def __call__(self, row: int) -> str:
        return f"{self.path}: line {self.lines[row]}"


def _parse_chunk(
    where: _Where,
    index: dict[str, int],
    chunk: list[list[str]],
    parsed: dict[str, list[np.ndarray]],
) -> None:
    first = len(where.lines) - len(chunk)
    for name, i in index.items():
        texts = [row[i].strip() for row in chunk]
        if name == "class":
            values = _mapped(where, first, name, texts, _class_name)
        elif name == "colour":
            values = _mapped(where, first, name, texts, _colour).reshape(-1, 3)
        else:
            values = _numbers(where, first, name, texts)
            if name in ("vehicle_id", "lane"):
                values = _as_integers(where, first, name, values, texts)
        parsed[name].append(values)


def _table_from_columns(where: _Where, cols: dict[str, np.ndarray]) -> TrajectoryTable:
    t, vehicle_id, x, y = (cols[name] for name in REQUIRED_COLUMNS)
    n = len(t)
    back = np.flatnonzero(t[1:] < t[:-1])
    if back.size:
        i = int(back[0]) + 1
        raise TrajectoryFormatError(
            f"{where(i)}: column t: time {t[i]} is before {t[i - 1]} "
            f"on the row above; rows must be sorted by t"
        )
    order = np.lexsort((vehicle_id, t))
    dup = np.flatnonzero(
        (t[order][1:] == t[order][:-1]) & (vehicle_id[order][1:] == vehicle_id[order][:-1])
    )
    if dup.size:
        a, b = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
        raise TrajectoryFormatError(
            f"{where(b)}: columns t, vehicle_id: duplicate "
            f"({t[a]}, {vehicle_id[a]}), first on line {where.lines[a]}"
        )
    vehicle_class = cols.get("class", np.full(n, "car"))
    if "length" not in cols or "width" not in cols:
        names, inverse = np.unique(vehicle_class, return_inverse=True)
        dims = np.array([DEFAULT_DIMENSIONS_M[c] for c in names.tolist()]).reshape(-1, 2)
        cols.setdefault("length", dims[inverse, 0])
        cols.setdefault("width", dims[inverse, 1])
    if "speed" not in cols or "heading" not in cols:
        speed, heading = finite_difference_motion(t, vehicle_id, x, y)
        cols.setdefault("speed", speed)
        cols.setdefault("heading", heading)
    try:
        return TrajectoryTable.from_unsorted(
            t=t,
            vehicle_id=vehicle_id,
            x=x,
            y=y,
            heading=cols["heading"],
            speed=cols["speed"],
            length=cols["length"],
            width=cols["width"],
            vehicle_class=vehicle_class,
            lane=cols.get("lane", np.full(n, UNKNOWN_LANE)),
            colour=cols.get("colour", np.tile(DEFAULT_COLOUR, (n, 1))),
        )
    except ValueError as exc:  # e.g. a non-positive length
        raise TrajectoryFormatError(f"{where.path}: {exc}") from exc


def finite_difference_motion(
    t: np.ndarray, vehicle_id: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) and heading (rad) per row from central differences along each vehicle.

    Where the vehicle moves slower than ``MIN_SPEED_FOR_HEADING_MPS`` its heading is carried
    from the nearest earlier row (or later, at the start); a vehicle never moving heads 0.
    """
    speed = np.zeros(len(t))
    heading = np.zeros(len(t))
    order = np.lexsort((t, vehicle_id))
    bounds = np.flatnonzero(np.diff(vehicle_id[order])) + 1
    for rows in np.split(order, bounds):
        if rows.size < 2:
            continue
        vx = np.gradient(x[rows], t[rows])
        vy = np.gradient(y[rows], t[rows])
        v = np.hypot(vx, vy)
        valid = v >= MIN_SPEED_FOR_HEADING_MPS
        if valid.any():
            # Index of the latest valid row at or before each row, else the first valid one.
            last = np.maximum.accumulate(np.where(valid, np.arange(rows.size), -1))
            last[last < 0] = np.flatnonzero(valid)[0]
            heading[rows] = np.arctan2(vy, vx)[last]
        speed[rows] = v
    return speed, heading


def _numbers(where: _Where, first: int, column: str, texts: list[str]) -> np.ndarray:
    try:
        values = np.array(texts, dtype=np.float64)
    except ValueError:  # find the culprit for the message
        for i, text in enumerate(texts):
            try:
                float(text)
            except ValueError:
                raise TrajectoryFormatError(
                    f"{where(first + i)}: column {column}: not a number: {_shown(text)}"
                ) from None
        raise
    bad = ~np.isfinite(values)
    if bad.any():
        i = _first(bad)
        raise TrajectoryFormatError(
            f"{where(first + i)}: column {column}: not finite: {_shown(texts[i])}"
        )
    return values


def _as_integers(
    where: _Where, first: int, column: str, values: np.ndarray, texts: list[str]
) -> np.ndarray:
    bad = (values != np.round(values)) | (np.abs(values) >= 2.0**63)  # int64 holds it
    if bad.any():
        i = _first(bad)
        raise TrajectoryFormatError(
            f"{where(first + i)}: column {column}: not an integer: {_shown(texts[i])}"
        )
    return values.astype(np.int64)


def _mapped(
    where: _Where, first: int, column: str, texts: list[str], parse: Callable[[str], object]
) -> np.ndarray:
    """``parse`` applied to each distinct text (a ``ValueError`` names the row)."""
    distinct, inverse = np.unique(np.array(texts, dtype=np.str_), return_inverse=True)
    values = []
    for k, text in enumerate(distinct.tolist()):
        try:
            values.append(parse(text))
        except ValueError as exc:
            i = _first(inverse == k)
            raise TrajectoryFormatError(f"{where(first + i)}: column {column}: {exc}") from None
    return np.array(values)[inverse]


def _class_name(text: str) -> str:
    name = NGSIM_CLASS_CODES.get(text.removesuffix(".0"), text.lower())
    if name not in VEHICLE_CLASSES:
        raise ValueError(
            f"unknown class {_shown(text)}, expected one of {VEHICLE_CLASSES} or NGSIM code 1-3"
        )
    return name


def _colour(text: str) -> tuple[int, int, int]:
    if len(text) == 7 and text[0] == "#":
        try:
            return int(text[1:3], 16), int(text[3:5], 16), int(text[5:7], 16)
        except ValueError:
            pass
    raise ValueError(f"expected #rrggbb, got {_shown(text)}")
