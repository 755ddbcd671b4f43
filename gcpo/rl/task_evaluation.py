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
    final_achieved: np.ndarray
    """(n, goal_dim) the last achieved goal"""

    def summary(self) -> dict[str, Any]:
        ok = self.success
        return {
            "n_goals": int(len(ok)),
            "success_pct": float(100.0 * ok.mean()) if len(ok) else None,
            "length_mean_success": float(self.length[ok].mean()) if ok.any() else None,
        }


class TaskEvaluator:
    """One evaluation env of a task, kept across calls (a curriculum evaluates often); see
    :func:`evaluate_task_goals` for what :meth:`evaluate` does. Close it when done."""

    def __init__(self, *, env_kwargs: Mapping[str, Any]) -> None:
        if task_of(env_kwargs) == "vvc":
            raise ValueError("env_kwargs name no task of gcpo.tasks; allowed: 'reach' or 'pointmaze' "
                             "(the F-16 is evaluated by gcpo.rl.evaluation.evaluate_policy_on_goals)")
        self.env_kwargs = dict(env_kwargs)
        self.env = make_goal_env(self.env_kwargs)
        self.goal_dim = int(self.env.goal_dim)

    def evaluate(self, policy_or_model: BasePolicy | BaseAlgorithm | Any, goals: np.ndarray, *,
                 deterministic: bool = True, seed: int = 0) -> TaskEvalResult:
        env = self.env
        policy = policy_or_model.policy if isinstance(policy_or_model, BaseAlgorithm) else policy_or_model
        encode = env.encode_observation
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, self.goal_dim)
        n = len(goals)
        success = np.zeros(n, dtype=bool)
        length = np.zeros(n, dtype=np.int64)
        final = np.zeros(n)
        achieved = np.zeros((n, self.goal_dim))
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
            achieved[i] = obs["achieved_goal"]
        return TaskEvalResult(goals=goals, success=success, length=length, final_distance=final,
                              final_achieved=achieved)

    def close(self) -> None:
        self.env.close()


def evaluate_task_goals(policy_or_model: BasePolicy | BaseAlgorithm | Any, goals: np.ndarray, *,
                        env_kwargs: Mapping[str, Any], deterministic: bool = True, seed: int = 0) -> TaskEvalResult:
    """Fly every goal once with ``policy_or_model`` (an SB3 policy or model on the task's policy
    encoding, or a demonstrator: a callable on the raw observation with ``reset()``), goal ``i``
    from ``reset(seed=seed + i)``."""
    evaluator = TaskEvaluator(env_kwargs=env_kwargs)
    try:
        return evaluator.evaluate(policy_or_model, goals, deterministic=deterministic, seed=seed)
    finally:
        evaluator.close()
