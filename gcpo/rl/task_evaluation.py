"""Evaluate a policy on pinned goals of a task of :mod:`gcpo.tasks` (Reach, PointMaze).

Each goal is flown once, from ``reset(seed=seed + i, options={"goal": g})``, under the reward the
kwargs name: success is the env's own ``info["is_success"]`` at the episode's end (MR: the goal
reached; NMR: the task's path condition met), the length its number of steps. The F-16's
evaluation (both rewards from one rollout, its termination reasons) is :mod:`gcpo.rl.evaluation`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from gcpo.tasks import make_goal_env, task_of


@dataclass
class TaskEvalResult:
    """Per-goal results of :func:`evaluate_task_goals` (arrays of length ``n``)."""

    goals: np.ndarray
    """(n, goal_dim) the goals, in order"""
    success: np.ndarray
    """(n,) bool: the env's success at the episode's end"""
    length: np.ndarray
    """(n,) int: steps flown"""
    final_distance: np.ndarray
    """(n,) distance from the last achieved goal to the goal"""

    def summary(self) -> dict[str, Any]:
        ok = self.success
        return {
            "n_goals": int(len(ok)),
            "success_pct": float(100.0 * ok.mean()) if len(ok) else None,
            "length_mean_success": float(self.length[ok].mean()) if ok.any() else None,
        }


def evaluate_task_goals(policy_or_model: BasePolicy | BaseAlgorithm | Any, goals: np.ndarray, *,
                        env_kwargs: Mapping[str, Any], deterministic: bool = True, seed: int = 0) -> TaskEvalResult:
    """Fly every goal once with ``policy_or_model`` (an SB3 policy or model on the task's policy
    encoding, or a demonstrator: a callable on the raw observation with ``reset()``)."""
    if task_of(env_kwargs) == "vvc":
        raise ValueError("env_kwargs name no task of gcpo.tasks; allowed: 'reach' or 'pointmaze' "
                         "(the F-16 is evaluated by gcpo.rl.evaluation.evaluate_policy_on_goals)")
    env = make_goal_env(env_kwargs)
    policy = policy_or_model.policy if isinstance(policy_or_model, BaseAlgorithm) else policy_or_model
    encode = env.encode_observation
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, env.goal_dim)
    n = len(goals)
    success = np.zeros(n, dtype=bool)
    length = np.zeros(n, dtype=np.int64)
    final = np.zeros(n)
    try:
        for i, goal in enumerate(goals):
            obs, info = env.reset(seed=int(seed) + i, options={"goal": goal})
            if not isinstance(policy, BasePolicy):
                policy.reset()
            while True:
                if isinstance(policy, BasePolicy):
                    action, _ = policy.predict(encode(obs), deterministic=deterministic)
                else:
                    action = policy(obs)
                obs, _, term, trunc, info = env.step(action)
                length[i] += 1
                if term or trunc:
                    break
            success[i] = bool(info["is_success"])
            final[i] = float(info["distance"])
    finally:
        env.close()
    return TaskEvalResult(goals=goals, success=success, length=length, final_distance=final)
