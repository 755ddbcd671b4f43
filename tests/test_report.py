"""The results report: aggregation over seeds, the paper's ordering in words, the Table 2 layout,
and the ablation tables filled from the experiments file."""

from __future__ import annotations

import json
import math

import pytest

from gcpo.files import InputError
from gcpo.pipeline.ablations import (
    Run,
    ablation_sections,
    budget_curve,
    budget_section,
    demonstrator_section,
    experiment_runs,
    fills,
    find_run,
    flatten,
    seed_stat,
    workspace_run,
)
from gcpo.pipeline.report import (
    METHOD_LABELS,
    PAPER_TABLE2_NMR,
    aggregate,
    mean_std,
    ordering_checks,
    results_table,
)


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


def test_the_demonstrator_is_the_first_row_named_by_its_pid():
    rows = _rows("demonstrator", [0.99], seeds=(0,)) + _rows("bc", [0.30, 0.32]) + _rows("gcpo", [0.44, 0.48])
    agg = aggregate(rows)
    table = results_table(agg).splitlines()
    assert table[2].startswith("| D_E^0 | Demonstrator | 99.00 ± 0.00 |") and table[2].endswith("| 1 |")
    assert "| – |" in table[2]  # not in the paper's Table 2
    assert results_table(agg, demonstrator="energy").splitlines()[2].startswith("| D_E^0 | PID demonstrator (energy) |")


# ---------------------------------------------------------------------------- the ablation tables

_BASE_PARAMS = {
    "refine_demos": {"iterations": 1, "n_workers": 0},
    "pretrain_bc": {"demos": 1, "fraction": 1.0, "count": 0, "goals": {"v": None, "mu": None, "chi": None}},
    "train_gcpo": {"curriculum": {"sampler": "mega", "n_eval_goals": 32, "kappa": 0.9}},
}


def _eval(nmr_per_seed):
    return {"per_seed": {str(i): {"success_rate_nmr": v, "mean_length": 150.0} for i, v in enumerate(nmr_per_seed)}}


def _run(name, changes, metrics):
    params = flatten(_BASE_PARAMS)
    params.update(changes)
    return Run(name=name, params=params, changed=dict(changes), metrics=metrics)


def test_a_run_fills_a_cell_when_it_changed_only_the_cells_keys_or_free_ones():
    r = _run("lv", {"pretrain_bc.demos": 0, "refine_demos.iterations": 3, "compute.env_workers": 2}, {})
    assert fills(r, {"pretrain_bc.demos": 0})  # iterations and compute are free
    assert not fills(r, {"pretrain_bc.demos": 2})
    assert fills(_run("c", {"pretrain_bc.demos": 0, "train_gcpo.checkpoints": [800000]}, {}), {"pretrain_bc.demos": 0})
    r2 = _run("k", {"pretrain_bc.demos": 0, "train_gcpo.curriculum.kappa": 0.99}, {})
    assert not fills(r2, {"pretrain_bc.demos": 0})  # kappa changed too: not this cell
    assert fills(r2, {"pretrain_bc.demos": 0, "train_gcpo.curriculum.kappa": 0.99})
    assert fills(_run("i", {"pretrain_bc.fraction": 1}, {}), {"pretrain_bc.fraction": 1.0})  # 1 == 1.0
    assert find_run([r, r2], {"pretrain_bc.demos": 0}, "metrics/evaluate/bc.json") is None  # no such metrics


def test_seed_stat_is_percent_mean_and_population_std():
    r = _run("x", {}, {"metrics/evaluate/gcpo.json": _eval([0.5, 0.6])})
    m, s, n = seed_stat(r, "gcpo")
    assert (round(m, 6), round(s, 6), n) == (55.0, 5.0, 2)
    assert seed_stat(r, "bc") is None


def test_ablation_tables_place_each_run_in_its_cell_and_say_not_run_elsewhere():
    runs = [
        Run(name="this run (params.yaml)", params=flatten(_BASE_PARAMS),
            metrics={"metrics/evaluate/bc.json": _eval([0.38, 0.39]), "metrics/evaluate/gcpo.json": _eval([0.5, 0.54]),
                     "metrics/refine_demos.json": {"d0": {"n_trajectories": 1209, "coverage_pct": 35.9,
                                                          "length_mean": 187.0, "length_std": 99.0}},
                     "metrics/pretrain_bc.json": {"n_demos_used": 1493}}),
        _run("lv-d3", {"pretrain_bc.demos": 3, "refine_demos.iterations": 3},
             {"metrics/evaluate/gcpo.json": _eval([0.6, 0.62]),
              "metrics/refine_demos.json": {f"d{k}": {"n_trajectories": 1000 + k, "coverage_pct": 40.0 + k,
                                                      "length_mean": 180.0, "length_std": 90.0} for k in range(4)}}),
        _run("t3", {"pretrain_bc.demos": 0, "refine_demos.iterations": 3, "train_gcpo.curriculum.n_eval_goals": 96},
             {"metrics/evaluate/gcpo.json": _eval([0.45, 0.47])}),
        _run("t8", {"pretrain_bc.demos": 0, "pretrain_bc.goals.chi": [90, 90]},
             {"metrics/evaluate/bc.json": _eval([0.01, 0.02]), "metrics/pretrain_bc.json": {"n_demos_used": 71}}),
    ]  # fmt: skip
    text = "\n".join(ablation_sections(runs, METHOD_LABELS, PAPER_TABLE2_NMR))
    lines = text.splitlines()
    gcpo_row = next(x for x in lines if x.startswith("| GCPO |"))
    assert gcpo_row == ("| GCPO | not run (45.87 ± 3.09) | 52.00 ± 2.00 (49.12 ± 1.67) | not run (57.45 ± 2.49) "
                        "| 61.00 ± 1.00 (59.90 ± 1.78) |")
    assert "| D_E^0 | 1209 | 10264 | 35.90 | 20.24 | 187.00 ± 99.00 | 281.83 ± 149.48 |" in lines  # the first run's
    assert "| D_E^3 | 1003 | 39835 | 43.00 | 78.55 | 180.00 ± 90.00 | 116.56 ± 47.62 |" in lines
    mega = lines.index("| MEGA: κ \\ N | 32 | 96 | 320 |")
    assert lines[mega + 2] == "| 0.9 | not run (42.58 ± 1.69) | 46.00 ± 1.00 (45.87 ± 3.09) | not run (48.62 ± 2.35) |"
    assert "| D_[chi=90] of D_E^0 | 71 | 1.50 ± 0.50 | 1.18 ± 0.38 | not run | 3.34 ± 0.61 |" in lines
    assert "| D_E^1 | 1493 | 38.50 ± 0.50 | – | 52.00 ± 2.00 | – |" in lines
    assert "Runs: `this run (params.yaml)`, `lv-d3`." in lines


