"""The parameter protocol's store: every gain and rate, validated, persisted atomically."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fcs.params import PARAMS, ParamError, ParamStore
from heliform.controller_config import controller_tree


def store(tmp_path: Path) -> ParamStore:
    return ParamStore(controller_tree(), tmp_path / "vehicle_1.json")


def test_every_parameter_id_fits_mavlink_and_reads_its_reference_value(tmp_path: Path) -> None:
    s = store(tmp_path)
    assert len(PARAMS) == len(set(s.names())) >= 40
    assert all(len(name) <= 16 for name in s.names())
    assert s.value("OO_K2") == 1.0
    assert s.value("IN_G2") == pytest.approx(1.15)
    assert s.value("RATE_OUTER_HZ") == 200.0
    assert s.value("FLT_L_PITCH") == 50.0
    assert s.value("TKO_ALT_M") == 10.0


def test_a_change_reaches_the_controller_config_and_survives_a_restart(tmp_path: Path) -> None:
    s = store(tmp_path)
    assert s.set("OO_K2", 6.0, armed=False) == 6.0
    assert s.config.outer_observer.k2 == 6.0
    again = store(tmp_path)
    assert again.value("OO_K2") == 6.0 and again.config.outer_observer.k2 == 6.0
    assert json.loads((tmp_path / "vehicle_1.json").read_text()) == {"OO_K2": 6.0}


@pytest.mark.parametrize(
    ("name", "value", "armed", "reason"),
    [
        ("OO_K2", -1.0, False, "outside"),
        ("IN_G2", 2.5, False, "outside"),
        ("ON_G1", 1.2, False, "gamma1"),          # in range, but gamma1 must exceed gamma2 = 1.5
        ("RATE_OUTER_HZ", 250.0, False, "fleet-wide"),
        ("OO_K2", float("nan"), False, "finite"),
        ("OO_K2", 3.0, True, "disarmed"),
        ("CTRL_VARIANT", 1.5, False, "integer"),
        ("NO_SUCH_PARAM", 1.0, False, "unknown"),
    ],
)
def test_an_invalid_change_is_refused_with_a_reason_and_changes_nothing(
    tmp_path: Path, name: str, value: float, armed: bool, reason: str
) -> None:
    s = store(tmp_path)
    before = {n: s.value(n) for n in s.names()}
    with pytest.raises(ParamError, match=reason):
        s.set(name, value, armed=armed)
    assert {n: s.value(n) for n in s.names()} == before
    assert not (tmp_path / "vehicle_1.json").exists()


def test_service_parameters_change_in_flight(tmp_path: Path) -> None:
    s = store(tmp_path)
    assert s.set("TKO_SPEED", 2.0, armed=True) == 2.0
    assert s.service("takeoff_speed_mps") == 2.0


def test_a_broken_parameter_file_keeps_the_defaults_with_a_clear_warning(tmp_path: Path) -> None:
    # (the whole table of corruptions: tests/unit/test_envelope.py)
    for text, says in (('{"OO_K2": "fast"}', "is not a number"), ('{"XX": 1}', "unknown parameter")):
        (tmp_path / "vehicle_1.json").write_text(text)
        s = store(tmp_path)
        assert s.value("OO_K2") == store(tmp_path / "fresh").value("OO_K2")
        assert len(s.warnings) == 1 and says in s.warnings[0] and "vehicle_1.json" in s.warnings[0]


_WRITER = """
import sys
from pathlib import Path
from heliform.controller_config import controller_tree
from fcs.params import ParamStore
store = ParamStore(controller_tree(), Path(sys.argv[1]))
print("ready", flush=True)
k = 0
while True:  # every write a new value, until killed
    k += 1
    store.set("TKO_ALT_M", 5.0 + k % 1000 / 100.0, armed=False)
    store.set("OO_K2", 1.0 + k % 1000 / 1000.0, armed=False)
"""


def test_a_process_killed_mid_write_leaves_a_parameter_file_that_loads_with_whole_values(tmp_path: Path) -> None:
    import random
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "vehicle_1.json"
    rng = random.Random(7)
    seen_values = set()
    for _ in range(12):
        writer = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
        assert writer.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.05, 0.3))  # hundreds of writes, then SIGKILL at any instant
        writer.send_signal(signal.SIGKILL)
        writer.wait(10)
        writer.stdout.close()
        again = ParamStore(controller_tree(), path)  # loads: the old file or the new, never half
        assert not list(tmp_path.glob(".*.tmp")), "the interrupted write's temporary file is left"
        alt, k2 = again.value("TKO_ALT_M"), again.value("OO_K2")
        assert 5.0 <= alt < 15.0 and abs(alt * 100 - round(alt * 100)) < 1e-6
        assert 1.0 <= k2 < 2.0
        seen_values.add(alt)
    assert len(seen_values) >= 6  # the kills landed at different writes
