"""MAVLink 2 framing without pymavlink's per-byte parser: split, check and build frames.

pymavlink's ``parse_buffer`` costs about 45 us per ``ODOMETRY`` and ``pack`` about 25 us per
``HIL_ACTUATOR_CONTROLS`` on this project's machine, more than the control step itself. The
lockstep HIL link exchanges one of each per vehicle hundreds of times per simulated second,
so both ends frame its messages here: ``struct`` layouts and CRC extras are taken from the
generated dialect classes, so the bytes are the ones pymavlink would produce (tests compare).

:class:`FrameReader` splits a byte stream (TCP) or datagrams (UDP) into CRC-checked MAVLink 1/2
frames. On a bad CRC, an unknown message id or a bad header it resynchronises one byte later
(unlike pymavlink's parser, which would swallow the claimed length and with it a good frame
behind a bogus one). Malformed bytes, bad CRCs and unknown ids are counted, never raised.
"""

from __future__ import annotations

import re
import struct
from typing import Protocol

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink

__all__ = ["CRC_EXTRA", "FrameReader", "SequenceSource", "encode_frame", "pack_message"]

#: CRC extra byte of every message id of the common dialect.
CRC_EXTRA = {msgid: cls.crc_extra for msgid, cls in mavlink.mavlink_map.items()}
_EXTRA_BYTES = [bytes((b,)) for b in range(256)]
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_MARKERS = re.compile(rb"[\xfd\xfe]")
_MAX_BUFFER = 8192  # bytes kept while waiting for the rest of a frame


class Counters(Protocol):
    """What :class:`FrameReader` updates (any object with these integer attributes, e.g.
    :class:`heliform.link.counters.LinkCounters`)."""

    rx_frames: int
    malformed: int
    garbage_bytes: int
    bad_crc: int
    unknown_id: int


class SequenceSource(Protocol):
    """A sender's header state: ``pymavlink``'s ``MAVLink`` object has these attributes."""

    seq: int
    srcSystem: int
    srcComponent: int