def test_experiment_runs_reads_finished_records_and_names_a_bad_file(tmp_path):
    f = tmp_path / "experiments.json"
    f.write_text(json.dumps({"experiments": [
        {"name": "a", "state": "done", "params": {"x": 1}, "changed": {"x": 1}, "metrics": {}},
        {"name": "b", "state": "failed", "params": {}, "changed": {}, "metrics": {}}]}))  # fmt: skip
    assert [r.name for r in experiment_runs(f)] == ["a"]
    f.write_text(json.dumps({"experiments": [{"name": "a", "params": []}]}))
    with pytest.raises(InputError, match=r"experiments\[0\] is not a record"):
        experiment_runs(f)
    with pytest.raises(InputError, match="does not exist"):
        experiment_runs(tmp_path / "none.json")


def test_workspace_run_reads_the_evaluations_the_sets_and_bc(tmp_path):
    (tmp_path / "evaluate").mkdir()
    (tmp_path / "evaluate" / "bc.json").write_text(json.dumps(_eval([0.3])))
    demos = tmp_path / "demos"
    for sub, n in (("d0", 1209), ("refined/d1", 1493)):
        (demos / sub).mkdir(parents=True)
        (demos / sub / "meta.json").write_text(json.dumps({"summary": {"n_trajectories": n, "coverage_pct": 40.0}}))
    (demos / "refined" / "index.json").write_text(json.dumps({"iterations": 1, "sets": ["d1"]}))
    bc = tmp_path / "bc"
    for seed, n in ((0, 1000), (1, 1002)):
        (bc / f"seed_{seed}").mkdir(parents=True)
        (bc / f"seed_{seed}" / "metrics.json").write_text(json.dumps({"n_demos_used": n}))
    r = workspace_run(_BASE_PARAMS, tmp_path, demos, bc)
    assert sorted(r.metrics) == ["metrics/evaluate/bc.json", "metrics/pretrain_bc.json", "metrics/refine_demos.json"]
    assert r.metrics["metrics/refine_demos.json"]["d1"]["n_trajectories"] == 1493
    assert r.metrics["metrics/pretrain_bc.json"] == {"n_demos_used": 1001.0}
    assert r.params["pretrain_bc.goals.chi"] is None and r.changed == {}
    assert sorted(workspace_run(_BASE_PARAMS, tmp_path).metrics) == ["metrics/evaluate/bc.json"]


# ---------------------------------------------------------------------------- intervals
def test_success_interval_is_a_seeded_bootstrap_over_seeds_and_goals():
    from gcpo.quality import success_interval

    lo, hi = success_interval([0.5, 0.5], [1000, 1000])
    assert lo < 0.5 < hi and hi - lo == pytest.approx(2 * 1.96 * math.sqrt(0.25 / 2000), rel=0.15)  # goals only
    assert success_interval([0.5, 0.5], [1000, 1000]) == (lo, hi)  # seeded
    wide = success_interval([0.4, 0.6], [1000, 1000])
    assert wide[0] < lo and wide[1] > hi  # the seeds' spread widens it
    small = success_interval([0.5, 0.5], [100, 100])
    assert small[1] - small[0] > hi - lo  # fewer goals, wider
    assert success_interval([0.0], [50]) == (0.0, 0.0)
    for bad in (([], []), ([0.5], [10, 10]), ([1.5], [10]), ([0.5], [0])):
        with pytest.raises(ValueError):
            success_interval(*bad)


def test_methods_are_ranked_only_when_their_intervals_separate():
    def rows(method, nmr):
        return [dict(r, n_goals=1000) for r in _rows(method, nmr)]

    close = rows("gcpo", [0.50, 0.52]) + rows("gcpo_no_curriculum", [0.51, 0.52])
    agg = aggregate(close)
    lo, hi = agg[("gcpo", 0)]["ci_nmr"]
    assert lo < 51.0 < hi
    text = "\n".join(ordering_checks(agg))
    assert "their 95 % intervals overlap" in text and "not ranked" in text
    apart = rows("gcpo", [0.60, 0.62]) + rows("gcpo_no_curriculum", [0.50, 0.51])
    text = "\n".join(ordering_checks(aggregate(apart)))
    assert "GCPO ranks higher, by 10.50 points; the 95 % intervals separate" in text
    table = results_table(aggregate(apart))
    assert table.splitlines()[0].split(" | ")[3] == "95 % interval"


def test_ablation_cells_show_the_interval_when_the_goal_counts_are_known():
    ev = {"per_seed": {"0": {"success_rate_nmr": 0.5, "n_goals": 1000}, "1": {"success_rate_nmr": 0.54, "n_goals": 1000}}}
    run = Run(name="this run (params.yaml)", params=flatten(_BASE_PARAMS), metrics={"metrics/evaluate/gcpo.json": ev})
    text = "\n".join(ablation_sections([run], METHOD_LABELS, PAPER_TABLE2_NMR))
    row = next(x for x in text.splitlines() if x.startswith("| GCPO |"))
    assert row.split(" | ")[2].startswith("52.00 ± 2.00 [") and row.split(" | ")[2].endswith("] (49.12 ± 1.67)")


def test_frame_stacking_rows_come_from_runs_that_changed_only_the_stack():
    base = Run(name="this run (params.yaml)", params={**flatten(_BASE_PARAMS), "env.frame_stack": 1},
               metrics={"metrics/evaluate/gcpo.json": _eval([0.5, 0.54])})  # fmt: skip
    stacked = _run("fs4", {"env.frame_stack": 4}, {"metrics/evaluate/gcpo.json": _eval([0.4, 0.42]),
                                                   "metrics/evaluate/sac_her_mega.json": _eval([0.0, 0.01])})  # fmt: skip
    other = _run("fs4-k", {"env.frame_stack": 4, "train_gcpo.curriculum.kappa": 0.99},
                 {"metrics/evaluate/bc.json": _eval([0.3, 0.3])})  # fmt: skip
    lines = "\n".join(ablation_sections([base, stacked, other], METHOD_LABELS, PAPER_TABLE2_NMR)).splitlines()
    assert "| 1 | not run | 52.00 ± 2.00 | not run |" in lines
    assert "| 4 | not run | 41.00 ± 1.00 | 0.50 ± 0.50 |" in lines  # fs4-k changed kappa too: not this row


def _evals(nmr: list[float], length: list[float]) -> dict:
    return {"per_seed": {str(i): {"success_rate_nmr": v, "mean_length": n, "n_goals": 1000}
                         for i, (v, n) in enumerate(zip(nmr, length))}}


