"""``train_gcpo.checkpoints``: the policy kept at a budget is the policy a run with that budget
ends with (so one long run gives the budget curve), keeping it changes nothing else, and the
evaluation measures each checkpoint as it measures a final policy."""

from pathlib import Path

import pytest
import torch

from gcpo.config import CurriculumParams, EnvParams, EvaluateParams, PPOParams, TrainParams
from gcpo.pipeline.common import checkpoint_path, checkpoint_steps
from gcpo.pipeline.evaluate import evaluate
from gcpo.pipeline.train import train_gcpo

ENV = EnvParams(max_episode_steps=40)
ROLLOUT = 2 * 64  # n_envs * n_steps: SB3 runs whole rollouts until the budget is reached


def _same_policy(a: Path, b: Path) -> bool:
    """Whether two ``policy.save`` files hold the same policy, bit for bit (the files' bytes
    differ: torch's zip names its records after the file)."""
    sa, sb = (torch.load(f, map_location="cpu", weights_only=False) for f in (a, b))
    if sa["data"] != sb["data"] or sa["state_dict"].keys() != sb["state_dict"].keys():
        return False
    return all(torch.equal(sa["state_dict"][k], sb["state_dict"][k]) for k in sa["state_dict"])


def _train(tmp_path: Path, name: str, total: int, checkpoints: tuple[int, ...] = ()) -> Path:
    ppo = PPOParams(total_steps=total, n_envs=2, n_steps=64, batch_size=64, n_epochs=1, use_sde=True)
    cur = CurriculumParams(n_eval_goals=4, eval_freq=ROLLOUT, min_goals=2)
    out = tmp_path / name
    train_gcpo(variant="gcpo", init_dir=None, p=TrainParams(ppo=ppo, curriculum=cur, checkpoints=checkpoints),
               env=ENV, replicate=0, out_dir=str(out))
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("checkpoints")
    return {
        "long": _train(tmp, "long", 3 * ROLLOUT, checkpoints=(ROLLOUT, ROLLOUT + 10)),
        "plain": _train(tmp, "plain", 3 * ROLLOUT),
        "one": _train(tmp, "one", ROLLOUT),
        "two": _train(tmp, "two", ROLLOUT + 10),  # SB3 rounds the budget up to 2 rollouts
    }


def test_a_checkpoint_is_the_final_policy_of_a_run_with_that_budget(runs):
    long = runs["long"]
    assert checkpoint_steps(long) == [ROLLOUT, ROLLOUT + 10]
    assert _same_policy(checkpoint_path(long, ROLLOUT), runs["one"] / "final_policy.pt")
    assert _same_policy(checkpoint_path(long, ROLLOUT + 10), runs["two"] / "final_policy.pt")
    # a control: the policies do change between the budgets, so the comparison can see a difference
    assert not _same_policy(checkpoint_path(long, ROLLOUT), checkpoint_path(long, ROLLOUT + 10))
    assert not _same_policy(long / "final_policy.pt", checkpoint_path(long, ROLLOUT + 10))


def test_keeping_checkpoints_changes_nothing_else(runs):
    for f in ("final_policy.pt", "best_policy.pt", "history.json", "metrics.json"):
        assert (runs["long"] / f).read_bytes() == (runs["plain"] / f).read_bytes(), f
    assert checkpoint_steps(runs["plain"]) == [] and not (runs["plain"] / "checkpoints").exists()


def test_the_evaluation_measures_each_checkpoint_as_a_final_policy(runs):
    p = EvaluateParams(seed=7, n_goals=6, n_envs=3)
    long = evaluate(method="gcpo", model_dir=str(runs["long"]), p=p, env=ENV, replicate=0)["metrics"]
    one = evaluate(method="gcpo", model_dir=str(runs["one"]), p=p, env=ENV, replicate=0)["metrics"]
    assert "budget" not in one  # no checkpoints: the metrics as before
    assert sorted(long["budget"], key=int) == [str(ROLLOUT), str(ROLLOUT + 10)]
    b = long["budget"][str(ROLLOUT)]
    assert (b["success_rate_nmr"], b["success_rate_mr"]) == (one["success_rate_nmr"], one["success_rate_mr"])
    assert b["mean_length"] == one["mean_length"] or (b["mean_length"] != b["mean_length"] and one["mean_length"] != one["mean_length"])


