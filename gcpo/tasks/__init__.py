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

The simulators are the optional extra ``tasks`` (``pip install -e .[tasks]``; the ``dev`` extra
has it); importing a task module without it raises one line that says so.
"""

from __future__ import annotations

TASKS: tuple[str, ...] = ("vvc", "reach", "pointmaze")
"""the task names: ``vvc`` (the F-16, :mod:`gcpo.envs`) and the two of this package"""

__all__ = ["TASKS", "missing_extra"]


def missing_extra(package: str, error: ImportError) -> ImportError:
    """The one-line error for a task whose simulator package is not installed."""
    return ImportError(
        f"the {package!r} package is not installed ({error}); the reach and pointmaze tasks need the "
        f"'tasks' extra: pip install -e '.[tasks]'"
    )
