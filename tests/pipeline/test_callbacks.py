"""The learning stages' SB3 callbacks, alone: which evaluations save the best policy, and when a
progress line is logged (a stand-in model; the stages' own runs are tested elsewhere)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from gcpo.pipeline.callbacks import BestPolicyCallback, ProgressCallback


class Policy:
    """Saves its current ``tag``, as ``ActorCriticPolicy.save`` saves its weights."""

    def __init__(self) -> None:
        self.tag = 0

    def save(self, path: str) -> None:
        Path(path).write_text(f"policy {self.tag}")


def _model(policy=None, n_envs: int = 1):
    env = SimpleNamespace(num_envs=n_envs)
    return SimpleNamespace(num_timesteps=0, policy=policy, get_env=lambda: env, logger=None)


def test_best_policy_is_saved_after_each_better_evaluation_only(tmp_path, capsys):
    evals = SimpleNamespace(history=[])
    policy = Policy()
    model = _model(policy)
    path = tmp_path / "best_policy.pt"
    cb = BestPolicyCallback(evals, path, total_steps=100, label="train_gcpo gcpo seed 0")
    cb.init_callback(model)

    def step(timesteps: int, rate: float | None = None, tag: int = 0) -> None:
        if rate is not None:
            evals.history.append({"eval_success_rate": rate, "behaviour_goal_difficulty": 0.5})
        policy.tag, model.num_timesteps = tag, timesteps
        assert cb.on_step() is True

    step(5)  # no evaluation yet: nothing saved, nothing logged
    assert not path.exists() and capsys.readouterr().err == ""
    step(10, 0.5, tag=1)
    assert path.read_text() == "policy 1" and cb.best == 0.5
    line = capsys.readouterr().err
    assert "train_gcpo gcpo seed 0: 10/100 steps (10%" in line and "eval success 0.500 goal difficulty 0.5" in line
    step(15, tag=2)  # the same evaluation is seen once
    assert path.read_text() == "policy 1" and capsys.readouterr().err == ""
    step(20, 0.25, tag=3)  # worse
    step(30, 0.5, tag=4)  # as good: the earlier policy stays
    assert path.read_text() == "policy 1"
    assert capsys.readouterr().err.count("eval success") == 2
    step(40, 0.75, tag=5)
    assert path.read_text() == "policy 5" and cb.best == 0.75
    # the evaluation after learn() is offered the same way
    policy.tag = 6
    assert cb.offer(0.75, policy) is False and path.read_text() == "policy 5"
    assert cb.offer(1.0, policy) is True and path.read_text() == "policy 6"
    assert [p.name for p in tmp_path.iterdir()] == ["best_policy.pt"]  # written atomically, no leftovers


def test_a_first_evaluation_of_zero_success_is_saved(tmp_path):
    evals = SimpleNamespace(history=[{"eval_success_rate": 0.0}])
    policy = Policy()
    cb = BestPolicyCallback(evals, tmp_path / "best.pt", total_steps=10, label="x")
    cb.init_callback(_model(policy))
    cb.on_step()
    assert (tmp_path / "best.pt").read_text() == "policy 0"


def test_progress_line_when_the_step_count_passes_a_multiple(capsys):
    model = _model(n_envs=2)
    cb = ProgressCallback(total_steps=30_000, label="train_sac_her_mega seed 3", every=10_000)
    cb.init_callback(model)
    logged = []
    for t in range(2, 30_001, 2):  # two envs: two steps per vector step
        model.num_timesteps = t
        assert cb.on_step() is True
        if capsys.readouterr().err:
            logged.append(t)
    assert logged == [10_000, 20_000, 30_000]
    model.num_timesteps = 10_001  # within one vector step of the multiple
    cb.on_step()
    assert capsys.readouterr().err.rstrip().endswith("train_sac_her_mega seed 3: 10001/30000 steps")
