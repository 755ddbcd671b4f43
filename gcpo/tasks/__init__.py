"""Goal-conditioned tasks beside the F-16 (paper appendix D): PandaReach and PointMaze.

Each task module gives what the velocity-vector task (:mod:`gcpo.envs`) gives for the F-16, in
the same shapes: a goal-conditioned env with a ``Dict`` observation (``observation``,
``achieved_goal``, ``desired_goal``) and both rewards (the env's own Markovian one, MR, and a
non-Markovian one, NMR, that judges the episode's path), its ``compute_reward`` for relabelled
goals, a demonstrator that succeeds under either reward, and the policy's flat encoding of the
observation.

| task | env | NMR | demonstrator |
|------|-----|-----|--------------|
| ``reach`` | :class:`gcpo.tasks.reach.ReachGoalEnv` (panda-gym's ``PandaReach-v3`` on PyBullet, ``distance_threshold`` 0.01) | pass the goal's waypoint, then reach the goal | proportional controller (via the waypoint under NMR) |
| ``pointmaze`` | :class:`gcpo.tasks.pointmaze.PointMazeGoalEnv` (Gymnasium-Robotics' ``PointMaze_Large_Diverse_G-v3`` on MuJoCo, 45 goal cells) | reach the goal, move away, come back | shortest path over the maze cells plus a PD controller |

Every part of the library that builds an env from keyword arguments (the training vec envs, their
worker processes) goes through :func:`make_goal_env`: the kwargs of the F-16 task have no
``task`` key, those of another task name it (``{"task": "reach", "reward_type": "NMR"}``). A
task env carries its policy encoding (``encode_observation``, ``n_policy_features``), which
:class:`gcpo.envs.PolicyObservation` uses in place of the F-16's.

The simulators are the optional extra ``tasks`` (``pip install -e .[tasks]``; the ``dev`` extra
has it); importing a task module without it raises one line that says so.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym

TASKS: tuple[str, ...] = ("vvc", "reach", "pointmaze")
"""the task names: ``vvc`` (the F-16, :mod:`gcpo.envs`) and the two of this package"""

__all__ = [
    "TASKS", "goal_axes", "make_demonstrator", "make_goal_env", "missing_extra", "sample_task_goals", "task_class",
    "task_of",
]


def task_of(env_kwargs: Mapping[str, Any]) -> str:
    """The task an env's kwargs name (``vvc`` when they name none)."""
    task = env_kwargs.get("task", "vvc")
    if task not in TASKS:
        raise ValueError(f"task={task!r}; allowed: one of {list(TASKS)}")
    return task


def make_goal_env(env_kwargs: Mapping[str, Any]) -> gym.Env:
    """The goal-conditioned env the kwargs describe: the F-16's
    (:class:`gcpo.envs.VelocityVectorControlEnv`) without a ``task`` key, else that task's, built
    with the other kwargs."""
    kw = dict(env_kwargs)
    task = task_of(kw)
    kw.pop("task", None)
    if task == "reach":
        from gcpo.tasks.reach import ReachGoalEnv

        return ReachGoalEnv(**kw)
    if task == "pointmaze":
        from gcpo.tasks.pointmaze import PointMazeGoalEnv

        return PointMazeGoalEnv(**kw)
    from gcpo.envs.vvc_env import VelocityVectorControlEnv

    return VelocityVectorControlEnv(**kw)


def task_class(task: str) -> type:
    """The env class of a task of this package (its ``goal_dim``, ``action_dim`` and
    ``n_policy_features`` without starting its simulator)."""
    if task == "reach":
        from gcpo.tasks.reach import ReachGoalEnv

        return ReachGoalEnv
    if task == "pointmaze":
        from gcpo.tasks.pointmaze import PointMazeGoalEnv

        return PointMazeGoalEnv
    raise ValueError(f"task={task!r}; allowed: 'reach' or 'pointmaze' (the F-16 is gcpo.envs')")


def goal_axes(task: str) -> list[tuple[str, str, float, float]]:
    """The goal's axes of a task of this package, for tables and figures: ``(column, label, low,
    high)`` per coordinate (metres; the desired goals lie in ``[low, high]``)."""
    if task == "reach":
        from gcpo.tasks.reach import GOAL_HIGH, GOAL_LOW

        lo, hi = GOAL_LOW, GOAL_HIGH
    elif task == "pointmaze":
        from gcpo.tasks.pointmaze import goal_bounds

        lo, hi = goal_bounds()
    else:
        raise ValueError(f"task={task!r}; allowed: 'reach' or 'pointmaze' (the F-16's axes are gcpo.envs')")
    return [(c, f"{c} [m]", float(a), float(b)) for c, a, b in zip("xyz", lo, hi)]


def sample_task_goals(env_kwargs: Mapping[str, Any], rng: Any, n: int) -> Any:
    """``n`` goals of the task's desired distribution (its env's ``sample_desired_goals``)."""
    env = make_goal_env(env_kwargs)
    try:
        return env.sample_desired_goals(rng, n)
    finally:
        env.close()


def missing_extra(package: str, error: ImportError) -> ImportError:
    """The one-line error for a task whose simulator package is not installed."""
    return ImportError(
        f"the {package!r} package is not installed ({error}); the reach and pointmaze tasks need the "
        f"'tasks' extra: pip install -e '.[tasks]'"
    )


def make_demonstrator(env: gym.Env) -> Any:
    """The demonstrator of a task env (:class:`gcpo.tasks.reach.ReachDemonstrator`,
    :class:`gcpo.tasks.pointmaze.MazeDemonstrator`): a callable on the raw observation, with a
    ``reset()`` for every episode, that succeeds under the env's reward."""
    from gcpo.tasks.pointmaze import MazeDemonstrator, PointMazeGoalEnv
    from gcpo.tasks.reach import ReachDemonstrator, ReachGoalEnv

    inner = env.unwrapped
    if isinstance(inner, ReachGoalEnv):
        return ReachDemonstrator(inner)
    if isinstance(inner, PointMazeGoalEnv):
        return MazeDemonstrator(inner)
    raise TypeError(f"{type(inner).__name__} is no env of gcpo.tasks; allowed: ReachGoalEnv, PointMazeGoalEnv "
                    "(the F-16's demonstrators are gcpo.demos.pid's)")
