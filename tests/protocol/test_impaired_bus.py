import numpy as np
import pytest

from handover.messages import Watermark
from protocol.impaired_bus import ImpairedBus, Impairment


class Recorder:
    """The wrapped bus: records what goes out."""

    def __init__(self) -> None:
        self.sent: list[float] = []
        self.closed = False
        self.agent = "uav1"

    def publish(self, msg) -> None:
        self.sent.append(msg.t)

    def close(self) -> None:
        self.closed = True


def publish_all(impairment: Impairment, n: int = 400) -> tuple[Recorder, ImpairedBus]:
    inner = Recorder()
    bus = ImpairedBus(inner, impairment, np.random.default_rng(0))
    for i in range(n):
        bus.publish(Watermark("uav1", float(i)))
    bus.close()
    return inner, bus


def test_nothing_happens_without_impairment():
    inner, bus = publish_all(Impairment())
    assert inner.sent == [float(i) for i in range(400)] and inner.closed
    assert bus.agent == "uav1"  # the rest is the wrapped bus's


def test_duplicates_repeat_a_message_at_once_at_about_the_given_rate():
    inner, bus = publish_all(Impairment(duplicate_prob=0.25))
    assert len(inner.sent) == 400 + bus.duplicated
    assert 60 < bus.duplicated < 140
    assert sorted(set(inner.sent)) == [float(i) for i in range(400)]
    assert inner.sent == sorted(inner.sent)  # duplicates only, no reordering


def test_reordering_lets_the_next_message_overtake_and_loses_nothing():
    inner, bus = publish_all(Impairment(reorder_prob=0.3))
    assert sorted(inner.sent) == [float(i) for i in range(400)]  # every one, once
    overtaken = sum(b < a for a, b in zip(inner.sent, inner.sent[1:]))
    assert 60 < bus.reordered < 180 and overtaken > 30


def test_the_spec_parses_and_bad_values_are_named():
    assert Impairment.parse("dup=0.1, reorder=0.2") == Impairment(0.1, 0.2)
    assert Impairment.parse("") == Impairment()
    for text, name in (("dup=2", "duplicate_prob"), ("loss=0.1", "loss=0.1"),
                       ("dup=x", "'x'"), ("reorder", "reorder")):
        with pytest.raises(ValueError, match=name):
            Impairment.parse(text)
