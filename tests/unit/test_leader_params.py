"""The virtual leader's parameters (fcs.params.LeaderParamStore): the list, the checks, the file they persist in."""

from __future__ import annotations

import json

import pytest

from fcs.envelope import Envelope
from fcs.params import LeaderParamStore, ParamError


def test_the_leader_lists_its_speed_and_envelope_with_their_defaults() -> None:
    store = LeaderParamStore(None)
    assert {n: store.value(n) for n in store.names()} == {
        "LDR_SPEED": 1.0, "GF_ALT_MIN": 1.0, "GF_ALT_MAX": 120.0, "GF_MAX_HOR_DIST": 1000.0}
    assert Envelope.from_params(store.service) == Envelope(1.0, 120.0, 1000.0, 0.5)


@pytest.mark.parametrize(("name", "value", "words"), [
    ("LDR_SPEED", 0.0, "LDR_SPEED = 0 outside [0.1, 20]"),
    ("LDR_SPEED", float("nan"), "must be finite"),
    ("GF_ALT_MIN", 150.0, "outside [0, 100]"),
    ("GF_ALT_MAX", 1.0, "GF_ALT_MIN must stay below GF_ALT_MAX"),
    ("CTRL_VARIANT", 1.0, "unknown parameter"),
])
def test_a_bad_leader_parameter_is_refused_naming_why_and_nothing_changes(tmp_path, name, value, words) -> None:
    store = LeaderParamStore(tmp_path / "leader_100.json")
    with pytest.raises(ParamError, match=words.replace("[", r"\[")):
        store.set(name, value)
    assert store.changed == {} and not (tmp_path / "leader_100.json").exists()


def test_a_leader_parameter_set_persists_and_a_bad_file_value_keeps_its_default(tmp_path) -> None:
    path = tmp_path / "leader_100.json"
    assert LeaderParamStore(path).set("LDR_SPEED", 2.5) == 2.5
    assert LeaderParamStore(path).value("LDR_SPEED") == 2.5
    path.write_text(json.dumps({"LDR_SPEED": 99.0, "GF_ALT_MAX": 50.0}))
    store = LeaderParamStore(path)
    assert (store.value("LDR_SPEED"), store.value("GF_ALT_MAX")) == (1.0, 50.0)
    assert store.warnings == [f"parameter file {path}: LDR_SPEED refused (LDR_SPEED = 99 outside [0.1, 20]): "
                              "default kept"]
