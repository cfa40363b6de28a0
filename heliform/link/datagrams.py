"""MAVLink messages out of UDP datagrams with pymavlink's parser, one parser per sender.

A ground-station socket (a vehicle's GCS port, a ground station's, the world's mission gate)
hears several senders, each with its own sequence numbers and signing stream, so each gets a
parser of its own. A datagram carries whole frames: the bytes of a frame cut short at its end
are dropped with it (:func:`forget_partial`), where pymavlink would keep them and take the
first bytes of that sender's next datagram for their rest, losing its good frame as well.
Malformed input is counted, never raised.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from heliform.mavlink import heliform_dialect

__all__ = ["DatagramParsers", "forget_partial", "parse_datagram"]


def forget_partial(parser: mavlink.MAVLink) -> None:
    """Drop the bytes of an incomplete frame left in a pymavlink parser (its public buffer state)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink.HEADER_LEN_V1 + 2


def parse_datagram(parser: mavlink.MAVLink, data: bytes) -> tuple[list, bool]:
    """The messages of one datagram, ``BAD_DATA`` included, and whether the datagram was malformed
    beyond them (the parser raised, or a frame was cut short at its end: both dropped)."""
    try:
        messages = parser.parse_buffer(data) or []
    except Exception:  # pymavlink raises on some bad input even with robust_parsing
        messages, broken = [], True
    else:
        broken = False
    if parser.buf_len():
        forget_partial(parser)
        broken = True
    return messages, broken


class DatagramParsers:
    """A robust pymavlink parser per sender address, and the count of what did not parse.

    Parameters
    ----------
    make : callable, optional
        Makes a sender's parser (default: the heliform dialect's ``MAVLink(None)``).

    Attributes
    ----------
    malformed : int
        Datagrams that raised or ended in a torn frame, and ``BAD_DATA`` messages.
    """

    def __init__(self, make: Callable[[], mavlink.MAVLink] | None = None) -> None:
        self._make = make or (lambda: heliform_dialect.MAVLink(None))
        self._parsers: dict = {}
        self.malformed = 0

    def parse(self, data: bytes, address) -> list:
        """The good messages of one datagram from ``address``; the rest is counted in :attr:`malformed`."""
        parser = self._parsers.get(address)
        if parser is None:
            parser = self._parsers[address] = self._make()
            parser.robust_parsing = True
        messages, broken = parse_datagram(parser, data)
        good = [m for m in messages if m.get_type() != "BAD_DATA"]
        self.malformed += (len(messages) - len(good)) + broken
        return good
