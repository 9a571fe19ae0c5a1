"""The trajectory table and skyrelay's trajectory CSV format."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared_data import shared_data
from sim_fleet.traffic.trajectories import (
    DEFAULT_COLOUR,
    DEFAULT_DIMENSIONS_M,
    MIN_SPEED_FOR_HEADING_MPS,
    UNKNOWN_LANE,
    TrajectoryFormatError,
    TrajectoryTable,
    finite_difference_motion,
    read_trajectory_csv,
    write_trajectory_csv,
)

NGSIM = shared_data() / "ngsim_i80" / "trajectories.csv"


def make_table(n_vehicles: int = 3, n_times: int = 4, dt: float = 0.1) -> TrajectoryTable:
    t, vid = np.meshgrid(np.arange(n_times) * dt, np.arange(n_vehicles) + 10, indexing="ij")
    t, vid = t.ravel(), vid.ravel()
    n = t.size
    return TrajectoryTable(
        t=t,
        vehicle_id=vid,
        x=vid * 10.0 + t * 15.0,
        y=np.full(n, -1.75),
        heading=np.zeros(n),
        speed=np.full(n, 15.0),
        length=np.full(n, 4.5),
        width=np.full(n, 1.8),
        vehicle_class=np.array(["car", "truck", "bus"] * (n // 3)),
        lane=np.ones(n, dtype=int),
        colour=np.tile([[240, 240, 238]], (n, 1)),
    )


def columns(table: TrajectoryTable) -> dict[str, np.ndarray]:
    return {name: getattr(table, name) for name in table.__dataclass_fields__}


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_table_groups_by_time_and_vehicle():
    table = make_table()
    frames = list(table.frames())
    assert [t for t, _ in frames] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert all(len(f) == 3 and (f.t == t).all() for t, f in frames)
    one = table.for_vehicle(11)
    assert len(one) == 4 and (one.vehicle_id == 11).all() and (np.diff(one.t) > 0).all()
    assert len(table.for_vehicle(99)) == 0
    assert list(table.vehicle_ids()) == [10, 11, 12]
    assert len(table[table.x > 115.0]) == (table.x > 115.0).sum()
    for t in (0.0, 0.1 + 1e-9, 0.3, 0.05, 9.0):  # a frame, one off by rounding, none, past
        assert table.at(t) == table[np.abs(table.t - t) < 1e-6]


def test_table_is_read_only_and_does_not_freeze_the_callers_arrays():
    cols = columns(make_table())
    x = cols["x"].copy()
    cols["x"] = x
    table = TrajectoryTable(**cols)
    with pytest.raises(ValueError):
        table.x[0] = 1.0
    x[0] = 1.0  # the caller's array stays writable and the table keeps its own copy
    assert table.x[0] != 1.0


def test_from_unsorted_sorts_rows_by_time_then_vehicle():
    table = make_table()
    order = np.random.default_rng(0).permutation(len(table))
    shuffled = {name: col[order] for name, col in columns(table).items()}
    assert TrajectoryTable.from_unsorted(**shuffled) == table


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda c: c.update(t=c["t"][::-1].copy()), "not sorted"),
        (lambda c: c.update(vehicle_id=np.full(len(c["t"]), 10)), "not sorted"),
        (lambda c: c["x"].__setitem__(2, np.nan), "x is not finite at row 2"),
        (lambda c: c["length"].__setitem__(0, 0.0), "length must be positive"),
        (lambda c: c["vehicle_class"].__setitem__(1, "tram"), "tram"),
        (lambda c: c.update(lane=c["lane"][:-1]), "lane has shape"),
    ],
)
def test_table_rejects_bad_columns(change, message):
    cols = {name: np.array(col) for name, col in columns(make_table()).items()}
    cols["vehicle_class"] = cols["vehicle_class"].astype("<U10")
    change(cols)
    with pytest.raises(ValueError, match=message):
        TrajectoryTable(**cols)


def test_csv_round_trip_is_exact(tmp_path):
    table = make_table()
    cols = columns(table)
    cols["x"] = cols["x"] + 1e-13  # digits a fixed-precision writer would lose
    cols["heading"] = np.full(len(table), np.pi)
    table = TrajectoryTable(**cols)
    write_trajectory_csv(table, tmp_path / "t.csv")
    assert read_trajectory_csv(tmp_path / "t.csv") == table
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == (
        "t,vehicle_id,x,y,heading,speed,length,width,class,lane,colour"
    )


def test_empty_table_round_trips(tmp_path):
    write_trajectory_csv(TrajectoryTable.empty(), tmp_path / "e.csv")
    assert len(read_trajectory_csv(tmp_path / "e.csv")) == 0


def test_reads_the_ngsim_i80_file():
    table = read_trajectory_csv(NGSIM)
    assert len(table) == 68339 and table.vehicle_ids().size == 142
    assert set(table.vehicle_class.tolist()) == {"motorcycle", "car", "truck"}
    first = table.for_vehicle(47)
    assert first.t[0] == 51.0 and first.x[0] == 22.16 and first.length[0] == 4.54
    assert first.speed[0] == 3.64  # the file's speed, not a finite difference
    assert set(np.unique(table.lane).tolist()) == {1, 2, 3}  # NGSIM lanes, as written
    # No heading column: derived from the motion, along +x on this road.
    assert np.percentile(np.abs(table.heading), 95) < 0.1
    assert (table.colour == DEFAULT_COLOUR).all()


def test_missing_optional_columns_are_derived(tmp_path):
    rows = ["t,vehicle_id,x,y"]
    for k in range(5):
        rows.append(f"{k * 0.1:.1f},7,{10.0 + 2.0 * k},{5.0 + 2.0 * k}")  # 28.28 m/s at 45 deg
        rows.append(f"{k * 0.1:.1f},8,3.0,4.0")  # parked
    table = read_trajectory_csv(write(tmp_path / "min.csv", "\n".join(rows) + "\n"))
    moving, parked = table.for_vehicle(7), table.for_vehicle(8)
    assert moving.speed == pytest.approx(np.full(5, 20.0 * np.sqrt(2.0)))
    assert moving.heading == pytest.approx(np.full(5, np.pi / 4))
    assert parked.speed == pytest.approx(np.zeros(5)) and (parked.heading == 0).all()
    assert (table.vehicle_class == "car").all() and (table.lane == UNKNOWN_LANE).all()
    assert (table.length, table.width) == (pytest.approx(4.5), pytest.approx(1.8))


def test_lengths_default_by_class(tmp_path):
    text = "t,vehicle_id,x,y,class\n0,1,0,0,bus\n0,2,9,0,van\n"
    table = read_trajectory_csv(write(tmp_path / "c.csv", text))
    assert list(zip(table.length, table.width)) == [
        DEFAULT_DIMENSIONS_M["bus"],
        DEFAULT_DIMENSIONS_M["van"],
    ]


def test_heading_is_kept_while_a_vehicle_stands_still():
    t = np.arange(6) * 1.0
    north = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.0])  # still, one step north, still again
    speed, heading = finite_difference_motion(t, np.zeros(6, dtype=int), np.zeros(6), north)
    assert speed[0] < MIN_SPEED_FOR_HEADING_MPS and (speed[3:] < MIN_SPEED_FOR_HEADING_MPS).all()
    # Carried forward after the move, back-filled before it; never the default 0.
    assert heading == pytest.approx(np.full(6, np.pi / 2))


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty file"),
        ("t,vehicle_id,x\n0,1,2\n", "line 1: missing required column(s) y"),
        ("t,vehicle_id,y\n0,1,2\n", "missing required column(s) x"),
        ("t,vehicle_id,x,y\n0,1,2,3\n0.1,1,abc,3\n", "line 3: column x: not a number: 'abc'"),
        ("t,vehicle_id,x,y\n0,1,2,nan\n", "line 2: column y: not finite"),
        ("t,vehicle_id,x,y\n0.2,1,2,3\n0.1,1,2,3\n", "line 3: column t: time 0.1 is before 0.2"),
        (
            "t,vehicle_id,x,y\n0,1,2,3\n0,2,2,3\n0,1,5,3\n",
            "line 4: columns t, vehicle_id: duplicate",
        ),
        ("t,vehicle_id,x,y\n0,1.5,2,3\n", "line 2: column vehicle_id: not an integer"),
        ("t,vehicle_id,x,y\n0,1,2\n", "line 2: 3 fields, header has 4"),
        ("t,vehicle_id,x,y,class\n0,1,2,3,car\n0,2,2,3,tram\n", "line 3: column class: unknown"),
        ("t,vehicle_id,x,y,colour\n0,1,2,3,white\n", "line 2: column colour: expected #rrggbb"),
        ("t,vehicle_id,x,y,length\n0,1,2,3,-4\n", "length must be positive"),
    ],
)
def test_bad_csvs_are_rejected_naming_the_problem(tmp_path, text, message):
    path = write(tmp_path / "bad.csv", text)
    with pytest.raises(TrajectoryFormatError) as excinfo:
        read_trajectory_csv(path)
    assert message in str(excinfo.value)
    assert str(path) in str(excinfo.value)


def test_format_error_is_a_value_error():
    assert issubclass(TrajectoryFormatError, ValueError)
