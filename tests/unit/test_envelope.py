"""The safety envelope (fcs.envelope), its formation rules, the checked parameter file and the run's safety
figures: what is refused, what is clamped, what falls back to its default."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fcs.envelope import Envelope
from fcs.formation_change import MAX_TRANSITION_S, FormationRefusedError
from fcs.params import ParamStore
from heliform.controller_config import controller_tree
from heliform.mavlink import heliform_dialect as mavlink
from heliform.param_table import default_values
from tests.unit.test_formation_change import NOW, requests_with

M = mavlink
ENVELOPE = Envelope()


@pytest.mark.parametrize(("p", "limit"), [
    ([0.0, 0.0, 5.0], "GF_ALT_MIN"),  # underground
    ([0.0, 0.0, -0.5], "GF_ALT_MIN"),
    ([0.0, 0.0, -200.0], "GF_ALT_MAX"),
    ([900.0, 900.0, -10.0], "GF_MAX_HOR_DIST"),
    ([math.nan, 0.0, -10.0], "not finite"),
])
def test_a_position_outside_the_envelope_is_refused_naming_the_limit(p, limit) -> None:
    assert limit in ENVELOPE.refusal(np.array(p))


def test_a_position_inside_the_envelope_is_accepted_and_clamped_to_itself() -> None:
    p = np.array([3.0, -4.0, -10.0])
    assert ENVELOPE.refusal(p) is None
    assert np.array_equal(ENVELOPE.clamp(p), p)


def test_the_clamp_lifts_to_the_floor_and_pulls_inside_the_fence() -> None:
    assert ENVELOPE.clamp(np.array([0.0, 0.0, 5.0]))[2] == -ENVELOPE.alt_min_m
    assert ENVELOPE.clamp(np.array([0.0, 0.0, 5.0]), floor=False)[2] == 0.0
    assert np.hypot(*ENVELOPE.clamp(np.array([3000.0, 4000.0, -10.0]))[0:2]) == pytest.approx(1000.0)


def test_a_neighbour_closer_than_the_minimum_separation_is_found_and_never_heard_ones_ignored() -> None:
    others = np.array([[math.nan] * 3, [0.5, 0.0, -10.0], [5.0, 0.0, -10.0]])
    row, distance = ENVELOPE.too_close(np.array([0.0, 0.0, -10.0]), others)
    assert (row, distance) == (1, pytest.approx(0.5))
    assert ENVELOPE.too_close(np.array([0.0, 0.0, -10.0]), others[[0, 2]]) is None


def _commit(r, activation_us, slot_check=None):
    return r.commit(1, 4, 100, activation_us, 5.0, NOW, 0, slot_check)


def test_an_activation_time_far_in_the_future_is_refused_and_leaves_nothing_pending() -> None:
    r = requests_with()
    with pytest.raises(FormationRefusedError) as caught:
        _commit(r, 2**64 - 1)
    assert caught.value.reason == M.HELIFORM_FORMATION_REASON_ACTIVATION_TOO_LATE
    assert r.pending is None
    assert _commit(r, NOW + round(MAX_TRANSITION_S * 1e6)) is r.pending  # the longest lead is fine


def test_a_slot_below_the_floor_is_refused_naming_its_vehicle() -> None:
    leader = np.array([0.0, 0.0, -10.0])

    def check(slots):
        bad = [i + 1 for i, s in enumerate(slots) if ENVELOPE.refusal(leader + s)]
        return (bad, "below GF_ALT_MIN") if bad else None

    r = requests_with(slots=[[2.0, 2.0, 0.0], [2.0, -2.0, 900.0], [-2.0, -2.0, 0.0], [-2.0, 2.0, 0.0]])
    with pytest.raises(FormationRefusedError) as caught:
        _commit(r, NOW + 1_000_000, check)
    assert caught.value.reason == M.HELIFORM_FORMATION_REASON_OUTSIDE_ENVELOPE
    assert caught.value.detail == 0b10 and "vehicle 2" in str(caught.value)


@pytest.mark.parametrize(("text", "bad"), [
    ('{"TKO_ALT_M": NaN}', "TKO_ALT_M"),
    ('{"TKO_ALT_M": Infinity}', "TKO_ALT_M"),
    ('{"LND_SPEED": 1e9}', "LND_SPEED"),
    ('{"GCS_FS_ACT": 9}', "GCS_FS_ACT"),
    ('{"CTRL_VARIANT": 7}', "CTRL_VARIANT"),
    ('{"CTRL_VARIANT": 0.5}', "CTRL_VARIANT"),
    ('{"CTRL_VARIANT": "pid"}', "CTRL_VARIANT"),
    ('{"NO_SUCH_PARAM": 1}', "NO_SUCH_PARAM"),
    ('{"ON_G2": 4.0}', "ON_G2"),
    ('{"TKO_ALT_M": 5', "unreadable"),  # torn JSON
    ('[1, 2]', "not a table"),
])
def test_a_corrupted_parameter_file_starts_with_defaults_and_a_warning_naming_the_parameter_and_file(
        tmp_path, text, bad) -> None:
    path = tmp_path / "vehicle_1.json"
    path.write_text(text, encoding="utf-8")
    store = ParamStore(controller_tree(None), path)
    assert {name: store.value(name) for name in store.names()} == default_values()
    assert store.warnings and bad in store.warnings[0] and str(path) in store.warnings[0]


def test_a_parameter_file_with_bytes_that_are_not_utf8_starts_with_defaults(tmp_path) -> None:
    path = tmp_path / "vehicle_1.json"
    path.write_bytes(b'{"TKO_ALT_M": 5.0, "\xff\xfe": 1}')
    store = ParamStore(controller_tree(None), path)
    assert store.value("TKO_ALT_M") == 10.0 and "unreadable" in store.warnings[0]


def test_good_values_of_a_file_load_beside_a_bad_one_and_read_back_equal_to_what_was_set(tmp_path) -> None:
    path = tmp_path / "vehicle_1.json"
    store = ParamStore(controller_tree(None), path)
    store.set("TKO_ALT_M", 7.25, armed=False)
    store.set("GF_ALT_MIN", 2.5, armed=False)
    data = json.loads(path.read_text())
    data["GCS_FS_ACT"] = 9
    path.write_text(json.dumps(data))
    again = ParamStore(controller_tree(None), path)
    assert (again.value("TKO_ALT_M"), again.value("GF_ALT_MIN"), again.value("GCS_FS_ACT")) == (7.25, 2.5, 0.0)
    assert len(again.warnings) == 1


def test_the_safety_figures_come_from_the_true_states() -> None:
    from types import SimpleNamespace

    from gcs_tools.sim.metrics import safety_metrics

    x = np.zeros((4, 2, 12))
    x[:, 0, 0:3] = [0.0, 0.0, -10.0]
    x[:, 1, 0:3] = [[3.0, 0.0, -10.0], [1.5, 0.0, -10.0], [0.0, 0.0, -130.0], [3.0, 0.0, -10.0]]
    figures = safety_metrics(SimpleNamespace(x=x))
    assert figures == {"min_separation_m": 1.5, "envelope_breaches": 1}
