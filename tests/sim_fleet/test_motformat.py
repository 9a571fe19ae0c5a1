"""MOTChallenge text files: reading the shipped TUD files, round trips, errors with lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim_fleet.evaluation.motformat import MotFormatError, MotTable, read_mot, write_mot
from shared_data import shared_data

MOT_TUD = shared_data() / "mot_tud"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "gt.txt"
    path.write_text(text)
    return path


def test_reads_the_tud_ground_truth_and_tracker_output():
    if not MOT_TUD.is_dir():
        pytest.skip(f"shared MOTChallenge data not found at {MOT_TUD}")
    gt = read_mot(MOT_TUD / "TUD-Campus" / "gt.txt")
    assert len(gt) == 359 and gt.frame.dtype == np.int64 and gt.id.dtype == np.int64
    assert (gt.frame[0], gt.id[0]) == (1, 1)
    np.testing.assert_array_equal(gt.xywh()[0], [399, 182, 121, 229])
    assert (gt.conf == 1).all() and (gt.class_id == -1).all()
    test = read_mot(MOT_TUD / "TUD-Stadtmitte" / "test.txt")
    assert len(test) == 749 and test.x[0] == 425.78 and test.h[0] == 241.58
    world = read_mot(MOT_TUD / "TUD-Stadtmitte" / "gt.txt")  # MOT15: world x, y, z
    assert (world.class_id[0], world.visibility[0], world.extra[0]) == (4.4852, 5.5016, 0.0)


def test_round_trip_keeps_every_value_exactly(tmp_path):
    rng = np.random.default_rng(1)
    n = 50
    table = MotTable.build(
        frame=rng.integers(1, 100, n),
        id=rng.integers(1, 20, n),
        x=rng.normal(300, 100, n),
        y=rng.normal(200, 50, n),
        w=rng.uniform(0, 80, n),
        h=rng.uniform(0, 200, n),
        conf=rng.uniform(0, 1, n),
    )
    path = tmp_path / "res.txt"
    write_mot(table, path)
    back = read_mot(path)
    for name in ("frame", "id", "x", "y", "w", "h", "conf", "class_id", "visibility", "extra"):
        np.testing.assert_array_equal(getattr(back, name), getattr(table, name), err_msg=name)
    assert path.read_text().splitlines()[0].endswith(",-1,-1,-1")


def test_six_to_ten_columns_comma_or_whitespace(tmp_path):
    six = read_mot(write(tmp_path, "1,7,10,20,30,40\n\n2,7,11,21,30,40\n"))
    assert len(six) == 2 and (six.conf == -1).all() and six.id.tolist() == [7, 7]
    nine = read_mot(write(tmp_path, "3 2 1.5 2.5 3 4 0.9 1 0.75\n"))
    assert (nine.conf[0], nine.class_id[0], nine.visibility[0], nine.extra[0]) == (
        0.9,
        1.0,
        0.75,
        -1.0,
    )
    spaced = read_mot(write(tmp_path, "1, 2, 3, 4, 5, 6, 1, -1, -1, -1\n"))
    assert spaced.w[0] == 5.0
    path = tmp_path / "six.txt"
    write_mot(six, path, n_columns=6)
    assert path.read_text() == "1,7,10,20,30,40\n2,7,11,21,30,40\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1,1,1,1,1,1\n1,2,x,1,1,1\n", r"gt.txt:2: column 3 \(x\) is not a number: 'x'"),
        ("1,1,1,1,1\n", r"gt.txt:1: 5 columns, expected 6 to 10"),
        ("1,1,1,1,1,1,1,1,1,1,1\n", r"gt.txt:1: 11 columns"),
        ("1,1,1,1,1,1\n\n1,2,1,1,1,1,1\n", r"gt.txt:3: 7 columns, but earlier lines have 6"),
        ("1,1,1,1,-2,1\n", r"gt.txt:1: negative box size w=-2.0"),
        ("1.5,1,1,1,1,1\n", r"gt.txt:1: column 1 \(frame\) is not an integer"),
        ("1,1,nan,1,1,1\n", r"gt.txt:1: column 3 \(x\) is not finite"),
        ("1,,1,1,1,1\n", r"gt.txt:1: column 2 \(id\) is not a number: ''"),
    ],
)
def test_errors_name_the_file_and_line(tmp_path, text, message):
    with pytest.raises(MotFormatError, match=message):
        read_mot(write(tmp_path, text))
    assert issubclass(MotFormatError, ValueError)


def test_table_validates_columns_and_selects_rows():
    t = MotTable.build(
        frame=[1, 1, 2],
        id=[1, 2, 1],
        x=[0, 1, 2],
        y=[0, 0, 0],
        w=[1, 1, 1],
        h=[2, 2, 2],
        conf=[1, 0, 1],
    )
    kept = t.select(t.conf >= 1)
    assert len(kept) == 2 and kept.frame.tolist() == [1, 2] and kept.x.tolist() == [0, 2]
    with pytest.raises(ValueError, match="column id has shape"):
        MotTable.build(frame=[1, 2], id=[1], x=[0, 0], y=[0, 0], w=[1, 1], h=[1, 1])
    with pytest.raises(ValueError, match="negative size"):
        MotTable.build(frame=[1], id=[1], x=[0], y=[0], w=[1], h=[-1])
    with pytest.raises(ValueError, match="non-integer"):
        MotTable.build(frame=[1.5], id=[1], x=[0], y=[0], w=[1], h=[1])
    with pytest.raises(ValueError, match="n_columns"):
        write_mot(t, "unused.txt", n_columns=5)
    empty = MotTable.build(*[[]] * 6)
    assert len(empty) == 0 and empty.xywh().shape == (0, 4)
