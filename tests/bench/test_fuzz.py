"""The bounded fuzz run of ``make test``: every target, no crash, no unclear message."""

from __future__ import annotations

from bench.fuzz import TARGETS, run


def test_a_bounded_fuzz_run_finds_no_crash_and_counts_every_rejection():
    tallies = {t.name: t for t in run(10_000, seed=7, targets=list(TARGETS))}
    assert set(tallies) == set(TARGETS)
    for tally in tallies.values():
        assert not tally.crashes, (tally.name, dict(tally.crashes), tally.first_crash)
        assert not sum(tally.unclear.values()), (tally.name, tally.unclear_examples)
        # The samples are valid and most mutations break them: both outcomes must occur.
        assert tally.accepted > 0 and sum(tally.rejected.values()) > 0, tally.name
    codec, inbox = tallies["codec"], tallies["inbox"]
    assert codec.inputs == inbox.inputs == 10_000
    assert codec.accepted + sum(codec.rejected.values()) == codec.inputs
    # Every payload offered to the inbox ended in one counter (the target checks it per batch).
    assert inbox.rejected["rate limited"] > 0 and inbox.rejected["inbox full"] > 0
    assert inbox.accepted + sum(inbox.rejected.values()) == inbox.inputs
