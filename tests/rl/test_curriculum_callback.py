import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback

from gcpo.rl.curriculum_callback import CurriculumCallback
from gcpo.rl.kl_ppo import KLRegularizedPPO
from gcpo.rl.policies import make_policy_kwargs, make_vec_env, vvc_envs

from .conftest import SPACE

curriculum_mod = pytest.importorskip("gcpo.curriculum")

EXPERT_GOALS = np.array([[180.0, 1.0, 2.0], [220.0, -1.0, -3.0], [205.0, 2.0, 4.0]])


class EpisodeGoals(BaseCallback):
    """Record (timestep, desired goal) of every episode that starts during training."""

    def __init__(self) -> None:
        super().__init__()
        self.starts: list[tuple[int, np.ndarray]] = []

    def _on_step(self) -> bool:
        envs = vvc_envs(self.training_env)
        for i, done in enumerate(self.locals["dones"]):
            if done:  # auto-reset already drew the next episode's goal
                self.starts.append((self.num_timesteps, envs[i].goal))
        return True


def _curriculum():
    sampler = curriculum_mod.make_sampler(
        "expert", low=np.array(SPACE[0]), high=np.array(SPACE[1]), rng=np.random.default_rng(0), expert_goals=EXPERT_GOALS
    )
    return curriculum_mod.Curriculum(sampler=sampler, kappa=0.9)


def test_callback_installs_curriculum_goals_in_training_episodes(bc_policy, env_kwargs):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=4, seed=0, reward_scale=0.01)
    model = KLRegularizedPPO(
        "MlpPolicy", env, n_steps=64, batch_size=128, n_epochs=1, seed=0, policy_kwargs=make_policy_kwargs()
    )
    model.load_pretrained(bc_policy, log_std=-2.0)
    curriculum = _curriculum()
    cb = CurriculumCallback(
        curriculum=curriculum, env_kwargs=env_kwargs, eval_freq=256, n_eval_goals=6, seed=3, n_eval_envs=3, goal_batch=16
    )
    recorder = EpisodeGoals()
    model.learn(512, callback=[cb, recorder])

    # evaluated at the start and after every 256 steps
    assert [h["timesteps"] for h in cb.history] == [0, 256]
    assert curriculum.n_evaluations == 2
    for h in cb.history:
        assert 0.0 <= h["eval_success_rate"] <= 1.0
        assert h["n_recorded"] == round(h["eval_success_rate"] * 6)
        assert len(h["behaviour_goals"]) == 16
        assert all(any(np.allclose(g, e) for e in EXPERT_GOALS) for g in h["behaviour_goals"])
        assert h["behaviour_goal_difficulty"] > 0
    assert len(curriculum.buffer) == sum(h["n_recorded"] for h in cb.history)
    # every episode started during training has a curriculum (expert) goal as its desired goal
    assert len(recorder.starts) >= 8
    for _, goal in recorder.starts:
        assert any(np.array_equal(goal, e) for e in EXPERT_GOALS), goal
    assert cb.history[1]["goals_dealt"] > 0


def test_callback_with_a_density_curriculum(bc_policy, env_kwargs):
    sampler = curriculum_mod.make_sampler(
        "mega", low=np.array(SPACE[0]), high=np.array(SPACE[1]), rng=np.random.default_rng(0),
        n_components=1, min_goals=3, n_candidates=20,
    )
    curriculum = curriculum_mod.Curriculum(sampler=sampler, kappa=0.9)
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=1, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, n_steps=64, batch_size=128, n_epochs=1, seed=0, policy_kwargs=make_policy_kwargs())
    model.load_pretrained(bc_policy, log_std=-2.0)
    cb = CurriculumCallback(curriculum=curriculum, env_kwargs=env_kwargs, eval_freq=128, n_eval_goals=8, seed=0, goal_batch=8)
    model.learn(256, callback=cb)
    assert len(cb.history) == 2 and cb.history[0]["n_recorded"] >= 3
    assert sampler.ready
    goals = np.array([g for h in cb.history for g in h["behaviour_goals"]])
    assert np.all(goals >= np.array(SPACE[0]) - 1e-9) and np.all(goals <= np.array(SPACE[1]) + 1e-9)
