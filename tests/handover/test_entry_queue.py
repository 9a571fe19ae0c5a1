"""The entry queue's holds: entries better decided later wait at the first stage of a later
horizon, the others are decided now."""

from __future__ import annotations

from handover.entry_queue import EntryQueue
from handover.messages import Watermark
from handover.offers import UpstreamView
from handover.params import HandoverParams
from handover.pending_entry import PendingEntry


def _entry(local_id: int, t: float) -> PendingEntry:
    return PendingEntry(local_id, t, 160.0, -1.75, -0.175, 0, ("uav1",), zone="eastbound")


def test_held_entries_wait_for_their_later_horizon_and_the_rest_are_decided_now():
    params = HandoverParams()
    queue = EntryQueue(params)
    entries = [_entry(1, 1.2), _entry(2, 1.3)]
    now = queue.hold(entries, 2, lambda e: 4.0 if e.local_id == 1 else None)
    assert [e.local_id for e in now] == [2]
    view = UpstreamView("uav1", "uav2", params.max_offers_per_upstream,
                        params.max_samples_per_offer)
    view.ingest_watermark(Watermark("uav1", 3.0, {"uav2": 0}))
    assert list(queue.ready({"uav1": view}, 3.0, force=False)) == []
    view.ingest_watermark(Watermark("uav1", 4.0, {"uav2": 0}))
    ready = list(queue.ready({"uav1": view}, 4.0, force=False))
    assert [(key, [e.local_id for e in group]) for key, group, _ in ready] == [((4.0, 2, 1), [1])]
