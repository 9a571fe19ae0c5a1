"""The loss census runs on the engine as it is and names a cause for every transit lost."""

from __future__ import annotations

import re

import pytest

from bench.pose_census import main


def test_every_transit_lost_only_with_the_changed_parameters_gets_a_cause(capsys):
    # A new ID costs nothing: every entry takes one, so every handover is lost.
    assert main(["--scenario", "free-flow", "--duration", "30", "--seed", "3",
                 "--pose-error", "none", "--params", "new_id_cost=0"]) == 0
    out = capsys.readouterr().out
    lost = int(re.search(r"lost only in the second run: (\d+)", out).group(1))
    causes = [int(n) for n in re.findall(r"^  .+: (\d+)$", out, re.M)]
    assert lost > 0 and sum(causes) == lost, out


def test_a_parameter_that_is_not_one_is_refused_by_name(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["--params", "first_horizon=0.5"])
    assert stopped.value.code == 2
    assert "unknown handover parameter(s): first_horizon" in capsys.readouterr().err
