"""The rollouts' forward pass (gcpo.rl.policies.rollout_forward) equals SB3's
``ActorCriticPolicy.forward`` bit for bit, random numbers included, and KL-PPO trains the same
model with it as without it."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

import gcpo.rl.policies as policies
from gcpo.rl import KLRegularizedPPO, make_policy_kwargs, make_vec_env
from gcpo.rl.policies import rollout_forward

from .conftest import ENV_KWARGS


def _policy(use_sde: bool, **extra) -> ActorCriticPolicy:
    th.manual_seed(0)
    obs = spaces.Box(-np.inf, np.inf, shape=(19,), dtype=np.float32)
    act = spaces.Box(np.array([-1, -1, -1, 0], np.float32), np.ones(4, np.float32))
    kw = {**make_policy_kwargs(log_std_init=-1.6), **extra}
    return ActorCriticPolicy(obs, act, lambda _: 3e-4, use_sde=use_sde, **kw)


@pytest.mark.parametrize("use_sde", [False, True])
@pytest.mark.parametrize("rows", [1, 16, 7])
@pytest.mark.parametrize("deterministic", [False, True])
def test_equals_sb3_forward(use_sde, rows, deterministic):
    policy = _policy(use_sde)
    if use_sde:
        policy.reset_noise(16)  # one exploration matrix per env of a 16-env rollout
    fast = rollout_forward(policy)
    assert fast is not None
    x = th.as_tensor(np.random.default_rng(1).normal(size=(rows, 19)).astype(np.float32))
    with th.no_grad():
        th.manual_seed(5)
        want = policy(x, deterministic=deterministic)
        state = th.get_rng_state()
        th.manual_seed(5)
        got = fast(x, deterministic=deterministic)
        assert th.equal(th.get_rng_state(), state)  # the same random numbers drawn
    for w, g in zip(want, got):
        assert w.shape == g.shape and w.dtype == g.dtype
        assert th.equal(w, g)


@pytest.mark.parametrize(
    "extra",
    [{"activation_fn": th.nn.ReLU}, {"squash_output": True}, {"use_expln": True}, {"full_std": False}],
    ids=["relu", "squash", "expln", "not-full-std"],
)
def test_no_shortcut_where_it_would_not_be_exact(extra):
    use_sde = "activation_fn" not in extra
    assert rollout_forward(_policy(use_sde, **extra)) is None


def test_no_shortcut_for_a_subclass_that_computes_otherwise():
    class Other(ActorCriticPolicy):
        def forward(self, obs, deterministic=False):
            return super().forward(obs, deterministic)

    obs = spaces.Box(-np.inf, np.inf, shape=(19,), dtype=np.float32)
    act = spaces.Box(-np.ones(4, np.float32), np.ones(4, np.float32))
    assert rollout_forward(Other(obs, act, lambda _: 3e-4, **make_policy_kwargs())) is None


@pytest.mark.parametrize("use_sde", [False, True])
def test_kl_ppo_trains_the_same_model_with_and_without_it(use_sde, monkeypatch):
    def train() -> dict[str, th.Tensor]:
        venv = make_vec_env(env_kwargs=ENV_KWARGS, n_envs=4, seed=3, reward_scale=0.01)
        model = KLRegularizedPPO(
            "MlpPolicy", venv, kl_coef=0.01, n_steps=64, batch_size=128, n_epochs=2, use_sde=use_sde,
            policy_kwargs=make_policy_kwargs(log_std_init=-1.6), seed=3, device="cpu",
        )  # fmt: skip
        model.learn(total_timesteps=4 * 64 * 3)
        return model.policy.state_dict()

    used = []
    real = policies.rollout_forward
    monkeypatch.setattr(policies, "rollout_forward", lambda p: used.append(1) or real(p))
    fast = train()
    assert used
    monkeypatch.setattr(policies, "rollout_forward", lambda p: None)
    slow = train()
    assert fast.keys() == slow.keys()
    for k in fast:
        assert th.equal(fast[k], slow[k]), k