class FrameReader:
    """Split bytes into CRC-checked MAVLink 1/2 frames.

    Parameters
    ----------
    counters : object with ``rx_frames``, ``malformed``, ``garbage_bytes``, ``bad_crc``, ``unknown_id``
        Updated as bytes are fed. ``malformed`` counts runs of discarded bytes between good
        frames (``garbage_bytes`` their length); a bad frame may be counted again while bytes
        before it are still incomplete.
    """

    def __init__(self, counters: Counters) -> None:
        self.counters = counters
        self._buf = bytearray()

    def reset(self) -> None:
        """Forget buffered bytes (a new connection)."""
        self._buf = bytearray()

    def feed(self, data: bytes, datagram: bool = False) -> list[tuple[int, int, int, bytes]]:
        """Add bytes; return the complete valid frames.

        Parameters
        ----------
        data : bytes
            Bytes received.
        datagram : bool
            The bytes are one UDP datagram: nothing is carried over to the next call.

        Returns
        -------
        list of (msgid, sysid, compid, payload)
            Payloads as sent (MAVLink 2 may have truncated trailing zeros).
        """
        out = []
        if not self._buf:
            # fast path: whole unsigned MAVLink 2 frames back to back, the usual traffic; from the
            # first byte that does not start one, the general search takes over
            c = self.counters
            n = len(data)
            pos = 0
            while n - pos >= 12 and data[pos] == 0xFD and not data[pos + 2]:
                end = pos + 10 + data[pos + 1]
                if end + 2 > n:
                    break
                msgid = data[pos + 7] | (data[pos + 8] << 8) | (data[pos + 9] << 16)
                extra = CRC_EXTRA.get(msgid)
                if extra is None or (crc16.mcrf4xx(_EXTRA_BYTES[extra], crc16.mcrf4xx(data[pos + 1:end], 0xFFFF))
                                     != data[end] | (data[end + 1] << 8)):
                    break
                c.rx_frames += 1
                out.append((msgid, data[pos + 5], data[pos + 6], data[pos + 10:end]))
                pos = end + 2
            if pos == n:
                return out
            if pos:
                data = data[pos:]
        buf = self._buf
        buf += data
        pos, keep = self._search(buf, out)
        self._carry(buf, pos, keep, datagram)
        return out

    def _search(self, buf: bytearray, out: list) -> tuple[int, int]:
        """Find the valid frames in ``buf`` (appended to ``out``), resynchronising a byte after a bad one.

        Returns
        -------
        pos : int
            The first byte not consumed by a good frame.
        keep : int
            The first incomplete candidate frame after ``pos`` (-1: none).
        """
        c = self.counters
        n = len(buf)
        pos = 0
        keep = -1
        search = _MARKERS.search
        i = 0
        while True:
            m = search(buf, i)
            if m is None:
                return pos, keep
            j = m.start()
            i = j + 1
            if buf[j] == 0xFD:
                if n - j < 10:
                    if keep < 0:
                        keep = j
                    continue
                length = buf[j + 1]
                flags = buf[j + 2]
                if flags & 0xFE:
                    continue
                hdr = 10
                total = 12 + length + (13 if flags & 1 else 0)
                msgid = buf[j + 7] | (buf[j + 8] << 8) | (buf[j + 9] << 16)
                sysid, compid = buf[j + 5], buf[j + 6]
            else:
                if n - j < 6:
                    if keep < 0:
                        keep = j
                    continue
                length = buf[j + 1]
                hdr = 6
                total = 8 + length
                msgid = buf[j + 5]
                sysid, compid = buf[j + 3], buf[j + 4]
            if n - j < total:
                if keep < 0:
                    keep = j
                continue
            extra = CRC_EXTRA.get(msgid)
            if extra is None:
                c.unknown_id += 1
                continue
            end = j + hdr + length
            crc = crc16.mcrf4xx(_EXTRA_BYTES[extra], crc16.mcrf4xx(buf[j + 1:end], 0xFFFF))
            if crc != buf[end] | (buf[end + 1] << 8):
                c.bad_crc += 1
                continue
            if j > pos:
                c.malformed += 1
                c.garbage_bytes += j - pos
            c.rx_frames += 1
            out.append((msgid, sysid, compid, bytes(buf[j + hdr:end])))
            pos = i = j + total
            keep = -1

    def _carry(self, buf: bytearray, pos: int, keep: int, datagram: bool) -> None:
        """Count what :meth:`_search` left and keep an incomplete frame for the next call (a stream)."""
        c = self.counters
        n = len(buf)
        if datagram or keep < 0:
            if n > pos:
                c.malformed += 1
                c.garbage_bytes += n - pos
            self._buf = bytearray()
        else:
            if keep > pos:
                c.malformed += 1
                c.garbage_bytes += keep - pos
            if n - keep > _MAX_BUFFER:
                c.malformed += 1
                c.garbage_bytes += n - keep
                self._buf = bytearray()
            else:
                self._buf = buf[keep:]


def encode_frame(sender: SequenceSource, msgid: int, crc_extra: int, payload: bytes) -> bytes:
    """A MAVLink 2 frame of a packed payload: trailing zeros cut (as pymavlink), header, CRC.

    Parameters
    ----------
    sender : MAVLink or SequenceSource
        Source system and component; its sequence number advances.
    msgid, crc_extra : int
        The message's id and CRC extra (``MAVLink_<name>_message.id`` / ``.crc_extra``).
    payload : bytes
        The payload packed with the message's ``struct`` layout (wire order).
    """
    payload = payload.rstrip(b"\0") or payload[:1]
    seq = sender.seq
    sender.seq = (seq + 1) & 0xFF
    body = _HEADER_V2.pack(0xFD, len(payload), 0, 0, seq, sender.srcSystem, sender.srcComponent,
                           msgid & 0xFFFF, msgid >> 16) + payload
    crc = crc16.mcrf4xx(body[1:] + _EXTRA_BYTES[crc_extra], 0xFFFF)
    return body + crc.to_bytes(2, "little")


def pack_message(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """Pack with pymavlink and advance the sequence number (as ``MAVLink.send`` would)."""
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return data
