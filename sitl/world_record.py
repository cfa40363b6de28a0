"""The world's recorder of true states (``heli-sitl --record``, ``world_record.npz``).

Every ``record_every``-th plant sample: the state at ``t`` before the step, the inputs
commanded for the step from ``t`` and the ground contact, in growing chunks so a long run
does not copy its history at every append.

Streamed (:class:`RecordStream`): with ``--record FILE`` the samples also go, as they are
taken, to an append-only raw file next to it (:func:`stream_path`: ``world_record.npz`` ->
``world_record.stream``), flushed to the operating system at least once a simulated second, so
a world killed by any signal (SIGKILL too) loses at most its last simulated second. A clean
exit writes the ``.npz`` and removes the stream; :func:`read_record` reads either.

The stream's layout (little-endian): the 8 bytes ``HFWREC1\\n``, a uint32 length and that
many bytes of JSON header (``n``, ``system_ids``, ``dt_s``), then one fixed-size row per
sample: ``t`` (float64, s), ``x`` (N x 12 float64), ``u`` (N x 4 float64), ``on_ground`` (N
uint8). A torn last row (the kill landed in mid-write) is not read.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import BinaryIO

import numpy as np

__all__ = ["FLUSH_S", "MAGIC", "RecordStream", "Recorder", "read_record", "save_npz", "stream_path"]

MAGIC = b"HFWREC1\n"
#: Simulated seconds between flushes of the stream at most.
FLUSH_S = 1.0


def stream_path(record_path: str | Path) -> Path:
    """The raw stream of the record ``record_path`` (``world_record.npz`` -> ``world_record.stream``)."""
    return Path(record_path).with_suffix(".stream")


def _row_dtype(n: int) -> np.dtype:
    return np.dtype([("t", "<f8"), ("x", "<f8", (n, 12)), ("u", "<f8", (n, 4)), ("on_ground", "u1", (n,))])


class RecordStream:
    """The append-only raw file of a record (see the module's docstring for its layout).

    Parameters
    ----------
    path : str or Path
        The stream file (created, or truncated).
    system_ids : list of int
        The plant rows' vehicles.
    dt_s : float
        The plant step, s (as the ``.npz``'s ``dt_s``).
    flush_s : float
        Simulated seconds between flushes at most.
    """

    def __init__(self, path: str | Path, system_ids: list[int], dt_s: float, flush_s: float = FLUSH_S) -> None:
        self.path = Path(path)
        self.n = len(system_ids)
        self.flush_s = flush_s
        self._row = np.zeros((), dtype=_row_dtype(self.n))
        header = json.dumps({"n": self.n, "system_ids": [int(s) for s in system_ids], "dt_s": float(dt_s)}).encode()
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - open for the run, closed by close()
        self._file.write(MAGIC + struct.pack("<I", len(header)) + header)
        self._file.flush()
        self._flushed_t: float | None = None
        self.samples = 0

    def add(self, t: float, x: np.ndarray, u: np.ndarray, on_ground: np.ndarray) -> None:
        """Append one sample; flush when ``flush_s`` simulated seconds have passed since the last flush."""
        f = self._file
        if f is None:
            return
        row = self._row
        row["t"], row["x"], row["u"], row["on_ground"] = t, x, u, on_ground
        f.write(row.tobytes())
        self.samples += 1
        if self._flushed_t is None or t - self._flushed_t >= self.flush_s:
            f.flush()
            self._flushed_t = t

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def read_record(path: str | Path) -> dict[str, np.ndarray]:
    """A record as arrays: ``t``, ``x``, ``u``, ``on_ground``, ``system_ids``, ``dt_s``, ``complete``.

    ``path`` is an ``.npz`` (a complete run: ``complete`` True) or a raw stream (``complete``
    False: what a killed world left; its torn last row is not read). An ``.npz`` path that does
    not exist is read from its stream (:func:`stream_path`) if that exists.

    Raises
    ------
    FileNotFoundError
        Neither the file nor its stream exists.
    ValueError
        The file is neither an ``.npz`` nor a record stream.
    """
    path = Path(path)
    if not path.exists() and stream_path(path).exists():
        path = stream_path(path)
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        with np.load(path) as data:
            out = {key: data[key] for key in data.files}
        out["complete"] = np.array(True)
        return out
    raw = path.read_bytes()
    (length,) = struct.unpack_from("<I", raw, len(MAGIC))
    start = len(MAGIC) + 4 + length
    try:
        header = json.loads(raw[len(MAGIC) + 4:start])
        n, system_ids, dt_s = int(header["n"]), header["system_ids"], float(header["dt_s"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: a record stream with a damaged header ({exc})") from None
    dtype = _row_dtype(n)
    k = (len(raw) - start) // dtype.itemsize
    rows = np.frombuffer(raw, dtype=dtype, count=k, offset=start)
    return {"t": rows["t"].copy(), "x": rows["x"].copy(), "u": rows["u"].copy(),
            "on_ground": rows["on_ground"].astype(bool), "system_ids": np.array(system_ids),
            "dt_s": np.array(dt_s), "complete": np.array(False)}


class Recorder:
    """Recorded samples in growing chunks: ``t (K,)``, ``x (K, N, 12)``, ``u (K, N, 4)``, ``on_ground (K, N)``.

    ``stream``: also append every sample to this :class:`RecordStream` (None: memory only).
    """

    def __init__(self, n: int, chunk: int = 4096, stream: RecordStream | None = None) -> None:
        self.n = n
        self.chunk = chunk
        self.stream = stream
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
        if self.stream is not None:
            self.stream.add(t, x, u, on_ground)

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
    """Write a recording (:meth:`Recorder.recording`) to an ``.npz`` file (``world_record.npz``).

    Written to a temporary file and renamed, so a kill in mid-write leaves the stream, not a
    torn ``.npz``; then the stream of ``path`` (:func:`stream_path`), if any, is removed.
    """
    path = Path(path)
    part = path.with_name(path.name + ".part")
    with open(part, "wb") as f:
        np.savez(f, **recording)
    os.replace(part, path)
    stream = stream_path(path)
    if stream.exists() and stream != path:
        stream.unlink()
