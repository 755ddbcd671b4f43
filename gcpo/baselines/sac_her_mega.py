"""SAC + HER + MEGA: the off-policy goal-conditioned baseline of the paper's Table 2.

SB3's ``SAC`` with its ``HerReplayBuffer`` (``future`` relabelling) learns on the *Markovian*
reward, which is the only one HER can relabel (the env's ``compute_reward``); each episode's
behavioural goal is chosen by MEGA from the achieved goals in the replay buffer (a Gaussian
mixture refitted every ``refit_every`` steps, the lowest-density of ``n_candidates`` draws).
Scored afterwards like every method, under NMR success too.

HER needs the goal-free part of the observation apart from the goals, so the policy sees
:class:`GoalDictNormalizer`'s dict: the state features of :func:`gcpo.envs.encode_observation`
(indices 0-10, no goal terms; of each stacked state with the env's ``frame_stack``,
:func:`gcpo.envs.goal_free_features`) and the goals scaled to O(1); ``compute_reward`` undoes the
scaling and calls the env's Markovian reward.

On the tasks of :mod:`gcpo.tasks` (env kwargs with a ``task`` key) the same baseline runs on the
task env's own view (``her_observation``: its goal-free state features and scaled goals) and
keeps the reward the kwargs name: under NMR, HER relabels with the task's path-judged
``compute_reward`` (the step infos carry the path), the paper's Table 7 setting.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from gcpo.curriculum import GoalBuffer, MegaSampler
from gcpo.envs import N_STATE_FEATURES, VelocityVectorControlEnv, goal_free_features
from gcpo.envs.encoding import STATE_DIM
from gcpo.tasks import make_goal_env, task_of

GOAL_CENTER = np.array([200.0, 0.0, 0.0])
"""centre of the goal scaling (v [m/s], mu [deg], chi [deg])"""
GOAL_SCALE = np.array([100.0, 90.0, 180.0])
"""half-width of the goal scaling"""


def scale_goal(g: np.ndarray) -> np.ndarray:
    return ((np.asarray(g, dtype=np.float64) - GOAL_CENTER) / GOAL_SCALE).astype(np.float32)


def unscale_goal(u: np.ndarray) -> np.ndarray:
    return np.asarray(u, dtype=np.float64) * GOAL_SCALE + GOAL_CENTER


def normalize_goal_obs(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The (batched) env observation as the SAC policy sees it."""
    feats = goal_free_features(obs)
    return {
        "observation": feats,
        "achieved_goal": scale_goal(obs["achieved_goal"]),
        "desired_goal": scale_goal(obs["desired_goal"]),
    }


