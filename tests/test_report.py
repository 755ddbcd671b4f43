"""The results report: aggregation over seeds, the paper's ordering in words, the Table 2 layout."""

from __future__ import annotations

import math

import pytest

from gcpo.pipeline.report import PAPER_TABLE2_NMR, aggregate, mean_std, ordering_checks, results_table


def _rows(method, nmr, seeds=(0, 1), demos=0):
    return [
        dict(method=method, demos=demos, seed=s, success_rate_nmr=v, success_rate_mr=min(1.0, v + 0.1),
             mean_length=200.0 + s, mean_smoothness=0.5)  # fmt: skip
        for s, v in zip(seeds, nmr)
    ]


def test_mean_std_skips_missing_values():
    assert mean_std([1.0, 3.0, None]) == (2.0, 1.0)
    m, s = mean_std([])
    assert math.isnan(m) and math.isnan(s)


def test_aggregate_is_percent_mean_and_population_std_over_seeds():
    agg = aggregate(_rows("bc", [0.30, 0.32]))
    m, s = agg[("bc", 0)]["success_rate_nmr"]
    assert m == pytest.approx(31.0) and s == pytest.approx(1.0)
    assert agg[("bc", 0)]["mean_length"] == (200.5, 0.5)
    assert agg[("bc", 0)]["n_seeds"][0] == 2


def test_ordering_checks_state_each_claim_and_refuse_to_rank_within_the_spread():
    rows = (_rows("bc", [0.30, 0.30]) + _rows("gcpo", [0.44, 0.48]) + _rows("gcpo_no_curriculum", [0.45, 0.46])
            + _rows("gcpo_no_pretrain", [0.0, 0.01]) + _rows("sac_her_mega", [0.05, 0.07]))  # fmt: skip
    lines = ordering_checks(aggregate(rows))
    text = "\n".join(lines)
    assert "GCPO above BC by >= 10 points: holds (+16.00 points)" in text
    assert "GCPO w/o curriculum above BC by >= 10 points: holds (+15.50 points)" in text
    assert "BC above SAC+HER+MEGA: holds" in text
    assert "GCPO w/o pre-training near zero (< 5 %): holds" in text
    assert "not ranked" in text  # 0.5 points apart, spread 2 points

    rows = _rows("bc", [0.30, 0.30]) + _rows("gcpo", [0.35, 0.35]) + _rows("gcpo_no_curriculum", [0.50, 0.50])
    text = "\n".join(ordering_checks(aggregate(rows)))
    assert "GCPO above BC by >= 10 points: does not hold (+5.00 points)" in text
    assert "GCPO w/o curriculum ranks higher, by 15.00 points" in text


def test_results_table_has_the_papers_numbers_beside_ours():
    rows = _rows("bc", [0.30, 0.32]) + _rows("gcpo", [0.44, 0.48])
    table = results_table(aggregate(rows))
    bc_line = next(line for line in table.splitlines() if "| BC |" in line)
    assert "31.00 ± 1.00" in bc_line and "17.08 ± 0.57" in bc_line
    assert table.splitlines()[0].startswith("| demonstrations | method |")
    assert set(PAPER_TABLE2_NMR) == {"sac_her_mega", "bc", "gcpo_no_pretrain", "gcpo_no_curriculum", "gcpo"}
