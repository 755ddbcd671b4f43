import numpy as np
import pytest
import torch as th
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv

from gcpo.envs import N_FEATURES, VelocityVectorControlEnv
from gcpo.rl.policies import (
    ScaleReward,
    base_vec_env,
    make_policy_kwargs,
    make_vec_env,
    set_goal_sources,
    set_log_std,
    vvc_envs,
)


def _roll(venv, n=30):
    venv.reset()
    act = np.tile(vvc_envs(venv)[0].trim_action, (venv.num_envs, 1))
    rewards = []
    for _ in range(n):
        _, r, _, _ = venv.step(act)
        rewards.append(r.copy())
    return np.asarray(rewards)


def test_make_vec_env_structure_and_reward_scale(env_kwargs):
    venv = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=7)
    assert isinstance(venv, DummyVecEnv) and venv.num_envs == 2
    assert venv.observation_space.shape == (N_FEATURES,)
    assert isinstance(venv.envs[0], Monitor)
    assert all(isinstance(e, VelocityVectorControlEnv) for e in vvc_envs(venv))

    scaled = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=7, reward_scale=0.01)
    assert isinstance(scaled, ScaleReward) and base_vec_env(scaled).num_envs == 2
    r1, r2 = _roll(venv), _roll(scaled)
    assert np.any(r1 != 0)
    np.testing.assert_allclose(r2, 0.01 * r1)
    with pytest.raises(ValueError):
        make_vec_env(env_kwargs=env_kwargs, n_envs=1, seed=0, reward_scale=0.0)


def test_goal_source_reaches_every_env(env_kwargs):
    goal = np.array([200.0, 1.0, -2.0])
    venv = make_vec_env(env_kwargs=env_kwargs, n_envs=3, seed=0, goal_source=lambda rng: goal)
    venv.reset()
    for e in vvc_envs(venv):
        np.testing.assert_array_equal(e.goal, goal)
    set_goal_sources(venv, None)
    venv.reset()
    assert not any(np.array_equal(e.goal, goal) for e in vvc_envs(venv))


def test_policy_kwargs_and_set_log_std(spaces):
    obs_space, act_space = spaces
    pol = ActorCriticPolicy(obs_space, act_space, lambda _: 1e-3, **make_policy_kwargs())
    assert [m.out_features for m in pol.mlp_extractor.policy_net if isinstance(m, th.nn.Linear)] == [128, 128]
    assert [m.out_features for m in pol.mlp_extractor.value_net if isinstance(m, th.nn.Linear)] == [128, 128]
    assert any(isinstance(m, th.nn.Tanh) for m in pol.mlp_extractor.policy_net)
    set_log_std(pol, -1.6)
    assert th.all(pol.log_std == -1.6)
    dist = pol.get_distribution(th.zeros(2, N_FEATURES))
    np.testing.assert_allclose(dist.distribution.stddev.detach().numpy(), np.exp(-1.6), rtol=1e-6)
