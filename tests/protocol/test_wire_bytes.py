"""The wire bytes of one sample of each message kind, recorded from the codec before the
message registry (issue 19): a refactoring of the codec must not change a byte."""

from __future__ import annotations

import pytest

from handover.messages import (Claim, Correction, Offer, Rename, ResyncFloor, TelemetryHealth,
                               TrackState, TrackUpdate, Watermark)
from protocol.codec import decode, encode

RECORDED = [
    (Offer("uav1", "uav2", 7, "uav1-3", "north", 10.0, 10.5, 120.0, 0.25, 13.0, 1.5),
     "8da17601a16ba56f66666572a466726f6da475617631a174cb4025000000000000a2746fa475617632a373"
     "657107a3676964a6756176312d33a47a6f6e65a56e6f727468a27430cb4024000000000000a173cb405e00"
     "0000000000a47972656ccb3fd0000000000000a3737064cb402a000000000000a3686467cb3ff800000000"
     "0000"),
    (Offer("uav1", "uav2", 8, "uav1-4", "north", 9.0, 10.5, -3.5, -1.0, 0.0, -3.0, 10.25),
     "8ea17601a16ba56f66666572a466726f6da475617631a174cb4025000000000000a2746fa475617632a373"
     "657108a3676964a6756176312d34a47a6f6e65a56e6f727468a27430cb4022000000000000a173cbc00c00"
     "0000000000a47972656ccbbff0000000000000a3737064cb0000000000000000a3686467cbc00800000000"
     "0000a2776dcb4024800000000000"),
    (Claim("uav2", "uav1", "uav1-3", 11.0, 42),
     "87a17601a16ba5636c61696da466726f6da475617632a174cb4026000000000000a2746fa475617631a367"
     "6964a6756176312d33a36c69642a"),
    (Watermark("uav1", 10.5, {"uav2": 7, "uav3": 0}),
     "85a17601a16ba977617465726d61726ba466726f6da475617631a174cb4025000000000000a47365717382"
     "a47561763207a47561763300"),
    (Watermark("uav1", 9.5, {"uav2": 7}, {"uav2": 9.5, "uav3": 10.5}),
     "86a17601a16ba977617465726d61726ba466726f6da475617631a174cb4023000000000000a47365717381"
     "a47561763207a2747482a475617632cb4023000000000000a475617633cb4025000000000000"),
    (TrackUpdate("uav1", 10.5, (TrackState(4, "uav1-3", 1.0, -2.0, 13.0, 1.5, True),
                                TrackState(5, None, 3.0, 4.0, 0.0, 0.0, False))),
     "85a17601a16ba6747261636b73a466726f6da475617631a174cb4025000000000000a6747261636b739287"
     "a36c696404a3676964a6756176312d33a178cb3ff0000000000000a179cbc000000000000000a3737064cb"
     "402a000000000000a3686467cb3ff8000000000000a26d76c387a36c696405a3676964c0a178cb40080000"
     "00000000a179cb4010000000000000a3737064cb0000000000000000a3686467cb0000000000000000a26d"
     "76c2"),
    (ResyncFloor("uav1", "uav2", 10.5, 7),
     "86a17601a16ba5666c6f6f72a466726f6da475617631a174cb4025000000000000a2746fa475617632a373"
     "657107"),
    # Recorded when the kind was added (issue 17): a pose 0.25 s old, no receive age yet.
    (TelemetryHealth("uav1", 10.5, 0.25, None, 9.8, False, 0, 2, 3, 1),
     "8ba17601a16ba974656c656d65747279a466726f6da475617631a174cb4025000000000000a3616765cb3f"
     "d0000000000000a3667073cb402399999999999aa57374616c65c2a66e7374616c6500a362616402a5756e"
     "73696703a662616473696701"),
    # Recorded when provisional IDs came (issue 17 item 1): a track showing one, and a
    # correction; a final ID's track state stays as recorded above.
    (TrackUpdate("uav2", 10.5, (TrackState(6, "uav1-9", 160.0, -1.75, 10.0, 0.0, True, True),)),
     "85a17601a16ba6747261636b73a466726f6da475617632a174cb4025000000000000a6747261636b739188"
     "a36c696406a3676964a6756176312d39a178cb4064000000000000a179cbbffc000000000000a3737064cb"
     "4024000000000000a3686467cb0000000000000000a26d76c3a470726f76c3"),
    (Correction("uav2", 11.0, 42, "uav1-9", "uav1-3", 10.0),
     "88a17601a16baa636f7272656374696f6ea466726f6da475617632a174cb4026000000000000a36c69642a"
     "a470726f76a6756176312d39a3676964a6756176312d33a27465cb4024000000000000"),
    # Recorded when the kind was added (issue 15): uav2 renamed uav2-22, which uav3 took.
    (Rename("uav2", "uav3", 41.5, "uav2-22", "uav1-18"),
     "87a17601a16ba672656e616d65a466726f6da475617632a174cb4044c00000000000a2746fa475617633a3"
     "6f6c64a7756176322d3232a3676964a7756176312d3138"),
]


@pytest.mark.parametrize(("msg", "recorded"), RECORDED, ids=lambda x: type(x).__name__)
def test_encoding_is_byte_for_byte_the_recorded_one(msg: object, recorded: str) -> None:
    assert encode(msg).hex() == recorded
    assert decode(bytes.fromhex(recorded)) == msg
