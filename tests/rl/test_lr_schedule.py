"""``train_gcpo.ppo.lr_schedule``: constant, or linear from ``lr`` to 0 over one ``learn`` call."""

from dataclasses import replace

import pytest
from stable_baselines3.common.callbacks import BaseCallback

from gcpo.config import EnvParams, ParamsError, PPOParams, parse
from gcpo.pipeline.models import build_kl_ppo, learning_rate


def test_constant_schedule_is_the_plain_learning_rate():
    assert learning_rate(PPOParams(lr=3e-4)) == 3e-4


def test_linear_schedule_runs_from_lr_to_zero():
    f = learning_rate(PPOParams(lr=3e-4, lr_schedule="linear"))
    assert f(1.0) == pytest.approx(3e-4) and f(0.5) == pytest.approx(1.5e-4) and f(0.0) == 0.0


def test_linear_schedule_lowers_the_optimiser_lr_during_training():
    ppo = replace(PPOParams(), n_envs=2, n_steps=32, batch_size=32, n_epochs=1, lr=1e-3, lr_schedule="linear")
    model = build_kl_ppo(env=EnvParams(), ppo=ppo, seed=0)
    seen = []

    class Record(BaseCallback):
        def _on_rollout_start(self) -> None:  # after the previous update
            seen.append(self.model.policy.optimizer.param_groups[0]["lr"])

        def _on_step(self) -> bool:
            return True

    model.learn(total_timesteps=256, callback=Record())  # 4 updates of 64 steps each
    seen.append(model.policy.optimizer.param_groups[0]["lr"])
    # the first entry is Adam's initial lr; update k ran with the progress left after 64 k steps
    assert seen[1:] == pytest.approx([1e-3 * (1 - 64 * k / 256) for k in (1, 2, 3, 4)])
    const = build_kl_ppo(env=EnvParams(), ppo=replace(ppo, lr_schedule="constant"), seed=0)
    const.learn(total_timesteps=128)
    assert const.policy.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)


def test_unknown_schedule_is_rejected_with_one_line():
    with pytest.raises(ParamsError, match=r"train_gcpo\.ppo\.lr_schedule = 'cosine' is not allowed"):
        parse(PPOParams, {"lr_schedule": "cosine"}, prefix="train_gcpo.ppo")
