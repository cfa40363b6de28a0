"""MAVLink telemetry logs (``.tlog``): frames split from datagrams, and the log's entries read back.

The format is the standard telemetry log (what MAVProxy and QGroundControl write and
``pymavlink.mavutil.mavlink_connection(path)`` reads): for each frame, the receive time as an
8-byte big-endian count of microseconds since the Unix epoch, then the frame's bytes. The hub
(:mod:`gcs_tools.fleet.hub`) writes them; the reports and the replay read them.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

__all__ = ["STAMP", "read_tlog", "split_frames", "tlog_frames"]

STAMP = struct.Struct(">Q")
_STAMP = STAMP


def split_frames(data: bytes) -> Iterator[tuple[int, bytes]]:
    """The MAVLink frames of a datagram as ``(system id, frame bytes)``; bytes before a start
    marker and a truncated last frame are skipped."""
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == 0xFD and i + 10 <= n:  # MAVLink 2: header 10, CRC 2, signature 13 if flagged
            length = 10 + data[i + 1] + 2 + (13 if data[i + 2] & 0x01 else 0)
            system = data[i + 5]
        elif magic == 0xFE and i + 6 <= n:  # MAVLink 1: header 6, CRC 2
            length = 6 + data[i + 1] + 2
            system = data[i + 3]
        else:
            i += 1
            continue
        if i + length > n:
            return
        yield system, data[i:i + length]
        i += length


def _tlog_entries(data: bytes) -> Iterator[tuple[int, bytes]]:
    """``(receive time us, frame)`` of every complete entry of a tlog's bytes, stopping at a torn one."""
    i = 0
    while i + _STAMP.size < len(data):
        frames = split_frames(data[i + _STAMP.size:i + _STAMP.size + 280])
        first = next(frames, None)
        if first is None or not data.startswith(first[1], i + _STAMP.size):
            return
        yield _STAMP.unpack_from(data, i)[0], first[1]
        i += _STAMP.size + len(first[1])


def tlog_frames(path: str | Path) -> int:
    """Number of complete (timestamp, frame) entries of a ``.tlog`` (a torn last entry is not counted)."""
    return sum(1 for _ in _tlog_entries(Path(path).read_bytes()))


def read_tlog(path: str | Path, types: set[str] | None = None) -> Iterator[tuple[int, object]]:
    """The messages of a ``.tlog`` as ``(receive time us since the epoch, message)``, decoded with
    the heliform dialect (common.xml and the formation messages); frames that do not decode (a bad
    CRC, an unknown id) are skipped. ``types``: only messages of these names."""
    from heliform.mavlink import heliform_dialect as dialect

    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    for stamp, frame in _tlog_entries(Path(path).read_bytes()):
        try:
            messages = parser.parse_buffer(frame) or []
        except dialect.MAVError:
            continue
        for msg in messages:
            if msg.get_type() != "BAD_DATA" and (types is None or msg.get_type() in types):
                yield stamp, msg
