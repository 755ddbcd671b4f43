"""What the tasks' envs share: the goal a reset takes, the seeding of the wrapped simulator, the
step's argument checks and the episode's path."""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np

from gcpo.tasks.path import EpisodePath

GoalSource = Callable[[np.random.Generator], "np.ndarray | None"]


def check_real(name: str, value: Any, ok: Callable[[float], bool], allowed: str) -> float:
    """``value`` as a float, or a one-line error naming ``name``, the value and what is allowed."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}={value!r} is not a number; allowed: {allowed}")
    if not (math.isfinite(float(value)) and ok(float(value))):
        raise ValueError(f"{name}={value!r}; allowed: {allowed}")
    return float(value)


def check_steps(max_episode_steps: Any, minimum: int) -> int:
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < minimum:
        raise ValueError(f"max_episode_steps={max_episode_steps!r}; allowed: an integer >= {minimum}")
    return int(max_episode_steps)


class TaskEnv(gym.Env):
    """The part of a task env that is not its simulator: ``goal``, :meth:`set_goal_source`, the
    wrapped simulator's seed, the per-episode state and the checked action."""

    metadata = {"render_modes": []}
    goal_dim: int
    action_dim: int

    def _init_episode_state(self, max_episode_steps: int) -> None:
        self.max_episode_steps = max_episode_steps
        self._goal = np.zeros(self.goal_dim)
        self._goal_source: GoalSource | None = None
        self._path: EpisodePath | None = None
        self._t = 0
        self._done = True
        self._seeded = False

    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    def set_goal_source(self, source: GoalSource | None) -> None:
        """Where the next resets take their goals from (``None``: the task's own draw)."""
        self._goal_source = source

    her_goal_center: np.ndarray
    her_goal_scale: np.ndarray

    def her_state_features(self, s: np.ndarray) -> np.ndarray:  # pragma: no cover - each task has its own
        raise NotImplementedError

    def her_observation(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The (batched) observation as SAC + HER sees it: the goal-free state features
        (:meth:`her_state_features`) and the goals scaled by ``her_goal_center``/``her_goal_scale``."""
        c, k = self.her_goal_center, self.her_goal_scale
        return {
            "observation": self.her_state_features(np.asarray(obs["observation"], dtype=np.float64)).astype(np.float32),
            "achieved_goal": ((np.asarray(obs["achieved_goal"], dtype=np.float64) - c) / k).astype(np.float32),
            "desired_goal": ((np.asarray(obs["desired_goal"], dtype=np.float64) - c) / k).astype(np.float32),
        }

    def her_unscale_goal(self, u: np.ndarray) -> np.ndarray:
        """A goal of :meth:`her_observation` back in the env's units."""
        return np.asarray(u, dtype=np.float64) * self.her_goal_scale + self.her_goal_center

    def _inner_seed(self, seed: int | None) -> int | None:
        """The seed for the wrapped simulator's reset: ``seed`` when given; at the first reset
        without one, one drawn from this env's generator (so ``reset(seed=s)`` once fixes the
        episodes after it); afterwards None (the simulator goes on with its own generator)."""
        inner = seed if seed is not None else (None if self._seeded else int(self.np_random.integers(2**31)))
        self._seeded = True
        return inner

    def _start_episode(self, achieved_goal: np.ndarray):
        """A new path holding the reset's achieved goal; its view for the reset's info."""
        self._path = EpisodePath(self.max_episode_steps + 1, self.goal_dim)
        self._t = 0
        self._done = False
        return self._path.append(achieved_goal)

    def _checked_action(self, action: Any) -> np.ndarray:
        if self._done:
            raise RuntimeError("step() called on a finished episode; allowed: call reset() first")
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != (self.action_dim,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action={action!r}; allowed: {self.action_dim} finite numbers in [-1, 1]")
        return np.clip(a, -1.0, 1.0)

    def _end_step(self, achieved_goal: np.ndarray, success: bool):
        """Record the step: its path view, ``terminated`` (success) and ``truncated`` (the cap)."""
        self._t += 1
        view = self._path.append(achieved_goal)
        terminated = bool(success)
        truncated = not terminated and self._t >= self.max_episode_steps
        self._done = terminated or truncated
        return view, terminated, truncated
