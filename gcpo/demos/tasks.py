"""Demonstrations on the tasks beside the F-16 (:mod:`gcpo.tasks`), in the same set format.

Each goal is flown once by the task's demonstrator (:func:`gcpo.tasks.make_demonstrator`) from
``reset(seed=episode_seed(seed, i), options={"goal": goal_i})``; the successes become the
demonstrations and every goal a tried row (reason ``success`` or ``timeout``: the tasks have no
crash), so the set has the F-16 sets' layout with the task's widths (Reach: observation 6, goal 3,
action 3; PointMaze: 4, 2, 2). The same goals and seed give the same bytes.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from gcpo.demos.dataset import DemoSet
from gcpo.demos.rollout import Episode, episode_seed
from gcpo.tasks import make_demonstrator, make_goal_env, task_of


def fly_task_episode(env: Any, demo: Any, goal: np.ndarray, *, index: int, seed: int) -> Episode:
    """One episode of ``demo`` on ``env`` towards ``goal``, with its trajectory."""
    obs, info = env.reset(seed=seed, options={"goal": np.asarray(goal, dtype=np.float64)})
    demo.reset()
    rows = {k: [np.asarray(v, np.float32)] for k, v in obs.items()}
    actions = []
    while True:
        a = np.asarray(demo(obs), dtype=np.float32)
        obs, _, term, trunc, info = env.step(a)
        actions.append(np.clip(a, -1.0, 1.0))
        for k, v in obs.items():
            rows[k].append(np.asarray(v, np.float32))
        if term or trunc:
            break
    success = bool(info["is_success"])
    return Episode(
        index=int(index), seed=int(seed), goal=np.asarray(goal, np.float64), success=success,
        length=len(actions), reason="success" if success else "timeout",
        observation=np.array(rows["observation"]), achieved_goal=np.array(rows["achieved_goal"]),
        desired_goal=np.array(rows["desired_goal"]), actions=np.array(actions, np.float32),
    )  # fmt: skip


def collect_task_demos(env_kwargs: Mapping[str, Any], goals: np.ndarray, *, seed: int,
                       meta: Mapping[str, Any] | None = None,
                       progress: Callable[[int, int], None] | None = None) -> DemoSet:
    """The demonstrator of the task ``env_kwargs`` name flown on every goal (module doc)."""
    task = task_of(env_kwargs)
    if task == "vvc":
        raise ValueError("env_kwargs name no task of gcpo.tasks; allowed: 'reach' or 'pointmaze' "
                         "(the F-16's demonstrations are gcpo.demos.collect's)")
    env = make_goal_env(env_kwargs)
    try:
        demo = make_demonstrator(env)
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, env.goal_dim)
        episodes = []
        for i, goal in enumerate(goals):
            episodes.append(fly_task_episode(env, demo, goal, index=i, seed=episode_seed(seed, i)))
            if progress is not None:
                progress(i + 1, len(goals))
    finally:
        env.close()
    info = {"task": task, "env_kwargs": dict(env_kwargs), "seed": int(seed), **dict(meta or {})}
    return DemoSet.from_episodes(episodes, source="pid", meta=info)
