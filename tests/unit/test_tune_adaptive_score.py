"""The objective of bench/tune_adaptive.py: the smaller of the two relative margins of issue 25's targets."""

from __future__ import annotations

import importlib.util

import pytest

from tests.support import ROOT

pytestmark = pytest.mark.unit

_spec = importlib.util.spec_from_file_location("tune_adaptive", ROOT / "bench" / "tune_adaptive.py")
tune = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tune)


def _paper(a: float, err: float = 3e-4, inside: bool = True) -> dict:
    return {"metrics": {"chattering_a_rad": a, "formation_error_max_after_15s_m": err, "inputs_within_limits": inside}}


def _gusty(seed: int, rms: float) -> dict:
    return {"seed": seed, "metrics": {"formation_error_rms_after_15s_m": rms}}


PID = {1: 0.05, 2: 0.05, 3: 0.05}


@pytest.mark.parametrize(("paper", "gusty_rms", "objective"), [
    ([_paper(0.008), _paper(0.009)], (0.02, 0.02, 0.02), pytest.approx(0.1)),  # worst a: 10 % < ratio 2.5: 25 %
    ([_paper(0.008)], (0.01, 0.02, 0.04), pytest.approx(0.2)),  # ratios 5, 2.5, 1.25: median 2.5 (25 %) > a's 20 %
    ([_paper(0.0095)], (0.05, 0.05, 0.05), pytest.approx(-0.5)),  # ratio 1: the gusty margin rules
    ([_paper(0.008), _paper(0.008, err=2e-3)], (0.01, 0.01, 0.01), -1.0),  # a paper run over 1e-3 m
    ([_paper(0.008, inside=False)], (0.01, 0.01, 0.01), -1.0),  # inputs out of limits
])
def test_the_objective_is_the_smaller_margin_and_a_failed_paper_run_scores_minus_one(paper, gusty_rms, objective):
    gusty = [_gusty(seed, rms) for seed, rms in zip(PID, gusty_rms, strict=True)]
    assert tune.score(paper, gusty, PID)["objective"] == objective


def test_the_figures_name_the_worst_chattering_and_the_median_and_smallest_ratio():
    figures = tune.score([_paper(0.008), _paper(0.0099)], [_gusty(1, 0.025), _gusty(2, 0.01), _gusty(3, 0.05)], PID)
    assert figures["paper_worst_a_rad"] == 0.0099
    assert figures["gusty_median_ratio"] == pytest.approx(2.0)
    assert figures["gusty_smallest_ratio"] == pytest.approx(1.0)
