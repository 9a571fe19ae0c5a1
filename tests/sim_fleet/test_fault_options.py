"""The agent's fault-injection options: a bad value stops it with one line and exit code 2."""

from pathlib import Path

import pytest

from skyrelay.cli import main

SWARM = Path(__file__).resolve().parents[2] / "deploy" / "swarm-3.toml"


@pytest.mark.parametrize(("option", "needle"), [
    (("--impair", "dup=3"), "duplicate_prob must be in [0, 1], got 3.0"),
    (("--impair", "drop=0.1"), "'drop=0.1'"),
    (("--impair", "dup=0.1,seed=x"), "seed 'x'"),
    (("--clock-offset", "nan"), "clock_offset_s must be finite"),
])
def test_a_bad_fault_option_is_one_line_and_exit_2(tmp_path, capsys, option, needle):
    det = tmp_path / "det" / "det.txt"
    det.parent.mkdir()
    det.write_text("1,-1,10,10,20,20,0.9,-1,-1,-1\n")
    (tmp_path / "frame_times.csv").write_text("frame,t\n1,0.0\n")
    code = main(["agent", "--swarm", str(SWARM), "--id", "uav1", "--detections", str(det),
                 "--out", str(tmp_path / "out"), *option])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err
