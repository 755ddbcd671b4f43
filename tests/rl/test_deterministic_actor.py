"""The actor-only deterministic action equals SB3's ``_predict(deterministic=True)`` bit for bit."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from gcpo.rl.policies import deterministic_actor, make_policy_kwargs


def _policy(use_sde: bool, squash: bool = False) -> ActorCriticPolicy:
    th.manual_seed(0)
    obs = spaces.Box(-np.inf, np.inf, shape=(19,), dtype=np.float32)
    act = spaces.Box(np.array([-1, -1, -1, 0], np.float32), np.ones(4, np.float32))
    kw = make_policy_kwargs(log_std_init=-1.6)
    if squash:
        kw["squash_output"] = True
    return ActorCriticPolicy(obs, act, lambda _: 3e-4, use_sde=use_sde, **kw)


@pytest.mark.parametrize("use_sde", [False, True])
def test_actor_equals_predict(use_sde):
    policy = _policy(use_sde)
    policy.set_training_mode(False)
    actor = deterministic_actor(policy)
    assert actor is not None
    x = th.as_tensor(np.random.default_rng(1).normal(size=(257, 19)).astype(np.float32))
    with th.no_grad():
        ref = policy._predict(x, deterministic=True)
        assert th.equal(actor(x), ref)
        assert th.equal(actor(x[:1]), policy._predict(x[:1], deterministic=True))


def test_squashed_policy_has_no_shortcut():
    assert deterministic_actor(_policy(use_sde=True, squash=True)) is None