def test_gcpo_is_held_against_the_demonstrator_it_learnt_from_on_every_seed():
    def run(name, changes, gcpo_nmr, gcpo_len, pid=(0.99, 127.0)):
        r = _run(name, changes, {"metrics/evaluate/demonstrator.json": _evals([pid[0]], [pid[1]]),
                                 "metrics/evaluate/bc.json": _evals([0.6, 0.58], [130.0, 131.0]),
                                 "metrics/evaluate/gcpo.json": _evals(gcpo_nmr, gcpo_len)})
        r.params["collect_demos.demonstrator"] = changes.get("collect_demos.demonstrator", "classic")
        return r

    energy = {"collect_demos.demonstrator": "energy", "pretrain_bc.demos": 0, "refine_demos.iterations": 0}
    runs = [run("this", {}, [0.52, 0.51], [150.0, 152.0], pid=(0.365, 187.5)),
            run("beats", energy, [0.995, 0.99], [100.0, 101.0]),
            run("one-seed-short", energy, [0.995, 0.98], [100.0, 100.0]),
            run("other-change", dict(energy, **{"train_gcpo.curriculum.kappa": 0.99}), [1.0, 1.0], [90.0, 90.0]),
            run("long", dict(energy, **{"train_gcpo.ppo.total_steps": 10_000_000, "train_gcpo.ppo.kl_coef": 0.001}),
                [0.98, 0.97], [120.0, 125.0]),
            _run("no-pid", energy, {"metrics/evaluate/gcpo.json": _evals([0.5], [150.0])})]
    for r in runs:
        r.params.setdefault("train_gcpo.ppo.total_steps", 1_600_000)
    runs[-1].params["evaluate.n_goals"] = 500  # no run flew its PID on its goals
    text = "\n".join(demonstrator_section(runs))
    rows = [ln for ln in text.splitlines() if ln.startswith("| classic") or ln.startswith("| energy")]
    assert len(rows) == 5, text  # a run with no PID evaluation on its params is not a row
    assert rows[0] == ("| classic | D_E^1 | 1.6M | 36.50 ± 0.00 / 187.5 | 59.00 ± 1.00 / 130.5 | 51.50 ± 0.50 / 151.0 | "
                       "52.0 / 150.0, 51.0 / 152.0 | 0.80, 0.81 | no |")
    assert rows[1].endswith("| 99.5 / 100.0, 99.0 / 101.0 | 0.79, 0.80 | yes |")  # >= 99 % and <= 0.8 x 127 steps
    assert rows[2].endswith("| no |")  # 98 % on one seed: below the PID's 99 %
    assert rows[3].startswith("| energy | D_E^0 | 1.6M, kappa 0.99 | ") and rows[3].endswith("| yes |")  # the curriculum's
    assert rows[4].startswith("| energy | D_E^0 | 10M, kl_coef 0.001 | ") and rows[4].endswith("| no |")
    assert text.endswith("Runs: `this`, `beats`, `one-seed-short`, `other-change`, `long`.")
    odd = run("odd", dict(energy, **{"evaluate.n_goals": 500}), [1.0, 1.0], [90.0, 90.0])  # not GCPO's training
    assert not [ln for ln in demonstrator_section([runs[0], odd]) if ln.startswith("| energy")]
    # a curriculum ablation on this run's demonstrations is the curriculum section's, not a row here
    cur = run("cur", {"train_gcpo.curriculum.sampler": "discern"}, [0.9, 0.9], [120.0, 120.0], pid=(0.365, 187.5))
    cur.params["train_gcpo.ppo.total_steps"] = 1_600_000
    assert not [ln for ln in demonstrator_section([runs[0], cur]) if "discern" in ln]
    assert "| – | – | – | not run |" in "\n".join(demonstrator_section([]))
    # an experiment that did not run GCPO's stages reports this run's file for them: not its row
    copy = run("copy", dict(energy, **{"train_gcpo.ppo.total_steps": 4_000_000}), [0.52, 0.51], [150.0, 152.0])
    copy.metrics["metrics/evaluate/gcpo.json"] = runs[0].metrics["metrics/evaluate/gcpo.json"]
    assert [ln for ln in demonstrator_section([runs[0], copy]) if ln.startswith("| energy")] == []
    # GCPO w/o curriculum, where a run evaluated it, is a row of its own
    both = run("both", energy, [0.90, 0.88], [140.0, 142.0])
    both.metrics["metrics/evaluate/gcpo_no_curriculum.json"] = _evals([0.96, 0.95], [122.0, 128.0])
    both.params["train_gcpo.ppo.total_steps"] = 1_600_000
    rows2 = [ln for ln in demonstrator_section([runs[0], both]) if ln.startswith("| energy")]
    assert len(rows2) == 2 and rows2[1].startswith("| energy | D_E^0 | 1.6M, uniform goals (w/o curriculum) | 99.00 ± 0.00")
    assert rows2[1].endswith("| 96.0 / 122.0, 95.0 / 128.0 | 0.96, 1.01 | no |")
    # two runs on the same params give the same results: one row
    twin = run("twin", energy, [0.90, 0.88], [140.0, 142.0])
    twin.params["train_gcpo.ppo.total_steps"] = 1_600_000
    rows3 = [ln for ln in demonstrator_section([runs[0], both, twin]) if ln.startswith("| energy")]
    assert rows3 == rows2
    # a run that did not fly its PID reads the flight of a run with the same evaluate_demonstrator params
    borrowed = _run("borrowed", dict(energy, **{"train_gcpo.ppo.total_steps": 10_000_000}),
                    {"metrics/evaluate/gcpo.json": _evals([0.997, 0.987], [124.0, 127.0])})  # fmt: skip
    borrowed.metrics["metrics/evaluate/demonstrator.json"] = runs[0].metrics["metrics/evaluate/demonstrator.json"]
    borrowed.metrics["metrics/evaluate/bc.json"] = runs[0].metrics["metrics/evaluate/bc.json"]  # baseline copies
    text4 = "\n".join(demonstrator_section([runs[0], runs[1], borrowed]))
    (row4,) = [ln for ln in text4.splitlines() if ln.startswith("| energy | D_E^0 | 10M")]
    assert row4.startswith("| energy | D_E^0 | 10M | 99.00 ± 0.00 / 127.0 † | not run | 99.20 ± 0.50 / 125.5 |"), row4
    assert row4.endswith("| 99.7 / 124.0, 98.7 / 127.0 | 0.98, 1.00 | no |"), row4
    assert text4.endswith("† The PID flown by another run with the same demonstrator, evaluation goals and env "
                          "(`evaluate_demonstrator`'s params): `borrowed`'s by `beats`.")
    assert "†" not in "\n".join(demonstrator_section(runs[:2]))
    borrowed.params["env.max_episode_steps"] = 300  # other env params: no flight to read
    assert not [ln for ln in demonstrator_section([runs[0], runs[1], borrowed]) if "| 10M |" in ln]
    none = run("none", energy, [0.0, 0.0], [float("nan"), float("nan")])  # no success: no mean length
    (row,) = [ln for ln in demonstrator_section([none]) if ln.startswith("| energy")]
    assert row.endswith("| 0.00 ± 0.00 / – | 0.0 / –, 0.0 / – | –, – | no |"), row