@pytest.mark.slow
def test_the_evaluate_stage_refuses_seeds_with_different_checkpoints_and_reports_the_budget(runs, tmp_path):
    import json
    import shutil
    import subprocess
    import sys

    import yaml

    from gcpo.repo import PROJECT, override

    params = override(yaml.safe_load((PROJECT / "params.yaml").read_text()),
                      {"seeds": [0, 1], "env": {"max_episode_steps": 40}, "evaluate": {"n_goals": 4, "n_envs": 2}})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    models = tmp_path / "models"
    shutil.copytree(runs["long"], models / "seed_0")
    shutil.copytree(runs["plain"], models / "seed_1")
    cmd = [sys.executable, str(PROJECT / "stages" / "evaluate.py"), "--method", "gcpo", "--params",
           str(tmp_path / "params.yaml"), "--models", str(models), "--metrics", str(tmp_path / "m.json"),
           "--plots", str(tmp_path / "plots")]  # fmt: skip
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(err) == 1, p.stderr[-2000:]
    assert "the seeds hold different checkpoints" in err[0] and "allowed: the same budgets in every seed" in err[0]
    assert not (tmp_path / "m.json").exists()
    shutil.rmtree(models / "seed_1")
    shutil.copytree(runs["long"], models / "seed_1")
    p = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    m = json.loads((tmp_path / "m.json").read_text())
    assert sorted(m["budget"], key=int) == [str(ROLLOUT), str(ROLLOUT + 10)]
    assert m["budget"][str(ROLLOUT)]["success_rate_nmr_std"] == 0.0  # the same policy in both seeds
    assert m["per_seed"]["0"]["budget"] == m["per_seed"]["1"]["budget"]


@pytest.mark.slow
def test_the_budget_breakdown_benchmark_reads_every_checkpoint_and_the_final_policy(runs, tmp_path):
    import json
    import shutil
    import subprocess
    import sys

    import yaml

    from gcpo.repo import PROJECT, override

    params = override(yaml.safe_load((PROJECT / "params.yaml").read_text()), {"env": {"max_episode_steps": 40}})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    shutil.copytree(runs["long"], tmp_path / "models" / "seed_0")
    cmd = [sys.executable, str(PROJECT / "benchmarks" / "budget_breakdown.py"), "--models", str(tmp_path / "models"),
           "--params", str(tmp_path / "params.yaml"), "--n-goals", "6", "--n-envs", "3", "--final-steps",
           str(3 * ROLLOUT), "--results-dir", str(tmp_path / "results")]  # fmt: skip
    p = subprocess.run(cmd, cwd=PROJECT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    budgets = json.loads((tmp_path / "results" / "budget_breakdown.json").read_text())["result"]["budgets"]
    assert list(budgets) == [str(ROLLOUT), str(ROLLOUT + 10), str(3 * ROLLOUT)]
    fig = budgets[str(ROLLOUT)]["seed_0"]
    assert sum(fig["reasons"].values()) == 6 and 0.0 <= fig["success_rate_nmr"] <= fig["success_rate_mr"] <= 1.0
    assert len(fig["success_by_abs_mu"]) == 3
    # a record beside the kept one (another run's breakdown), and a name that is not one
    p = subprocess.run([*cmd, "--record-name", "budget_breakdown_other"], cwd=PROJECT, capture_output=True, text=True,
                       timeout=600)  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    other = json.loads((tmp_path / "results" / "budget_breakdown_other.json").read_text())["result"]["budgets"]
    assert other == budgets
    p = subprocess.run([*cmd, "--record-name", "other"], cwd=PROJECT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "--record-name 'other': a name starting with 'budget_breakdown'" in p.stderr
