"""SAC + HER + MEGA (SB3's SAC and HerReplayBuffer) on the tasks beside the F-16: HER relabels with
the task's own compute_reward, under NMR from the path each step info carries."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")

from gcpo.baselines.sac_her_mega import GoalDictNormalizer, SACHERPolicy, make_sac_env, train_sac_her_mega  # noqa: E402
from gcpo.rl.task_evaluation import evaluate_task_goals  # noqa: E402
from gcpo.tasks import make_goal_env  # noqa: E402
from gcpo.tasks.path import PATH_KEY, PathView  # noqa: E402


def test_the_her_view_of_a_task_env():
    env = GoalDictNormalizer(make_goal_env({"task": "pointmaze"}))
    obs, _ = env.reset(seed=0)
    assert {k: v.shape for k, v in obs.items()} == {"observation": (4,), "achieved_goal": (2,), "desired_goal": (2,)}
    raw = env.unwrapped.goal
    np.testing.assert_allclose(env.unscale(obs["desired_goal"]), raw, rtol=1e-6)
    assert env.compute_reward(obs["desired_goal"], obs["desired_goal"], {}) == 1.0  # MR: at the goal
    venv = make_sac_env({"task": "pointmaze", "reward_type": "NMR"}, n_envs=1, seed=0)
    assert venv.envs[0].unwrapped.reward_type == "NMR"  # a task keeps its reward (the F-16 is forced to MR)
    venv.close()


@pytest.mark.slow
@pytest.mark.parametrize("reward_type", ["MR", "NMR"])
def test_sac_her_mega_trains_on_pointmaze(reward_type):
    kw = {"task": "pointmaze", "reward_type": reward_type, "max_episode_steps": 100}
    model = train_sac_her_mega(env_kwargs=kw, total_steps=1600, seed=0, n_envs=2, learning_starts=200,
                               batch_size=128, mega={"refit_every": 400, "min_goals": 10})
    rb = model.replay_buffer
    if reward_type == "NMR":  # HER keeps the step infos: the paths its compute_reward reads
        assert rb.copy_info_dict and all(isinstance(rb.infos[i][0][PATH_KEY], PathView) for i in range(rb.pos))
    batch = rb.sample(256, env=None)
    rewards = batch.rewards.numpy().ravel()
    assert set(np.unique(rewards)) <= {0.0, 1.0}
    if reward_type == "MR":
        assert rewards.max() == 1.0  # relabelled with goals the ball reached: successes
    assert model.mega_callback.n_refits >= 2
    env = make_goal_env(kw)
    goals = env.sample_desired_goals(np.random.default_rng(3), 4)
    res = evaluate_task_goals(SACHERPolicy(model, view=env.her_observation), goals, env_kwargs=kw)
    assert res.success.shape == (4,) and np.all(res.length >= 1)
    env.close()