def _budget_run(name: str, total: int, finals: list[float], points: dict[int, list[float]]) -> Run:
    ev = _evals(finals, [150.0] * len(finals))
    for i, r in ev["per_seed"].items():
        r["budget"] = {str(n): {"success_rate_nmr": v[int(i)], "success_rate_mr": v[int(i)], "mean_length": 160.0}
                       for n, v in points.items()}
    return _run(name, {"train_gcpo.ppo.total_steps": total, "train_gcpo.checkpoints": sorted(points)},
                {"metrics/evaluate/gcpo.json": ev})


def test_the_budget_curve_has_a_row_per_checkpoint_then_the_final_policy_and_checks_the_targets(tmp_path, monkeypatch):
    long = _budget_run("long", 10_000_000, [0.96, 0.95], {1_600_000: [0.5, 0.4], 4_000_000: [0.86, 0.84]})
    plain = _run("plain", {}, {"metrics/evaluate/gcpo.json": _evals([0.5, 0.5], [150.0, 150.0])})  # no checkpoints
    short = _budget_run("short", 4_000_000, [0.88, 0.87], {1_600_000: [0.85, 0.80]})  # stopped at 4M
    text = "\n".join(ablation_sections([plain, long, short], METHOD_LABELS, PAPER_TABLE2_NMR))
    rows = [ln for ln in text.splitlines() if ln.startswith("| `long` |")]
    assert [r.split(" | ")[1] for r in rows] == ["1.6M", "4M", "10M"]
    assert rows[0].split(" | ")[2].startswith("45.00 ± 5.00 [") and rows[0].split(" | ")[3] == "50.0 / 40.0"
    assert rows[2].endswith("| 96.0 / 95.0 | 150.0 |")
    assert "- `long`: ≥ 85 % on every seed by 4M steps: no (the weakest seed's best: 84.0 %)" in text
    assert "- `long`: ≥ 95 % on every seed by 10M steps: yes (the weakest seed's best: 95.0 %)" in text
    # a run that stopped short of a budget, below its target, did not show that it misses it there
    assert "- `short`: ≥ 85 % on every seed by 4M steps: yes (the weakest seed's best: 87.0 %)" in text
    assert ("- `short`: ≥ 95 % on every seed by 10M steps: not measured (the run stopped at 4M; the weakest seed's "
            "best there: 87.0 %)") in text
    assert "`plain`" not in text.split("## Budget curve")[1].split("## Table 2")[0]
    # GCPO w/o curriculum where a run kept its checkpoints: rows and checks of their own
    uni = _budget_run("uni", 4_000_000, [0.96, 0.947], {1_600_000: [0.914, 0.912]})
    uni.metrics["metrics/evaluate/gcpo_no_curriculum.json"] = uni.metrics.pop("metrics/evaluate/gcpo.json")
    text2 = "\n".join(budget_section([plain, uni]))
    assert [ln.split(" | ")[:2] for ln in text2.splitlines() if ln.startswith("| `uni`")] == [
        ["| `uni` (w/o curriculum)", "1.6M"], ["| `uni` (w/o curriculum)", "4M"]]
    assert "- `uni` (w/o curriculum): ≥ 85 % on every seed by 4M steps: yes (the weakest seed's best: 94.7 %)" in text2

    from gcpo.pipeline.report import budget_figure

    link = budget_figure([(long, "gcpo", budget_curve(long))], tmp_path)
    assert "figures/budget_curve.png" in link and (tmp_path / "budget_curve.png").stat().st_size > 0
    lines = (tmp_path / "budget_curve.csv").read_text().splitlines()
    assert lines[0] == "run,seed,steps,success_rate_nmr" and len(lines) == 1 + 3 * 2
    assert budget_figure([], tmp_path) is None and not (tmp_path / "budget_curve.png").exists()
    # the figure takes the section's curves: GCPO's, then GCPO w/o curriculum's where a run kept them
    from gcpo.pipeline.ablations import budget_curves

    from gcpo import figures

    drawn, plot = [], figures.plot_budget_curve  # the real plot, its inputs recorded

    def spy(curves, png, dashed=None):
        drawn.append(([c[0] for c in curves], list(dashed)))
        return plot(curves, png, dashed=dashed)

    monkeypatch.setattr(figures, "plot_budget_curve", spy)
    assert "w/o curriculum (dashed)" in budget_figure(budget_curves([plain, long, uni]), tmp_path)
    assert drawn == [(["long", "uni (w/o curriculum)"], [False, True])]
    rows = [ln.split(",") for ln in (tmp_path / "budget_curve.csv").read_text().splitlines()[1:]]
    assert [r[0] for r in rows] == ["long"] * 6 + ["uni (w/o curriculum)"] * 4
    assert rows[-1] == ["uni (w/o curriculum)", "1", "4000000", "0.947"]


