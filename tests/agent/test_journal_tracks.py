"""The journal's track snapshots and its compaction: a long run's journal stays small, and a
restart after any number of compactions restores the same state."""

from __future__ import annotations

import json

from agent.journal import JOURNAL_FILE, OWN_KEY_STRIDE, OWN_WINDOW_S, OutgoingJournal
from handover.pending_entry import PendingEntry
from handover.alignment import Offset
from handover.identity import LastSeen
from handover.messages import Offer
from handover.params import HandoverParams


def offer(seq: int, gid: str, t: float) -> Offer:
    return Offer("uav1", "uav2", seq, gid, "eastbound", t, t, 170.0, -0.3, 12.0, 0.0)


def sightings(t: float, n: int = 20) -> list[LastSeen]:
    return [LastSeen(f"uav1-{i}", t, 40.0 + i, -1.75, 12.5, 0.01, "eastbound") for i in range(n)]


def test_a_restart_after_many_compactions_restores_the_same_state(tmp_path):
    params = HandoverParams()
    journal = OutgoingJournal(tmp_path, "uav1", params, compact_bytes=20_000)
    sizes = []
    for k in range(2000):  # 200 s of data at 10 Hz: offers, their claims, snapshots
        t = 0.1 * k
        journal.record(offer(k + 1, f"uav1-{k}", t))
        if k >= 3:
            journal.retire([("uav2", f"uav1-{k - 3}")], t)  # claimed 0.3 s later
        journal.snapshot(sightings(t))
        sizes.append((tmp_path / JOURNAL_FILE).stat().st_size)
    state = (journal.state, journal.pending("uav2"), journal.compactions)
    journal.close()
    assert state[2] > 50  # compacted itself all along
    # No growth with the run's length: at most the threshold and one compacted state.
    assert max(sizes) <= 20_000 + 4_000 and max(sizes[1000:]) <= 1.1 * max(sizes[:1000])
    restarted = OutgoingJournal(tmp_path, "uav1", params)
    # What was pending (the last three offers) and the last snapshot, as written.
    assert restarted.pending("uav2") == [offer(k + 1, f"uav1-{k}", 0.1 * k)
                                         for k in (1997, 1998, 1999)]
    assert restarted.state.last_seq == {"uav2": 2000}
    assert restarted.tracks == tuple(sightings(0.1 * 1999))
    restarted.close()
    # A restart of the restart (compacted at open, no appends) restores the same again.
    third = OutgoingJournal(tmp_path, "uav1", params)
    assert third.tracks == tuple(sightings(0.1 * 1999)) and third.restored == 3
    third.close()


def test_a_bad_snapshot_is_counted_and_the_one_before_kept(tmp_path):
    journal = OutgoingJournal(tmp_path, "uav1", HandoverParams())
    journal.snapshot(sightings(5.0, n=2))
    journal.close()
    with open(tmp_path / JOURNAL_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps({"tracks": [["uav1-0", 6.0, 1.0, 2.0, "fast", 0.0, "eastbound"]]})
                + "\n")
        f.write(json.dumps({"tracks": [["uav1-0", 6.0, 1.0, 2.0, float("nan"), 0.0, "e"]]})
                + "\n")
        f.write('{"tracks": [["uav1-0", 6.0, 1.0')  # torn by a kill -9 mid-write
    restarted = OutgoingJournal(tmp_path, "uav1", HandoverParams())
    assert restarted.bad_lines == 3 and restarted.tracks == tuple(sightings(5.0, n=2))
    restarted.close()


