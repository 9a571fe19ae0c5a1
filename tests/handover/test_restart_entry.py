"""A restart while a vehicle waits for its handover decision: the journal keeps the entry,
and the restarted engine's new track of that vehicle is decided as that entry, against the
upstream's offers, instead of getting a new ID deep in the view."""

from __future__ import annotations

from handover.engine import HandoverEngine
from handover.records import Observation
from handover.messages import Offer, Watermark
from handover.params import HandoverParams

from corridor import EAST_LANES, swarm

SPEED = 12.0  # m/s, east in the first lane: in uav1's view to x 200, in uav2's from x 150


def car_x(t: float) -> float:
    return 130.0 + SPEED * (t - 8.0)


def _restart_while_waiting(journaled: bool, resume_t: float = 16.5) -> dict[str, str | None]:
    """uav1 hands the car to uav2, which sees it enter at x 151 and is killed at 10.5 s, before
    its decision (about 3 s after the joint window); restarted, it sees the car again as a
    new track from ``resume_t``, past the overlap and its entry margin. The restarted engine
    gets uav1's pending offers first, as a resync gives them."""
    topology, params = swarm(), HandoverParams()
    uav1 = HandoverEngine("uav1", topology, params)
    before = HandoverEngine("uav2", topology, params)
    after: HandoverEngine | None = None
    sent: list = []  # what uav1 published for uav2: offers and watermarks
    upstream_gid = None
    y = EAST_LANES[0]
    for k in range(160):
        t = round(8.0 + 0.1 * k, 6)
        x = car_x(t)
        out = uav1.step([Observation(1, x, y, SPEED, 0.0)] if x <= 200.0 else [], [], t)
        upstream_gid = uav1.gid_of(1) or upstream_gid  # uav1 forgets the car once it left
        news = [m for m in out if isinstance(m, (Offer, Watermark))]
        sent += news
        if t < 10.5:
            seen = [Observation(5, x, y, SPEED, 0.0)] if x >= 151.0 else []
            before.step(seen, news, t)
        elif t >= resume_t:
            if after is None:
                after = HandoverEngine("uav2", topology, params, epoch=1, journaled=tuple(
                    before.last_seen()) if journaled else ())
                news = [m for m in sent if isinstance(m, Offer)] + news[-1:]  # the resync
            after.step([Observation(1, x, y, SPEED, 0.0)], news, t)
    assignments = {a.local_id: a for a in after.take_assignments()}
    return {"uav1": upstream_gid, "before": before.gid_of(5), "after": after.gid_of(1),
            "from": assignments[1].upstream if 1 in assignments else None,
            "taken back": after.taken_back}


def test_a_vehicle_waiting_for_its_decision_at_the_crash_keeps_its_upstream_id():
    got = _restart_while_waiting(journaled=True)
    assert got == {"uav1": "uav1-1", "before": None, "after": "uav1-1", "from": "uav1",
                   "taken back": 1}


def test_without_the_journal_the_same_vehicle_gets_a_new_id():
    got = _restart_while_waiting(journaled=False)
    assert got == {"uav1": "uav1-1", "before": None, "after": "uav2.1-1", "from": None,
                   "taken back": 0}
