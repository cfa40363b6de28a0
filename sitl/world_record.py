"""The world's recorder of true states (``heli-sitl --record``, ``world_record.npz``).

Every ``record_every``-th plant sample: the state at ``t`` before the step, the inputs
commanded for the step from ``t`` and the ground contact, in growing chunks so a long run
does not copy its history at every append.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["Recorder", "save_npz"]


class Recorder:
    """Recorded samples in growing chunks: ``t (K,)``, ``x (K, N, 12)``, ``u (K, N, 4)``, ``on_ground (K, N)``."""

    def __init__(self, n: int, chunk: int = 4096) -> None:
        self.n = n
        self.chunk = chunk
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self._k = chunk

    def add(self, t: float, x: np.ndarray, u: np.ndarray, on_ground: np.ndarray) -> None:
        """Append one sample (copies)."""
        if self._k == self.chunk:
            n = self.n
            self._chunks.append((np.empty(self.chunk), np.empty((self.chunk, n, 12)),
                                 np.empty((self.chunk, n, 4)), np.empty((self.chunk, n), dtype=bool)))
            self._k = 0
        ct, cx, cu, cg = self._chunks[-1]
        k = self._k
        ct[k] = t
        cx[k] = x
        cu[k] = u
        cg[k] = on_ground
        self._k = k + 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The samples as contiguous arrays."""
        if not self._chunks:
            n = self.n
            return {"t": np.empty(0), "x": np.empty((0, n, 12)), "u": np.empty((0, n, 4)),
                    "on_ground": np.empty((0, n), dtype=bool)}
        parts = [tuple(a[: self.chunk if i < len(self._chunks) - 1 else self._k] for a in c)
                 for i, c in enumerate(self._chunks)]
        keys = ("t", "x", "u", "on_ground")
        return {key: np.concatenate([p[j] for p in parts]) for j, key in enumerate(keys)}

    def recording(self, system_ids: list[int], dt_s: float) -> dict[str, np.ndarray]:
        """:meth:`arrays` plus ``system_ids (N,)`` (the plant rows' vehicles) and ``dt_s`` (the plant step, s)."""
        out = self.arrays()
        out["system_ids"] = np.array(system_ids)
        out["dt_s"] = np.array(dt_s)
        return out


def save_npz(path: str | Path, recording: dict[str, np.ndarray]) -> None:
    """Write a recording (:meth:`Recorder.recording`) to an ``.npz`` file (``world_record.npz``)."""
    np.savez(path, **recording)