def test_the_curriculum_arms_are_ranked_against_uniform_goals_only_when_the_intervals_separate():
    from gcpo.pipeline.ablations import curriculum_section

    base = _run("this run (params.yaml)", {}, {"metrics/evaluate/gcpo.json": _evals([0.54, 0.66], [160.0, 160.0]),
                                              "metrics/evaluate/gcpo_no_curriculum.json": _evals([0.6, 0.54], [170.0, 170.0])})
    buffer = _run("buffer", {"train_gcpo.curriculum.candidates": "buffer", "compute.env_workers": 2},
                  {"metrics/evaluate/gcpo.json": _evals([0.465, 0.456], [180.0, 180.0])})
    rig = _run("rig", {"train_gcpo.curriculum.sampler": "rig", "train_gcpo.curriculum.n_eval_goals": 96},
               {"metrics/evaluate/gcpo.json": _evals([0.58, 0.6], [150.0, 150.0])})
    other = _run("d0", {"pretrain_bc.demos": 0, "train_gcpo.curriculum.candidates": "buffer"},  # another level
                 {"metrics/evaluate/gcpo.json": _evals([0.9, 0.9], [150.0, 150.0])})
    base.params["train_gcpo.curriculum.candidates"] = "mixture"
    lines = curriculum_section([base, buffer, rig, other])
    rows = [ln for ln in lines if ln.startswith("| ") and "`" in ln]
    assert [r.split(" | ")[1] for r in rows] == ["`this run (params.yaml)`"] * 2 + ["`buffer`", "`rig`"]
    assert rows[0].startswith("| uniform (GCPO w/o curriculum) |") and rows[0].endswith("| 60.0 / 54.0 | – |")
    assert rows[1].startswith("| MEGA, candidates from the mixture, N 32, κ 0.9 |")
    assert rows[1].endswith("| 54.0 / 66.0 | not ranked (+3.00 points; the intervals overlap) |")
    assert rows[2].startswith("| MEGA, candidates from the buffer, N 32, κ 0.9 | `buffer` | 46.05 ± 0.45 [")
    assert rows[2].endswith("| below (-10.95 points; the intervals separate) |")
    assert rows[3].startswith("| RIG, N 96, κ 0.9 |") and "not ranked" in rows[3]
    assert lines[-1] == "Runs: `this run (params.yaml)`, `buffer`, `rig`."
    # the expert sampler draws D^0's achieved goals: no mixture, N or κ in its label (paper fig. 5)
    expert = _run("expert", {"train_gcpo.curriculum.sampler": "expert"},
                  {"metrics/evaluate/gcpo.json": _evals([0.5, 0.52], [160.0, 160.0])})
    row_e = [ln for ln in curriculum_section([base, expert]) if "`expert`" in ln and ln.startswith("| ")]
    assert row_e[0].startswith("| expert (the goals D^0's demonstrator achieved) | `expert` | 51.00 ± 1.00 ["), row_e
    # a run on other params with both arms: its own pair, ranked against its own uniform goals
    energy = _run("energy", {"collect_demos.demonstrator": "energy", "pretrain_bc.demos": 0, "refine_demos.iterations": 0},
                  {"metrics/evaluate/gcpo.json": _evals([0.898, 0.838], [146.0, 143.0]),
                   "metrics/evaluate/gcpo_no_curriculum.json": _evals([0.70, 0.72], [150.0, 150.0])})  # fmt: skip
    stale = _run("stale", {"collect_demos.demonstrator": "energy"},  # did not run its uniform arm: the base's file
                 {"metrics/evaluate/gcpo.json": _evals([0.9, 0.9], [140.0, 140.0]),
                  "metrics/evaluate/gcpo_no_curriculum.json": base.metrics["metrics/evaluate/gcpo_no_curriculum.json"]})
    older = {"per_seed": _evals([0.57, 0.59], [150.0, 150.0])["per_seed"], "seeds": None}  # an older baseline's file
    old1, old2 = (_run(n, {"train_gcpo.ppo.total_steps": t}, {"metrics/evaluate/gcpo.json": _evals([0.8, 0.8], [140.0] * 2),
                                                              "metrics/evaluate/gcpo_no_curriculum.json": dict(older)})
                  for n, t in (("old1", 10**7), ("old2", 4 * 10**6)))  # fmt: skip
    # a run that trained only the uniform arm is paired with a run on the same params that trained GCPO
    mega4 = _run("mega-4m", {"collect_demos.demonstrator": "energy", "train_gcpo.ppo.total_steps": 4 * 10**6},
                 {"metrics/evaluate/gcpo.json": _evals([0.913, 0.873], [132.0, 138.0])})
    uni4 = _run("uniform-4m", {"collect_demos.demonstrator": "energy", "train_gcpo.ppo.total_steps": 4 * 10**6},
                {"metrics/evaluate/gcpo.json": base.metrics["metrics/evaluate/gcpo.json"],  # not run: the base's file
                 "metrics/evaluate/gcpo_no_curriculum.json": _evals([0.96, 0.947], [122.0, 128.0])})  # fmt: skip
    pair4 = [ln for ln in curriculum_section([base, mega4, uni4]) if ln.startswith("| ") and "4m`" in ln]
    assert [ln.split(" | ")[1] for ln in pair4] == ["`uniform-4m`", "`mega-4m`"]
    assert pair4[1].endswith("| below (-6.05 points; the intervals separate) |"), pair4
    # ... or with a longer GCPO run on the same params that kept a checkpoint at its budgets
    long = _budget_run("mega-10m", 10**7, [0.87, 0.91], {1_600_000: [0.54, 0.66], 4_000_000: [0.706, 0.688]})
    uni = _budget_run("uniform-d1-4m", 4 * 10**6, [0.80, 0.82], {1_600_000: [0.6, 0.54]})
    uni.metrics["metrics/evaluate/gcpo_no_curriculum.json"] = uni.metrics.pop("metrics/evaluate/gcpo.json")
    uni.metrics["metrics/evaluate/gcpo.json"] = base.metrics["metrics/evaluate/gcpo.json"]  # not run: the base's file
    rows_b = [ln for ln in curriculum_section([base, long, uni]) if ln.startswith("| ") and "m`" in ln]
    assert [ln.split(" | ")[1] for ln in rows_b] == ["`uniform-d1-4m`", "`mega-10m`"] * 2
    assert rows_b[0].startswith("| uniform (GCPO w/o curriculum); no change, at 1.6M steps | `uniform-d1-4m` | 57.00 ± 3.00 [")
    assert rows_b[3].startswith("| MEGA, candidates from the mixture, N 32, κ 0.9; no change, at 4M steps | `mega-10m` | ")
    assert rows_b[3].endswith("| 70.6 / 68.8 | below (-11.30 points; the intervals separate) |"), rows_b
    # a pair whose runs both kept checkpoints: shown again at each, where the arms can part before the end
    disc = _budget_run("discern-4m", 4 * 10**6, [0.923, 0.931], {1_600_000: [0.666, 0.584]})
    uni_c = _budget_run("uniform-4m-c", 4 * 10**6, [0.957, 0.923], {1_600_000: [0.431, 0.255]})
    for r, sampler in ((disc, "discern"), (uni_c, "none")):
        r.params["train_gcpo.curriculum.sampler"] = sampler
    uni_c.metrics["metrics/evaluate/gcpo_no_curriculum.json"] = uni_c.metrics.pop("metrics/evaluate/gcpo.json")
    rows_c = [ln for ln in curriculum_section([base, uni_c, disc]) if ln.startswith("| ") and "4m" in ln]
    assert [ln.split(" | ")[1] for ln in rows_c] == ["`uniform-4m-c`", "`discern-4m`"] * 2, rows_c
    assert rows_c[1].endswith("| 92.3 / 93.1 | not ranked (-1.30 points; the intervals overlap) |"), rows_c
    assert ", at the 1.6M checkpoint | `uniform-4m-c` | 34.30 ± 8.80 [" in rows_c[2]
    assert rows_c[3].startswith("| DISCERN, N 32, κ 0.9; train_gcpo.ppo.total_steps 4000000 (against `uniform-4m-c`'s uniform goals), at the 1.6M checkpoint | `discern-4m` | 62.50")
    assert rows_c[3].endswith("| 66.6 / 58.4 | above (+28.20 points; the intervals separate) |"), rows_c
    lines = curriculum_section([base, buffer, energy, stale, old1, old2])
    assert not [ln for ln in lines if "`stale`" in ln or "`old" in ln]
    assert lines[-1] == "Runs: `this run (params.yaml)`, `buffer`, `energy`."
    pair = [ln for ln in lines if "`energy`" in ln]
    label = "collect_demos.demonstrator energy, pretrain_bc.demos 0"  # refine_demos.iterations is free
    assert pair[0].startswith(f"| uniform (GCPO w/o curriculum); {label} | `energy` | 71.00 ± 1.00 [")
    assert pair[0].endswith("| 70.0 / 72.0 | – |")
    assert pair[1].startswith(f"| MEGA, candidates from the mixture, N 32, κ 0.9; {label} | `energy` | 86.80 ± 3.00 [")
    assert pair[1].endswith("| above (+15.80 points; the intervals separate) |")
    # without this run's uniform arm there is nothing to rank against
    alone = curriculum_section([_run("x", {}, {"metrics/evaluate/gcpo.json": _evals([0.5], [150.0])})])
    assert "| – | – | not run | – | – |" in alone and alone[-1] == "Runs: none yet."


