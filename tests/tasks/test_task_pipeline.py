"""The DVC pipeline on the tasks beside the F-16 (``env.task`` reach and pointmaze), end to end on
tiny budgets (:data:`gcpo.repo.TASK_TINY` over :data:`gcpo.repo.TINY`) in a temporary git repo:
the task's demonstrations, BC, the value warm-up, GCPO with its self-curriculum, SAC + HER + MEGA,
the evaluations and the report's Table 7 row."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("panda_gym")
pytest.importorskip("gymnasium_robotics")

from gcpo.demos.dataset import DemoSet  # noqa: E402
from gcpo.repo import PROJECT, TASK_TINY, make_pipeline_repo, override, run_in, stages_ran, tiny_params  # noqa: E402

WIDTHS = {"reach": (6, 3, 3), "pointmaze": (4, 2, 2)}  # observation, goal, action


@pytest.mark.slow
@pytest.mark.timeout(1800)  # about 1.5 minutes on 2 idle cores; a loaded machine takes several times that
@pytest.mark.parametrize("task", ["reach", "pointmaze"])
def test_the_pipeline_runs_on_the_task(task, tmp_path):
    params = override(tiny_params(yaml.safe_load((PROJECT / "params.yaml").read_text())), TASK_TINY[task])
    d = tmp_path / "repo"
    env = make_pipeline_repo(d, params)
    # SAC + HER + MEGA's stages on one task (its learner on PointMaze: tests/tasks/test_sac_her.py)
    methods = ("bc", "gcpo", "sac_her_mega") if task == "reach" else ("bc", "gcpo")
    targets = [*(f"evaluate@{m}" for m in methods), "evaluate_demonstrator"]
    out = run_in(["dvc", "repro", *targets], d, env, timeout=900)
    trainings = {"train_gcpo@gcpo", *(["train_sac_her_mega"] if "sac_her_mega" in methods else [])}
    assert {"collect_demos", "refine_demos", "pretrain_bc", "warmup_value", *trainings, *targets} <= stages_ran(out), \
        out[-3000:]

    # D^0: the task's demonstrator on every drawn goal, in the task's widths, recording the task
    demos = DemoSet.load(d / "data/demos/d0")
    n_obs, n_goal, n_act = WIDTHS[task]
    assert demos.n_trajectories == TASK_TINY[task]["collect_demos"]["task_goals"]  # it succeeds on each
    assert demos.tried_goal.shape == (TASK_TINY[task]["collect_demos"]["task_goals"], n_goal)
    assert demos.acts(0).shape[1] == n_act and demos.obs(0)["observation"].shape[1] == n_obs
    assert demos.meta["task"] == task and demos.meta["params"]["task_goals"] == demos.n_trajectories
    collect = json.loads((d / "metrics/collect_demos.json").read_text())
    assert collect["task"] == task and collect["coverage_pct"] == 100.0
    assert json.loads((d / "data/demos/refined/index.json").read_text()) == {"iterations": 0, "sets": []}

    # every method evaluated on the same seeded goals under the task's reward
    for m in methods:
        ev = json.loads((d / f"metrics/evaluate/{m}.json").read_text())
        assert ev["task"] == task and ev["reward_type"] == "NMR" and ev["n_goals"] == TASK_TINY[task]["evaluate"]["n_goals"]
        assert 0.0 <= ev["success_rate_nmr"] <= 1.0 and "success_rate_mr" not in ev
    achieved = (d / "plots/evaluate/gcpo/achieved.csv").read_text().splitlines()[0].split(",")
    assert achieved == ["seed", *"xyz"[:n_goal]]
    train = json.loads((d / "metrics/train_gcpo/gcpo.json").read_text())
    assert train["total_steps"] >= params["train_gcpo"]["ppo"]["total_steps"]
    goals = (d / "plots/train_gcpo/gcpo/goals.csv").read_text().splitlines()
    assert goals[0].split(",") == ["seed", "timesteps", *"xyz"[:n_goal]] and len(goals) > 1  # the curriculum's goals
    g = np.array([[float(x) for x in row.split(",")[2:]] for row in goals[1:]])
    from gcpo.tasks import goal_axes

    lo, hi = np.array([a[2] for a in goal_axes(task)]), np.array([a[3] for a in goal_axes(task)])
    assert np.all(g >= lo - 1e-9) and np.all(g <= hi + 1e-9)

    # the report's Table 7 row of this task and reward, from this run; no F-16 table cell. The
    # report stage's command on the methods run here (the ablation variants' trainings, which
    # `dvc repro report` would add, are the F-16 pipeline's test: the report leaves out a method
    # without metrics, and the stage is the same on every task)
    report_cmd = yaml.safe_load((d / "dvc.yaml").read_text())["stages"]["report"]["cmd"]
    run_in(["bash", "-c", report_cmd], d, env, timeout=900)
    report = (d / "reports/results.md").read_text()
    # the task's own demonstrator on the same goals, by the same evaluator: it meets the task's reward
    demo = json.loads((d / "metrics/evaluate/demonstrator.json").read_text())
    assert demo["task"] == task and demo["n_goals"] == TASK_TINY[task]["evaluate"]["n_goals"]
    assert demo["success_rate_nmr"] >= 0.5 and "| D_E^0 | Demonstrator |" in report
    label = {"reach": "Reach", "pointmaze": "PointMaze"}[task]
    row = next(line for line in report.splitlines() if line.startswith(f"| {label} | NMR |"))
    cells = dict(zip(("sac_her_mega", "bc", "gcpo"), row.split(" | ")[2:5]))
    assert all("not run" not in cells[m] for m in methods) and f"Task **{task}**" in report, row
    assert "| BC | not run (17.08 ± 0.57) |" in report  # a task run fills no cell of the F-16's Table 2
    run_in(["git", "add", "-A"], d, env)
    run_in(["git", "commit", "-qm", "task run"], d, env)
    assert "up to date" in run_in(["dvc", "status", *targets], d, env).lower()  # the cache is trusted on a task too

    # a refined set is the F-16's: one line naming the key
    bad = dict(params, pretrain_bc=dict(params["pretrain_bc"], demos=1))
    (d / "bad.yaml").write_text(yaml.safe_dump(bad))
    p = subprocess.run([sys.executable, "stages/pretrain_bc.py", "--params", "bad.yaml", "--out", str(tmp_path / "bc")],
                       cwd=d, env=env, capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0, p.stderr
    assert p.stderr.startswith(f"error: pretrain_bc.demos = 1 with env.task = '{task}'") and "allowed: 0" in p.stderr


def test_the_task_switch_is_validated_up_front():
    from gcpo.config import EnvParams, ParamsError, TASK_NAMES, parse
    from gcpo.tasks import TASKS

    assert TASK_NAMES == TASKS
    base = {"task": "vvc", "goal_space": "hard", "reward_type": "NMR", "delta": 0.058, "n_r": 10,
            "max_episode_steps": 400, "gamma": 0.995, "frame_stack": 1}
    vvc = parse(EnvParams, base, prefix="env", complete=True)
    assert "task" not in vvc.env_kwargs()  # the F-16's kwargs (and every record of them) as before the key
    reach = parse(EnvParams, dict(base, task="reach", max_episode_steps=100), prefix="env", complete=True)
    assert reach.env_kwargs() == {"task": "reach", "reward_type": "NMR", "max_episode_steps": 100}
    assert reach.env_kwargs(reward_type="MR", goal_space="easy", frame_stack=1)["reward_type"] == "MR"
    with pytest.raises(ParamsError, match=r"^env.task = 'maze' is not allowed; allowed: one of 'vvc', 'reach', 'pointmaze'$"):
        parse(EnvParams, dict(base, task="maze"), prefix="env", complete=True)
    with pytest.raises(ParamsError, match=r"^env.frame_stack = 2 with env.task = 'pointmaze'.*allowed: 1$"):
        parse(EnvParams, dict(base, task="pointmaze", frame_stack=2), prefix="env", complete=True)
