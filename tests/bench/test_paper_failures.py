"""``python -m bench.paper_failures``: every failed transit gets exactly one cause."""

from __future__ import annotations

import re

import pytest

from bench.paper_failures import main


def test_every_failure_has_one_cause_and_every_transit_is_counted_once(capsys):
    assert main(["--scenario", "overtaking", "--duration", "30", "--detections", "ideal"]) == 0
    out = capsys.readouterr().out
    ok, total = map(int, re.search(r"\((\d+) of (\d+) transits\)", out).groups())
    assert total >= 20 and ok < total  # dense enough for paper to fail some
    exposed = [int(n) for n in re.findall(r"a rival in the gates: (\d+) transits", out)]
    assert sum(exposed) == total
    causes = [int(n) for n in re.findall(r"^\s+(\d+)\s+\S", out, flags=re.MULTILINE)]
    assert sum(causes) == total - ok
    assert "lateral argmin" in out


def test_an_unknown_scenario_is_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--scenario", "rush-hour"])
    assert stop.value.code == 2
    assert "rush-hour" in capsys.readouterr().err
