"""The parameter comparison scores each set on the same world and local tracks."""

from __future__ import annotations

import re

from bench.params import main


def test_each_set_gets_a_row_scored_on_the_same_world(capsys):
    # A new ID that costs nothing takes every entry: no handover succeeds.
    assert main(["--scenario", "free-flow", "--duration", "30", "--seed", "3",
                 "--set", "", "--set", "new_id_cost=0"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines()
            if line.startswith("| defaults") or line.startswith("| new_id_cost")]
    hosr = [float(re.findall(r"([\d.]+)%", row)[0]) for row in rows]
    transits = [row.rsplit("|", 2)[1].strip() for row in rows]
    assert len(rows) == 2 and hosr[0] > 90.0 and hosr[1] == 0.0, rows
    assert transits[0] == transits[1] != "0", rows