def test_a_track_waiting_for_its_decision_is_journaled_with_its_entry(tmp_path):
    waiting = LastSeen(None, 10.4, 155.0, -1.75, 12.0, 0.0, "eastbound", PendingEntry(
        0, 9.8, 151.0, -1.75, -0.25, 0, ("uav1",), x=151.0, y=-1.75, narrowed=True,
        zone="eastbound", heading=0.0, speed=12.0))
    settling = LastSeen(None, 10.4, 152.0, -5.25, 9.0, 0.0, "eastbound", PendingEntry(
        0, 10.3, 152.0, -5.25, -0.75, 0, ("uav1", "uav3"), x=152.0, y=-5.25))
    journal = OutgoingJournal(tmp_path, "uav2", HandoverParams())
    journal.snapshot([*sightings(10.4, n=2), waiting, settling])
    journal.close()
    restarted = OutgoingJournal(tmp_path, "uav2", HandoverParams())
    assert restarted.tracks == (*sightings(10.4, n=2), waiting, settling)
    assert restarted.bad_lines == 0
    restarted.close()


def test_the_own_correction_samples_outlive_restarts_and_compactions(tmp_path):
    # What the drone's own pose correction learnt from (``handover.road_calibration``): a
    # restart estimates its pose from them, not from its first frames alone.
    params = HandoverParams()
    journal = OutgoingJournal(tmp_path, "uav1", params, compact_bytes=20_000)
    for k in range(3000):  # 300 s, one vehicle sampled at 10 Hz
        journal.own([(0.1 * k, 7, 100.0 + k, -1.75, 0.0)])
    assert journal.compactions > 5
    journal.close()
    restarted = OutgoingJournal(tmp_path, "uav1", params)
    times = [sample[0] for sample in restarted.own_samples]
    assert times == sorted(times) and times[-1] == 0.1 * 2999
    assert times[0] >= times[-1] - OWN_WINDOW_S - 1e-9  # only what an estimate looks at
    assert len(times) > 1000 and {s[1] for s in restarted.own_samples} == {-8}
    restarted.own([(300.0, 7, 3100.0, -1.75, 0.0)])  # the restart's own vehicle 7
    restarted.close()
    with open(tmp_path / JOURNAL_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps({"own": [[301.0, 5, 1.0, 2.0, "east"]]}) + "\n")
    third = OutgoingJournal(tmp_path, "uav1", params)
    # The two runs' vehicles 7 stay apart, and apart from the third run's own ids (>= 0).
    assert {s[1] for s in third.own_samples} == {-8, -8 - OWN_KEY_STRIDE}
    assert third.bad_lines == 1 and third.own_samples[-1][0] == 300.0
    third.close()


def test_the_alignments_outlive_a_restart(tmp_path):
    params = HandoverParams()
    journal = OutgoingJournal(tmp_path, "uav2", params)
    first, later = Offset(0.5, 1.0, 0.0, 180.0, 12, 4), Offset(0.6, 1.1, 0.01, 181.0, 30, 9)
    journal.aligned({"uav1": first})
    journal.aligned({"uav1": first})  # unchanged: not written again
    journal.aligned({"uav1": later, "uav3": first})
    journal.close()
    assert (tmp_path / JOURNAL_FILE).read_text().count('"aligned"') == 2
    restarted = OutgoingJournal(tmp_path, "uav2", params)
    assert restarted.offsets == {"uav1": later, "uav3": first}
    restarted.close()
    third = OutgoingJournal(tmp_path, "uav2", params)  # after the compaction at open
    assert third.offsets == {"uav1": later, "uav3": first}
    third.close()


def test_an_entry_journaled_before_its_settling_frames_were_kept_reads_as_one_frame(tmp_path):
    row = [None, 10.4, 152.0, -5.25, 9.0, 0.0, "eastbound",
           [10.3, 152.0, -5.25, -0.75, 0, ["uav1"], 152.0, -5.25, False, None, None, None]]
    with open(tmp_path / JOURNAL_FILE, "w", encoding="utf-8") as f:
        f.write(json.dumps({"tracks": [row]}) + "\n")
    restarted = OutgoingJournal(tmp_path, "uav2", HandoverParams())
    assert restarted.bad_lines == 0 and restarted.tracks[0].entry.frames == 1
    restarted.close()