def test_the_budget_figure_gives_every_run_its_own_look_and_keeps_the_legend_off_the_curves(tmp_path, monkeypatch):
    import matplotlib.colors as mcolors

    from gcpo import figures

    shown = {}
    monkeypatch.setattr(figures, "_save_tight", lambda fig, path: shown.update(fig=fig))
    n = 45  # more runs than two turns of the 20-colour cycle (the committed report draws more than 20)
    curves = [(f"run-{k}", [1_600_000, 4_000_000], [[0.5, 0.6], [0.7, 0.8]]) for k in range(n)]
    figures.plot_budget_curve(curves, tmp_path / "budget_curve.png", dashed=[k % 2 == 1 for k in range(n)])
    ax = shown["fig"].axes[0]
    means = [ln for ln in ax.get_lines() if ln.get_label().startswith("run-")]
    assert [ln.get_label() for ln in means] == [c[0] for c in curves]
    colours = [mcolors.to_hex(ln.get_color()) for ln in means]
    assert len(set(colours[:20])) == 20, colours  # the first 20 runs: 20 colours
    looks = {(c, ln.get_marker()) for c, ln in zip(colours, means)}
    assert len(looks) == n, looks  # beyond 20, a colour comes back with another marker: no two runs alike
    for k, mean in enumerate(means):  # each seed's thin line in its run's colour and style
        thin = [ln for ln in ax.get_lines() if ln.get_label().startswith("_") and mcolors.to_hex(ln.get_color()) == colours[k]]
        assert len(thin) == 2 * len([c for c in colours if c == colours[k]])  # 2 seeds per run of that colour
        assert {ln.get_linestyle() for ln in thin} == {"--" if k % 2 else "-"} == {mean.get_linestyle()}
    legend = ax.get_legend()
    assert legend is not None and legend.get_bbox_to_anchor().x0 > ax.get_window_extent().x1 - 1  # beside the axes


def _seed_evals(seeds: list[int], nmr: list[float], budget: dict[int, list[float]] | None = None) -> dict:
    per_seed = {}
    for i, (s, v) in enumerate(zip(seeds, nmr)):
        per_seed[str(s)] = {"success_rate_nmr": v, "mean_length": 140.0, "n_goals": 1000}
        if budget:
            per_seed[str(s)]["budget"] = {str(n): {"success_rate_nmr": b[i], "mean_length": 150.0} for n, b in budget.items()}
    return {"per_seed": per_seed}


def test_runs_that_differ_only_in_their_seeds_are_pooled_into_one_run_of_all_their_seeds():
    from gcpo.pipeline.ablations import curriculum_section, pool_seeds

    base = _run("this run (params.yaml)", {}, {"metrics/evaluate/gcpo.json": _seed_evals([0, 1], [0.54, 0.66]),
                                              "metrics/evaluate/gcpo_no_curriculum.json": _seed_evals([0, 1], [0.6, 0.54])})
    base.params["seeds"] = [0, 1]
    pid = {"per_seed": {"0": {"success_rate_nmr": 0.365, "mean_length": 187.5, "n_goals": 1000}}}
    copy_g, copy_u = base.metrics["metrics/evaluate/gcpo.json"], base.metrics["metrics/evaluate/gcpo_no_curriculum.json"]
    four = {"train_gcpo.ppo.total_steps": 4_000_000, "train_gcpo.checkpoints": [1_600_000]}

    def exp(name, seeds, uniform, mega, **more):
        metrics = {"metrics/evaluate/demonstrator.json": pid,
                   "metrics/evaluate/gcpo.json": copy_g if mega is None else _seed_evals(seeds, mega, {1_600_000: mega}),
                   "metrics/evaluate/gcpo_no_curriculum.json":
                       copy_u if uniform is None else _seed_evals(seeds, uniform, {1_600_000: uniform})}  # fmt: skip
        r = _run(name, {**four, **more, **({"seeds": seeds} if seeds != [0, 1] else {})}, metrics)
        r.params["seeds"] = seeds
        return r

    uni01 = exp("uni", [0, 1], [0.852, 0.885], None)
    uni23 = exp("uni-s23", [2, 3], [0.832, 0.846], None)
    mega01 = exp("mega", [0, 1], None, [0.899, 0.825])
    mega23 = exp("mega-s23", [2, 3], None, [0.80, 0.81])
    again = exp("uni-again", [0, 1], [0.852, 0.885], None, **{"compute.env_workers": 2})  # seeds 0, 1 again: not added
    other = exp("other-s23", [2, 3], [0.5, 0.5], None, **{"train_gcpo.ppo.lr": 0.001})  # other params: not pooled
    runs = [base, uni01, mega01, again, uni23, mega23, other]
    out = pool_seeds(runs)
    assert out[: len(runs)] == runs and len(out) == len(runs) + 1
    pooled = out[-1]
    assert pooled.name == "uni + mega + uni-s23 + mega-s23"
    assert pooled.params["seeds"] == [0, 1, 2, 3] and pooled.changed["seeds"] == [0, 1, 2, 3]
    uniform = pooled.metrics["metrics/evaluate/gcpo_no_curriculum.json"]
    assert list(uniform["per_seed"]) == ["0", "1", "2", "3"]
    assert uniform["success_rate_nmr"] == pytest.approx((0.852 + 0.885 + 0.832 + 0.846) / 4)
    assert list(pooled.metrics["metrics/evaluate/gcpo.json"]["per_seed"]) == ["0", "1", "2", "3"]
    assert pooled.metrics["metrics/evaluate/demonstrator.json"] is pid  # not per seed: kept as it is
    # the budget table checks the targets on all four seeds; the curriculum pairs the pooled arms
    text = "\n".join(budget_section(out))
    assert "- `uni + mega + uni-s23 + mega-s23` (w/o curriculum): ≥ 85 % on every seed by 4M steps: no (the weakest seed's best: 83.2 %)" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| `uni + mega + uni-s23 + mega-s23` (w/o curriculum) | 4M |")]
    assert len(rows) == 1 and rows[0].split(" | ")[3] == "85.2 / 88.5 / 83.2 / 84.6"
    pair = [ln for ln in curriculum_section(out) if ln.startswith("| ") and "`uni + mega + uni-s23 + mega-s23`" in ln]
    assert len(pair) == 4 and pair[0].startswith("| uniform (GCPO w/o curriculum); seeds [0, 1, 2, 3],")
    assert pair[1].split(" | ")[3] == "89.9 / 82.5 / 80.0 / 81.0"
    assert all(", at the 1.6M checkpoint | " in ln for ln in pair[2:])  # both arms kept one: the pair there too
    # one run per seed set, or a stage a second run did not run itself (the baseline's file): nothing to pool
    assert pool_seeds([base, uni01, mega01]) == [base, uni01, mega01]
    assert pool_seeds([base, uni01, mega23]) == [base, uni01, mega23]


