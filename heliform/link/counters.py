"""What a link's layer counts: bytes and frames received, and what was dropped as malformed.

Each end of the HIL link extends :class:`LinkCounters` with what its messages count
(:class:`sitl.hil_link.HilCounters`, :class:`fcs.plant_link.PlantCounters`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["LinkCounters"]


@dataclass
class LinkCounters:
    """What the link layer received and dropped (all counts); :class:`heliform.link.frames.FrameReader`
    updates all but ``rx_bytes``.

    ``malformed`` counts runs of discarded bytes between good frames (``garbage_bytes`` their
    length); a bad frame may be counted again when bytes before it are still incomplete.
    """

    rx_bytes: int = 0
    rx_frames: int = 0
    malformed: int = 0
    garbage_bytes: int = 0
    bad_crc: int = 0
    unknown_id: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict (in field order)."""
        return asdict(self)
