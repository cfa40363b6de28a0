"""The controller's note that its answer waits for neighbours (heliform.hil.waiting_text), as
the world reads it from a STATUSTEXT payload."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from heliform.hil import parse_waiting, waiting_text


def _payload(text: str) -> bytes:
    mav = mavlink.MAVLink(None, 3, 1)
    msg = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, text.encode("ascii"))
    return msg.pack(mav)[10:-2]  # the payload of the MAVLink 2 frame (trailing zeros cut)


@pytest.mark.parametrize(("senders", "t_us"), [((1,), 7_592_000), ((1, 100), 0), ((3, 4, 100), 123_456_789_012)])
def test_a_waiting_note_reads_back_as_its_senders_and_time(senders: tuple[int, ...], t_us: int) -> None:
    text = waiting_text(senders, t_us)
    assert len(text) <= 50
    assert parse_waiting(_payload(text)) == (senders, t_us)


def test_a_note_too_long_for_a_statustext_keeps_the_first_senders_that_fit() -> None:
    senders = tuple(range(1, 40))
    text = waiting_text(senders, 10**12)
    got = parse_waiting(_payload(text))
    assert len(text) <= 50 and got is not None
    assert got[0] == senders[: len(got[0])] and got[1] == 10**12


@pytest.mark.parametrize("text", ["plant link lost", "waiting for", "waiting for x at t=5", "waiting for 1 at t=",
                                  "waiting for 1 at 5"])
def test_any_other_text_is_no_waiting_note(text: str) -> None:
    assert parse_waiting(_payload(text)) is None