# ---------------------------------------------------------------------------- the curriculum's course
def _curve(per_seed: dict[int, list[float]], difficulty: float = 0.03, every: int = 100_000) -> dict:
    rows = [(s, i * every, ok) for s, oks in per_seed.items() for i, ok in enumerate(oks)]
    return {"seed": [s for s, _, _ in rows], "timesteps": [t for _, t, _ in rows], "success": [ok for _, _, ok in rows],
            "difficulty": [difficulty + t / 1e8 for _, t, _ in rows]}  # fmt: skip


def test_steps_to_a_level_wait_for_a_window_of_evaluations_to_reach_it():
    from gcpo.pipeline.ablations import steps_to_level

    steps = [0, 100, 200, 300, 400, 500]
    assert steps_to_level(steps, [0.2, 0.9, 0.2, 0.9, 0.9, 0.9], 0.7) == 500  # lucky evaluations are not enough
    assert steps_to_level(steps, [0.5, 0.5, 0.5, 0.1, 0.1], 0.5) == 200
    assert steps_to_level(steps, [0.5, 0.5], 0.5) is None  # fewer evaluations than the window
    assert steps_to_level(steps, [0.9] * 5, 0.8, window=1) == 0


def test_the_curriculums_course_compares_each_recipes_own_training_curves(tmp_path):
    from gcpo.pipeline.ablations import course_arms, course_section
    from gcpo.pipeline.report import course_figure

    uniform = _curve({0: [0.2, 0.4, 0.6, 0.6, 0.6], 1: [0.2, 0.2, 0.4, 0.6, 0.9]})
    mega = _curve({0: [0.2, 0.6, 0.6, 0.6, 0.9], 1: [0.2, 0.6, 0.6, 0.9, 0.9]}, difficulty=0.05)
    g, u = (_evals([0.6, 0.7], [150.0, 150.0]), _evals([0.5, 0.6], [150.0, 150.0]))
    base = _run("this run (params.yaml)", {}, {"metrics/evaluate/gcpo.json": g, "metrics/evaluate/gcpo_no_curriculum.json": u})
    base.curves = {"gcpo": mega, "gcpo_no_curriculum": uniform}
    rig = _run("rig", {"train_gcpo.curriculum.sampler": "rig"}, {"metrics/evaluate/gcpo.json": _evals([0.5, 0.5], [1.0] * 2),
                                                                 "metrics/evaluate/gcpo_no_curriculum.json": u})
    rig.curves = {"gcpo": _curve({0: [0.1] * 5, 2: [0.5] * 5}), "gcpo_no_curriculum": uniform}  # its uniform arm: the base's
    lone = _run("lone", {"train_gcpo.ppo.lr": 0.001}, {"metrics/evaluate/gcpo.json": _evals([0.5, 0.5], [1.0] * 2)})
    lone.curves = {"gcpo": mega}  # the same curve as the base's: a copy, and a recipe with one arm anyway
    groups = course_arms([base, rig, lone])
    assert [[(a.label, sorted(a.seeds), [r.name for r in a.runs]) for a in arms] for arms in groups] == [[
        ("MEGA, candidates from the mixture, N 32, κ 0.9", [0, 1], ["this run (params.yaml)"]),
        ("uniform (GCPO w/o curriculum), N 32", [0, 1], ["this run (params.yaml)"]),
        ("RIG, N 32, κ 0.9", [0, 2], ["rig"])]]  # fmt: skip
    lines = course_section([base, rig, lone])
    rows = [ln for ln in lines if ln.startswith("| this run's params")]
    # MEGA: both seeds' 3-evaluation means reach 50 % at 300k, 80 % only seed 1's (at 400k)
    assert rows[0] == ("| this run's params | MEGA, candidates from the mixture, N 32, κ 0.9 | 0, 1 | 0.30M (2/2) | "
                       "0.40M (1/2) | 75.0 | 0.0510 / 0.0535 |"), rows[0]
    assert rows[1].startswith("| this run's params | uniform (GCPO w/o curriculum), N 32 | 0, 1 | 0.35M (2/2) | "), rows[1]
    assert rows[2].split(" | ")[3:5] == ["0.20M (1/2)", "not reached (0/2)"]
    assert lines[-1] == "Runs: `this run (params.yaml)`, `rig`."
    assert course_section([base])[-3].startswith("| this run's params | uniform")  # a recipe with both arms
    assert "| – | – | – | – | – | – | – |" in course_section([lone])
    link = course_figure(groups, tmp_path)
    assert link is not None and (tmp_path / "curriculum_course.png").stat().st_size > 0
    header, first = (tmp_path / "curriculum_course.csv").read_text().splitlines()[:2]
    assert header == "recipe,arm,timesteps,online_success,difficulty"
    assert first == "this run's params,MEGA; candidates from the mixture; N 32; κ 0.9,0,0.2,0.05"  # no commas in a cell
    assert course_figure([], tmp_path) is None and not (tmp_path / "curriculum_course.png").exists()