class GoalDictNormalizer(gym.ObservationWrapper):
    """Goal-free state features plus scaled goals, with a matching ``compute_reward`` (a task
    env's own ``her_observation`` and goal scaling where it has them)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)  # noqa: E731
        self._task_view = getattr(env.unwrapped, "her_observation", None)
        if self._task_view is not None:
            probe = self._task_view({k: np.zeros(sp.shape) for k, sp in env.observation_space.spaces.items()})
            self.observation_space = spaces.Dict({k: box(v.shape[-1]) for k, v in probe.items()})
            self.unscale = env.unwrapped.her_unscale_goal  # the task's inverse of its own scaling
            return
        k = env.observation_space["observation"].shape[0] // STATE_DIM  # stacked states
        self.observation_space = spaces.Dict(
            {"observation": box(N_STATE_FEATURES * k), "achieved_goal": box(3), "desired_goal": box(3)}
        )

    def observation(self, observation):
        if self._task_view is not None:
            return self._task_view(observation)
        return normalize_goal_obs(observation)

    def unscale(self, u: np.ndarray) -> np.ndarray:
        """A scaled goal in the env's units (a task env's own inverse replaces this)."""
        return unscale_goal(u)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.env.unwrapped.compute_reward(self.unscale(achieved_goal), self.unscale(desired_goal), info)


class MegaGoalCallback(BaseCallback):
    """Choose each new episode's behavioural goal by MEGA over the replay buffer's achieved goals."""

    def __init__(
        self,
        *,
        low: np.ndarray,
        high: np.ndarray,
        rng: np.random.Generator,
        refit_every: int = 5000,
        n_fit: int = 2000,
        n_components: int = 3,
        n_candidates: int = 20,
        min_goals: int = 100,
        reg_covar: float = 1e-3,
        unscale: Any = unscale_goal,
    ) -> None:
        super().__init__(verbose=0)
        self.unscale = unscale
        self.rng = rng
        self.refit_every = refit_every
        self.n_fit = n_fit
        self.sampler = MegaSampler(
            low=low, high=high, rng=rng, n_components=n_components, min_goals=min_goals,
            n_candidates=n_candidates, reg_covar=reg_covar,
        )
        self._queue: list[np.ndarray] = []
        self._last_fit = -(10**9)
        self.n_refits = 0

    def _next_goal(self, _rng: np.random.Generator) -> np.ndarray:
        if not self._queue:
            self._queue = list(self.sampler.sample(64))
        return self._queue.pop()

    def _on_training_start(self) -> None:
        for env in self.training_env.get_attr("unwrapped"):
            env.set_goal_source(self._next_goal)

    def _refit(self) -> None:
        rb = self.model.replay_buffer
        n = rb.buffer_size if rb.full else rb.pos
        if n == 0:
            return
        idx = self.rng.integers(0, n, size=min(self.n_fit, n))
        ag = rb.next_observations["achieved_goal"][idx, 0]
        buf = GoalBuffer(goal_dim=len(self.sampler.low))
        buf.add(np.clip(self.unscale(ag), self.sampler.low, self.sampler.high))
        self.sampler.update(buf)
        self._queue.clear()
        self.n_refits += 1

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last_fit >= self.refit_every:
            self._last_fit = self.num_timesteps
            self._refit()
        return True


def make_sac_env(env_kwargs: dict[str, Any], n_envs: int, seed: int) -> DummyVecEnv:
    """Markovian-reward envs for HER (the F-16's reward type is forced to MR; a task of
    :mod:`gcpo.tasks` keeps the reward its kwargs name)."""
    kw = dict(env_kwargs) if task_of(env_kwargs) != "vvc" else dict(env_kwargs, reward_type="MR")

    def make(i: int):
        def _f():
            env = GoalDictNormalizer(Monitor(make_goal_env(kw)))
            env.reset(seed=seed + i)
            return env

        return _f

    venv = DummyVecEnv([make(i) for i in range(n_envs)])
    venv.seed(seed)
    return venv


def train_sac_her_mega(
    *,
    env_kwargs: dict[str, Any],
    total_steps: int,
    seed: int,
    n_envs: int = 4,
    learning_starts: int = 2000,
    batch_size: int = 512,
    buffer_size: int = 1_000_000,
    gradient_steps: int = 1,
    train_freq: int = 4,
    lr: float = 3e-4,
    gamma: float = 0.995,
    n_sampled_goal: int = 4,
    mega: dict[str, Any] | None = None,
    callback: BaseCallback | None = None,
) -> SAC:
    """Train SAC + HER (future, k=n_sampled_goal) with MEGA behavioural goals.

    ``learning_starts`` is raised to one full episode per env if it is lower: HER cannot sample
    before an episode has ended.
    """
    import torch

    torch.set_num_threads(1)
    venv = make_sac_env(env_kwargs, n_envs, seed)
    # HER samples only from finished episodes: wait for at least one full episode per env
    inner = venv.envs[0].unwrapped
    learning_starts = max(learning_starts, n_envs * (int(inner.max_episode_steps) + 1))
    her_kwargs: dict[str, Any] = {"n_sampled_goal": n_sampled_goal, "goal_selection_strategy": "future"}
    if task_of(env_kwargs) == "vvc":
        space = VelocityVectorControlEnv(**dict(env_kwargs, reward_type="MR"), simulator=_NoSim()).goal_space
        low, high = space.low_array, space.high_array
    else:
        low, high = inner.goal_low, inner.goal_high
        if inner.reward_type == "NMR":
            her_kwargs["copy_info_dict"] = True  # the task's NMR compute_reward reads the path in the infos
    model = SAC(
        policy="MultiInputPolicy",
        env=venv,
        learning_rate=lr,
        buffer_size=buffer_size,
        learning_starts=learning_starts,
        batch_size=batch_size,
        gamma=gamma,
        train_freq=train_freq,
        gradient_steps=gradient_steps,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=her_kwargs,
        policy_kwargs={"net_arch": [128, 128], "activation_fn": torch.nn.Tanh},
        seed=seed,
        verbose=0,
        device="cpu",
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's verbose-0 logger, without its empty temp folder
    mega_cb = MegaGoalCallback(low=low, high=high, rng=np.random.default_rng(seed), unscale=venv.envs[0].unscale,
                               **(mega or {}))
    cbs: list[BaseCallback] = [mega_cb] + ([callback] if callback is not None else [])
    model.learn(total_timesteps=total_steps, callback=cbs, progress_bar=False)
    model.mega_callback = mega_cb  # type: ignore[attr-defined]
    return model


class SACHERPolicy:
    """Act with a trained SAC on raw (batched) env observations, deterministically (``view``: the
    observation as SAC sees it; default the F-16's, :func:`normalize_goal_obs`; a task env's
    ``her_observation`` for a task)."""

    def __init__(self, model: SAC, view: Any = normalize_goal_obs) -> None:
        self.model = model
        self.view = view

    def reset(self) -> None:
        """Nothing to reset (the evaluators call it per episode)."""

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        act, _ = self.model.predict(self.view(obs), deterministic=True)
        return act


class _NoSim:
    """Stands in for JSBSim where only the env's goal space is read (never stepped)."""

    trim_action = np.zeros(4)

    def reset(self) -> np.ndarray:  # pragma: no cover
        raise RuntimeError("not a simulator")

    def step(self, action: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise RuntimeError("not a simulator")
