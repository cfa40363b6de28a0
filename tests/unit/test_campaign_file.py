"""Campaign files: expansion into runs, validation errors naming field and line, stable run ids."""

from __future__ import annotations

import pytest

from gcs_tools.sim.campaign_file import RunSpec, apply_gains, load_campaign, parse_campaign, scenario_for
from heliform.config import ConfigError, Table
from tests.support import ROOT

TINY = ROOT / "tests" / "data" / "tiny_campaign.toml"

BASE = """[campaign]
name = "t"
scenarios = ["paper"]
controllers = ["fmnndo", "pid"]
seeds = [1, 2, 3]
"""


def parse(text: str):
    return parse_campaign(Table.from_text(text, source="c.toml"))


def test_expansion_is_the_product_in_a_fixed_order():
    c = parse(BASE + '[gains]\n"outer_nftsm.k2" = [0.8, 1.0]\n')
    assert len(c.runs) == 2 * 2 * 3
    assert [(r.controller, r.gains["outer_nftsm.k2"], r.seed) for r in c.runs[:4]] == [
        ("fmnndo", 0.8, 1), ("fmnndo", 0.8, 2), ("fmnndo", 0.8, 3), ("fmnndo", 1.0, 1)]
    assert len({r.run_id for r in c.runs}) == len(c.runs)


def test_run_ids_are_stable_and_hash_the_row():
    a, b = load_campaign(TINY), load_campaign(TINY)
    assert [r.run_id for r in a.runs] == [r.run_id for r in b.runs]
    assert a.runs[0].run_id == "bc50282ce9024da5"  # pinned: a change of the hash breaks resume
    row = a.runs[0].to_row()
    assert RunSpec.from_row(row) == a.runs[0] and row["run_id"] == a.runs[0].run_id


def test_draws_are_shared_by_controllers_and_differ_by_seed():
    c = parse(BASE + "[sample.uncertainty]\nmass = [0.0, 0.2]\n[sample.disturbance.paper_gust]\nfirst_index = [1, 4]\n")
    by = {(r.controller, r.seed): r.sample for r in c.runs}
    assert by[("fmnndo", 1)] == by[("pid", 1)] != by[("fmnndo", 2)]
    assert all(0.0 <= s["uncertainty.mass"] <= 0.2 and s["disturbance.paper_gust.first_index"] in (1, 2, 3, 4)
               for s in by.values())


def test_samples_rewrite_the_scenario_before_it_is_parsed():
    c = parse(BASE + "[sample.uncertainty]\nmass = [0.3, 0.3]\n[sample.initial]\nbase_m = [2.0, 2.0]\n")
    s = scenario_for(c.runs[0])
    nominal = s.nominal.mass_kg if hasattr(s.nominal, "mass_kg") else None
    if nominal is not None:
        assert s.true_airframe.mass_kg == pytest.approx(1.3 * nominal)
    assert s.initial_offsets_ned_m[0, 0] == pytest.approx(2.0)


def test_gains_replace_nested_controller_fields():
    from gcs_tools.sim.inprocess import controller_config

    c = parse(BASE + '[gains]\n"outer_nftsm.k2" = [0.5]\nfilter_L = [[90, 90, 90]]\n')
    spec = c.runs[0]
    config = apply_gains(controller_config(scenario_for(spec), "fmnndo"), spec.gains)
    assert config.outer_nftsm.k2 == 0.5 and config.filter_L == (90.0, 90.0, 90.0)


@pytest.mark.parametrize(("extra", "field", "line"), [
    ("[sample.uncertainty]\nmas = [0.0, 0.1]\n", "sample.uncertainty.mas", 8),
    ("[sample.uncertainty]\nmass = [0.2, 0.1]\n", "sample.uncertainty.mass", 8),
    ("[sample.disturbance.paper_gust]\nfirst_index = [1.0, 2.5]\n", "sample.disturbance.paper_gust.first_index", 8),
    ('[gains]\n"outer_nftsm.kk" = [1.0]\n', "gains.outer_nftsm.kk", 8),
    ('[gains]\n"outer_nftsm.k2" = [-1.0]\n', "gains.outer_nftsm.k2", 8),
    ("[gains]\nfilter_L = [[1.0, 2.0]]\n", "gains.filter_L", 8),
])
def test_a_bad_field_is_named_with_its_line(extra, field, line):
    with pytest.raises(ConfigError) as info:
        parse(BASE + "\n" + extra)
    assert info.value.field == field and info.value.line == line and info.value.source == "c.toml"


@pytest.mark.parametrize(("line_text", "field"), [
    ('controllers = ["fmnndo", "lqr"]', "campaign.controllers"),
    ("seeds = [1, 1]", "campaign.seeds"),
    ('scenarios = ["nope"]', "campaign.scenarios"),
    ("colour = 1", "campaign.colour"),
])
def test_campaign_table_errors(line_text, field):
    key = line_text.split(" ")[0]
    lines = [line for line in BASE.splitlines() if not line.startswith(key + " ")]
    lines.insert(2, line_text)
    with pytest.raises(ConfigError) as info:
        parse("\n".join(lines) + "\n")
    assert info.value.field == field and info.value.line == 3


def test_the_evidence_campaign_flies_one_adaptive_configuration_on_all_three_scenarios():
    from gcs_tools.sim.inprocess import controller_config

    c = load_campaign("evidence")
    assert len(c.runs) == 3 * 4 * 100
    assert {r.scenario for r in c.runs} == {"paper", "turbulence", "gusty"}
    configs = {}
    for r in c.runs:
        if r.seed == 1:  # the configuration does not depend on the seed
            configs[(r.scenario, r.controller)] = apply_gains(controller_config(scenario_for(r), r.controller),
                                                              r.gains)
    for controller in ("fmnndo", "pid", "no-nn", "no-observer"):
        paper = configs[("paper", controller)]
        assert configs[("turbulence", controller)] == paper == configs[("gusty", controller)]
    method = configs[("paper", "fmnndo")]
    assert method.outer_observer.adaptive and method.filter_follows_gain
    assert (method.outer_observer.k1, method.outer_observer.k2, method.outer_observer.adapt_max) == (1.34, 1.0, 12.1)
    assert method.filter_L == (50.0, 50.0, 50.0) and method.filter_scale_max == 3.85