def test_the_experiments_curves_are_read_and_a_bad_one_is_named(tmp_path):
    f = tmp_path / "experiments.json"
    curve = _curve({0: [0.1, 0.2]})
    f.write_text(json.dumps({"experiments": [{"name": "a", "state": "done", "params": {}, "changed": {}, "metrics": {},
                                              "curves": {"gcpo": curve}}]}))  # fmt: skip
    assert experiment_runs(f)[0].curves == {"gcpo": curve}
    f.write_text(json.dumps({"experiments": [{"name": "a", "state": "done", "params": {}, "changed": {}, "metrics": {},
                                              "curves": {"gcpo": {"seed": [0], "timesteps": []}}}]}))  # fmt: skip
    with pytest.raises(InputError, match=r"experiments\[0\]'s curves are not training curves"):
        experiment_runs(f)
    plots = tmp_path / "plots"
    (plots / "train_gcpo" / "gcpo").mkdir(parents=True)
    (plots / "train_gcpo" / "gcpo" / "curve.csv").write_text(
        "seed,timesteps,eval_success_rate,eval_success_rate_mr,behaviour_goal_difficulty\n0,0,0.25,0.25,0.03\n")
    (tmp_path / "evaluate").mkdir()
    r = workspace_run(_BASE_PARAMS, tmp_path, plots_dir=plots)
    assert r.curves == {"gcpo": {"seed": [0], "timesteps": [0], "success": [0.25], "difficulty": [0.03]}}
    (plots / "train_gcpo" / "gcpo" / "curve.csv").write_text("seed\n0\n")
    with pytest.raises(InputError, match="not a training curve"):
        workspace_run(_BASE_PARAMS, tmp_path, plots_dir=plots)


def test_the_report_stage_depends_on_every_file_it_reads_under_plots():
    import yaml

    from gcpo.experiments import CURVE_FILES
    from gcpo.pipeline.report import FIGURES
    from gcpo.repo import PROJECT

    deps = set(yaml.safe_load((PROJECT / "dvc.yaml").read_text())["stages"]["report"]["deps"])
    read = {f"plots/{rel}" for rel, _ in FIGURES} | set(CURVE_FILES.values())
    assert read <= deps, sorted(read - deps)


def test_an_arm_is_ranked_against_the_uniform_goals_of_a_run_on_its_params_but_the_curriculum():
    from gcpo.pipeline.ablations import curriculum_section, fill_missing_params

    base = _run("this run (params.yaml)", {}, {"metrics/evaluate/gcpo.json": _evals([0.54, 0.66], [160.0] * 2),
                                              "metrics/evaluate/gcpo_no_curriculum.json": _evals([0.6, 0.54], [170.0] * 2)})
    base.params["env.frame_stack"] = 1  # a key added to the params after the experiments below ran
    copy = base.metrics["metrics/evaluate/gcpo_no_curriculum.json"]
    lv = _run("lv-d0", {"pretrain_bc.demos": 0}, {"metrics/evaluate/gcpo.json": _evals([0.5, 0.52], [150.0] * 2),
                                                 "metrics/evaluate/gcpo_no_curriculum.json": _evals([0.52, 0.54], [150.0] * 2)})
    n320 = _run("t3-n320", {"pretrain_bc.demos": 0, "train_gcpo.curriculum.n_eval_goals": 320},
                {"metrics/evaluate/gcpo.json": _evals([0.637, 0.605], [150.0] * 2),
                 "metrics/evaluate/gcpo_no_curriculum.json": copy})  # its uniform arm: the base's file
    other = _run("t3-lr", {"pretrain_bc.demos": 0, "train_gcpo.ppo.lr": 0.001},
                 {"metrics/evaluate/gcpo.json": _evals([0.7, 0.7], [150.0] * 2)})  # no uniform goals on its params
    lv.params["env.frame_stack"] = 1  # a run made after the key came, unlike t3-n320
    runs = fill_missing_params([base, lv, n320, other])
    assert runs[2].params["env.frame_stack"] == 1 and "env.frame_stack" not in n320.params
    lines = curriculum_section(runs)
    rows = [ln for ln in lines if ln.startswith("| ") and "`t3-" in ln]
    assert len(rows) == 1 and rows[0].startswith(
        "| MEGA, candidates from the mixture, N 320, κ 0.9; pretrain_bc.demos 0 (against `lv-d0`'s uniform goals) | "
        "`t3-n320` | 62.10 ± 1.60 [")  # fmt: skip
    assert rows[0].endswith("| 63.7 / 60.5 | above (+9.10 points; the intervals separate) |"), rows[0]
    assert sum(ln.startswith("| ") and ln.split(" | ")[1] == "`lv-d0`" for ln in lines) == 2  # its pair, once
    # without the filled key the two runs' params differ: nothing to rank against
    assert not [ln for ln in curriculum_section([base, lv, n320, other]) if ln.startswith("| ") and "`t3-" in ln]


def test_this_runs_own_results_pool_with_an_experiment_on_other_seeds_despite_the_copies_of_them():
    from gcpo.pipeline.ablations import pool_seeds

    u = "metrics/evaluate/gcpo_no_curriculum.json"
    base = _run("this run (params.yaml)", {}, {u: _seed_evals([0, 1], [0.6, 0.54])})
    base.params["seeds"] = [0, 1]
    more = _run("uniform-s23", {"seeds": [2, 3]}, {u: _seed_evals([2, 3], [0.494, 0.472])})
    more.params["seeds"] = [2, 3]
    other = _run("discern", {"train_gcpo.curriculum.sampler": "discern"}, {u: base.metrics[u]})  # DVC's copy
    other.params["seeds"] = [0, 1]
    pooled = pool_seeds([base, more, other])[3:]
    assert [r.name for r in pooled] == ["this run (params.yaml) + uniform-s23"]
    assert sorted(pooled[0].metrics[u]["per_seed"]) == ["0", "1", "2", "3"]


def test_a_borrowed_pid_flight_matches_on_every_param_of_the_evaluate_demonstrator_stage():
    import yaml

    from gcpo.pipeline.ablations import DEMONSTRATOR_EVAL_PARAMS
    from gcpo.repo import PROJECT

    stage = yaml.safe_load((PROJECT / "dvc.yaml").read_text())["stages"]["evaluate_demonstrator"]
    assert set(DEMONSTRATOR_EVAL_PARAMS) == set(stage["params"])
