"""The world's streamed record of true states (sitl.world_record): what a kill leaves is
readable, covers all but the last simulated second, and a clean exit's .npz reads as before."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcs_tools.sim.world_record import load_world_record, record_exists, record_kept
from sitl.world_record import MAGIC, Recorder, RecordStream, read_record, save_npz, stream_path

DT = 0.002
N = 3


def _sample(k: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(k)
    return k * DT, rng.normal(size=(N, 12)), rng.normal(size=(N, 4)), rng.random(N) < 0.5


def _record(path: Path, samples: int) -> Recorder:
    rec = Recorder(N, chunk=7, stream=RecordStream(stream_path(path), [1, 2, 3], DT))
    for k in range(samples):
        rec.add(*_sample(k))
    return rec


def test_the_stream_of_a_record_sits_next_to_its_npz() -> None:
    assert stream_path(Path("/run/world_record.npz")) == Path("/run/world_record.stream")


@pytest.mark.parametrize("samples", [1, 499, 500, 501, 1234, 2000])
def test_a_kill_at_any_sample_leaves_every_sample_but_those_of_the_last_simulated_second(
        tmp_path: Path, samples: int) -> None:
    path = tmp_path / "world_record.npz"
    rec = _record(path, samples)  # not closed: the file holds only what was flushed, as after SIGKILL
    data = read_record(path)
    t_now = (samples - 1) * DT
    kept = len(data["t"])
    assert 1 <= kept <= samples
    assert data["t"][-1] >= t_now - 1.0
    assert not bool(data["complete"])
    want = rec.arrays()
    for key in ("t", "x", "u", "on_ground"):
        assert np.array_equal(data[key], want[key][:kept]), key
    assert data["on_ground"].dtype == bool
    assert list(data["system_ids"]) == [1, 2, 3] and float(data["dt_s"]) == DT
    rec.stream.close()


def test_a_torn_last_row_is_not_read(tmp_path: Path) -> None:
    path = tmp_path / "world_record.npz"
    rec = _record(path, 10)
    rec.stream.close()
    stream = stream_path(path)
    whole = stream.read_bytes()
    stream.write_bytes(whole[:-5])
    data = read_record(path)
    assert len(data["t"]) == 9
    assert np.array_equal(data["x"], rec.arrays()["x"][:9])


def test_a_clean_exit_writes_the_npz_bit_for_bit_and_removes_the_stream(tmp_path: Path) -> None:
    path = tmp_path / "world_record.npz"
    rec = _record(path, 1234)
    rec.stream.close()
    streamed = read_record(stream_path(path))
    recording = rec.recording([1, 2, 3], DT)
    save_npz(path, recording)
    assert not stream_path(path).exists()
    with np.load(path) as npz:  # the file the readers of today's runs read
        assert sorted(npz.files) == ["dt_s", "on_ground", "system_ids", "t", "u", "x"]
        for key in npz.files:
            assert npz[key].dtype == recording[key].dtype and np.array_equal(npz[key], recording[key]), key
    data = read_record(path)
    assert bool(data["complete"])
    for key in ("t", "x", "u", "on_ground", "system_ids", "dt_s"):
        assert np.array_equal(data[key], streamed[key]), key
        assert data[key].tobytes() == streamed[key].tobytes(), key


def test_the_report_says_how_much_a_record_kept(tmp_path: Path) -> None:
    path = tmp_path / "world_record.npz"
    assert not record_exists(path)
    rec = _record(path, 1000)
    assert record_exists(path)
    kept = record_kept(load_world_record(path))
    assert kept["complete"] is False and kept["samples"] >= 500 and kept["kept_s"] >= 999 * DT - 1.0
    rec.stream.close()
    save_npz(path, rec.recording([1, 2, 3], DT))
    assert record_kept(load_world_record(path)) == {"complete": True, "samples": 1000, "kept_s": 999 * DT}


def test_a_file_that_is_no_record_is_refused_with_its_name(tmp_path: Path) -> None:
    path = tmp_path / "world_record.stream"
    path.write_bytes(MAGIC + b"\x05\x00\x00\x00{bad}")
    with pytest.raises(ValueError, match=r"world_record\.stream: a record stream with a damaged header"):
        read_record(path)
