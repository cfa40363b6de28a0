"""The campaign report's box plots name each group by what sets it apart.

Seen: the evidence campaign pins 13 controller fields, the same in every group, and each plot label
carried all of them; matplotlib could not lay the figure out ("Tight layout not applied").
"""

from __future__ import annotations

import pytest

from gcs_tools.sim.campaign_report import common_gains, gain_items, group_label

pytestmark = pytest.mark.unit

PINNED = "filter_scale_max=4.0, outer_nftsm.k2=1.072"


@pytest.mark.parametrize(("gains", "items"), [
    ("", []),
    ("outer_nftsm.k2=0.8", ["outer_nftsm.k2=0.8"]),
    ("filter_L=[100.0, 100.0, 50.0], outer_nftsm.k2=0.8", ["filter_L=[100.0, 100.0, 50.0]", "outer_nftsm.k2=0.8"]),
])
def test_a_gains_label_splits_into_its_items_and_a_list_keeps_its_commas(gains, items):
    assert gain_items(gains) == items


def test_labels_leave_out_the_gains_every_group_shares_and_keep_the_ones_that_differ():
    summary = [{"scenario": "paper", "controller": "fmnndo", "gains": f"{PINNED}, outer_observer.adapt_leak=10.0"},
               {"scenario": "paper", "controller": "fmnndo", "gains": f"{PINNED}, outer_observer.adapt_leak=20.0"},
               {"scenario": "paper", "controller": "pid", "gains": f"{PINNED}, outer_observer.adapt_leak=10.0"}]
    common = common_gains(summary)
    assert common == frozenset({"filter_scale_max=4.0", "outer_nftsm.k2=1.072"})
    assert [group_label(g, common) for g in summary] == [
        "paper/fmnndo [outer_observer.adapt_leak=10.0]", "paper/fmnndo [outer_observer.adapt_leak=20.0]",
        "paper/pid [outer_observer.adapt_leak=10.0]"]


def test_one_configuration_in_every_group_gives_labels_without_gains():
    summary = [{"scenario": s, "controller": "fmnndo", "gains": PINNED} for s in ("paper", "gusty")]
    assert [group_label(g, common_gains(summary)) for g in summary] == ["paper/fmnndo", "gusty/fmnndo"]


def test_a_single_group_keeps_its_whole_label():
    summary = [{"scenario": "paper", "controller": "fmnndo", "gains": PINNED}]
    assert group_label(summary[0], common_gains(summary)) == f"paper/fmnndo [{PINNED}]"
