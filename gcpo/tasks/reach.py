"""Reach: panda-gym's ``PandaReach-v3`` (PyBullet) as a goal-conditioned task with MR and NMR.

The paper's change (appendix D): the success radius ``distance_threshold`` is 0.01 m instead of
panda-gym's 0.05. The arm is driven in end-effector space (``control_type="ee"``): an action in
``[-1, 1]^3`` moves the end effector's target by 0.05 m per unit. The goal is a point in the box
``[-0.15, 0.15] x [-0.15, 0.15] x [0, 0.3]`` m.

Rewards (``reward_type``):

- ``MR``, the env's own: ``0`` when ``|achieved - goal| < distance_threshold``, else ``-1``; the
  episode ends at the first success.
- ``NMR``: each goal has a waypoint, :func:`waypoint` (``goal + waypoint_offset``). Success needs
  the end effector to pass within ``waypoint_tolerance`` of the waypoint at an earlier step, then
  to reach the goal; the reward is ``0`` at that step, else ``-1``. The step info carries the
  path (:mod:`gcpo.tasks.path`), so :meth:`ReachGoalEnv.compute_reward` judges any goal exactly.

The demonstrator, :class:`ReachDemonstrator`, is the proportional controller of panda-gym's
manual-control example (``action = k (target - position)``), aimed at the waypoint first under
NMR.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import sys
import weakref
from typing import Any, Iterator, Mapping, Sequence

import numpy as np
from gymnasium import spaces

from gcpo.tasks import missing_extra
from gcpo.tasks.base import TaskEnv, check_real, check_steps
from gcpo.tasks.path import PATH_KEY, path_rows

REWARD_TYPES: tuple[str, ...] = ("MR", "NMR")
GOAL_LOW = np.array([-0.15, -0.15, 0.0])
GOAL_HIGH = np.array([0.15, 0.15, 0.3])
START_POSITION = np.array([0.0386, 0.0, 0.1975])
"""where the end effector starts every episode (the arm's neutral pose), to 0.5 mm"""
DEFAULT_WAYPOINT_OFFSET = (0.0, 0.0, 0.1)
"""the waypoint sits 0.1 m above its goal: the arm comes down onto the goal"""
N_FEATURES = 12
"""length of :func:`encode_observation`'s features"""


_OPEN: "weakref.WeakSet[ReachGoalEnv]" = weakref.WeakSet()


@atexit.register
def _close_open_envs() -> None:
    """Disconnect the PyBullet clients still open at exit, while the pybullet module is whole
    (its client's ``__del__`` fails with a TypeError once the interpreter has torn it down)."""
    for env in list(_OPEN):
        env.close()


@contextlib.contextmanager
def _quiet_stdio() -> Iterator[None]:
    """Send file descriptors 1 and 2 to /dev/null: PyBullet prints its build banner (to stderr) and
    its connection arguments (to stdout) from C, past ``sys.stdout`` and ``sys.stderr``. An
    exception raised inside still reaches the caller (Python prints it later, not here)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)  # what C buffered goes to /dev/null, not to the restored fds
        for fd, dup in zip((1, 2), saved):
            os.dup2(dup, fd)
            os.close(dup)


def waypoint(goal: np.ndarray, offset: Sequence[float] = DEFAULT_WAYPOINT_OFFSET) -> np.ndarray:
    """The NMR waypoint of a (batch of) goal(s) ``(..., 3)``."""
    return np.asarray(goal, dtype=np.float64) + np.asarray(offset, dtype=np.float64)


def nmr_success(path: np.ndarray, goal: np.ndarray, distance_threshold: float, offset: Sequence[float],
                tolerance: float) -> bool:
    """Whether the path's last row succeeds under NMR for ``goal``: an earlier row passed within
    ``tolerance`` of the goal's waypoint and the last row is within ``distance_threshold`` of the goal."""
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 2:
        return False
    if not np.linalg.norm(path[-1] - goal) < distance_threshold:
        return False
    return bool(np.any(np.linalg.norm(path[:-1] - waypoint(goal, offset), axis=-1) < tolerance))


def encode_observation(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """The policy's features ``(..., 12)``: end-effector position and velocity, the goal and the
    goal error, each scaled to O(1) (positions by 1/0.3 m, velocities by 1/1 m/s)."""
    s = np.asarray(obs["observation"], dtype=np.float64)
    g = np.asarray(obs["desired_goal"], dtype=np.float64)
    pos, vel = s[..., :3], s[..., 3:6]
    return np.concatenate([pos / 0.3, vel, g / 0.3, (g - pos) / 0.3], axis=-1).astype(np.float32)


class ReachGoalEnv(TaskEnv):
    """PandaReach with the paper's 0.01 m success radius and a choice of MR or NMR (module doc).

    ``reset(options={"goal": g})`` pins the goal; otherwise a goal source set by
    :meth:`set_goal_source` (the curriculum) or the uniform goal box gives it. The episode is
    truncated after ``max_episode_steps`` steps. ``info`` holds ``is_success``, ``distance``,
    ``waypoint_passed`` (NMR) and the path (``info["achieved_path"]``).
    """

    goal_dim = 3
    action_dim = 3
    n_policy_features = N_FEATURES
    encode_observation = staticmethod(encode_observation)

    def __init__(
        self,
        reward_type: str = "MR",
        distance_threshold: float = 0.01,
        max_episode_steps: int = 100,
        waypoint_offset: Sequence[float] = DEFAULT_WAYPOINT_OFFSET,
        waypoint_tolerance: float = 0.02,
    ) -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type={reward_type!r}; allowed: one of {list(REWARD_TYPES)}")
        self.reward_type = reward_type
        self.distance_threshold = check_real("distance_threshold", distance_threshold, lambda x: x > 0, "a number > 0")
        self._init_episode_state(check_steps(max_episode_steps, 2))
        offset = np.asarray(waypoint_offset, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"waypoint_offset={waypoint_offset!r}; allowed: 3 finite numbers [m]")
        self.waypoint_offset = tuple(offset.tolist())
        self.waypoint_tolerance = check_real("waypoint_tolerance", waypoint_tolerance, lambda x: x > 0, "a number > 0")
        try:
            with _quiet_stdio():
                from panda_gym.envs import PandaReachEnv

                self._env = PandaReachEnv(control_type="ee", reward_type="sparse")
        except ImportError as e:
            raise missing_extra("panda-gym", e) from None
        self._closed = False
        _OPEN.add(self)
        self._env.task.distance_threshold = self.distance_threshold
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32),
                "achieved_goal": spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32),
                "desired_goal": spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32),
            }
        )
        self.goal_low, self.goal_high = GOAL_LOW.copy(), GOAL_HIGH.copy()
        self._passed = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode; its goal: ``options["goal"]``, else the goal source's, else uniform over
        the goal box."""
        super().reset(seed=seed)
        self._env.reset(seed=self._inner_seed(seed))
        goal = None if not options else options.get("goal")
        if goal is None and self._goal_source is not None:
            goal = self._goal_source(self.np_random)
        if goal is None:
            goal = self.np_random.uniform(self.goal_low, self.goal_high)
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal={goal!r}; allowed: 3 finite numbers [m]")
        self._goal = goal
        self._env.task.goal = goal.copy()
        self._env.sim.set_base_pose("target", goal, np.array([0.0, 0.0, 0.0, 1.0]))
        obs = self._obs()
        w = waypoint(goal, self.waypoint_offset)
        self._passed = self.reward_type == "NMR" and bool(np.linalg.norm(obs["achieved_goal"] - w) < self.waypoint_tolerance)
        view = self._start_episode(obs["achieved_goal"])
        d = float(np.linalg.norm(obs["achieved_goal"] - goal))
        return obs, {"is_success": False, "distance": d, "waypoint_passed": self._passed, PATH_KEY: view}

    def step(self, action):
        self._env.robot.set_action(self._checked_action(action))
        self._env.sim.step()
        obs = self._obs()
        ag = obs["achieved_goal"].astype(np.float64)
        d = float(np.linalg.norm(ag - self._goal))
        if self.reward_type == "MR":
            success = d < self.distance_threshold
        else:
            success = self._passed and d < self.distance_threshold
            if np.linalg.norm(ag - waypoint(self._goal, self.waypoint_offset)) < self.waypoint_tolerance:
                self._passed = True  # counts for the steps after this one
        view, terminated, truncated = self._end_step(ag, success)
        info = {"is_success": bool(success), "distance": d, "waypoint_passed": self._passed, PATH_KEY: view}
        return obs, (0.0 if success else -1.0), terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """The reward of ``achieved_goal`` for ``desired_goal`` (batches along the first axis, with
        one info per row): MR from the distance; NMR from the path in each info (its last row is
        the achieved goal of that step)."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        g = np.asarray(desired_goal, dtype=np.float64)
        if self.reward_type == "MR":
            return -(np.linalg.norm(ag - g, axis=-1) >= self.distance_threshold).astype(np.float64)
        if ag.ndim == 1:
            ok = nmr_success(path_rows(info), g, self.distance_threshold, self.waypoint_offset, self.waypoint_tolerance)
            return 0.0 if ok else -1.0
        out = np.empty(len(ag))
        for i, inf in enumerate(info):
            rows = path_rows(inf, f"info[{i}]")
            out[i] = 0.0 if nmr_success(rows, g[i], self.distance_threshold, self.waypoint_offset,
                                        self.waypoint_tolerance) else -1.0
        return out

    her_goal_center = np.zeros(3)
    her_goal_scale = np.full(3, 0.3)

    def her_state_features(self, s: np.ndarray) -> np.ndarray:
        """The goal-free part of the policy's features, for SAC + HER (:meth:`her_observation`)."""
        return np.concatenate([s[..., :3] / 0.3, s[..., 3:6]], axis=-1)

    def sample_desired_goals(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` goals of the task's desired distribution (uniform over the goal box) ``(n, 3)``."""
        return rng.uniform(self.goal_low, self.goal_high, size=(int(n), 3))

    def goal_difficulty(self, goals: np.ndarray) -> np.ndarray:
        """Distance of each goal from the start position over the farthest corner's, in [0, 1]."""
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
        corners = np.array(np.meshgrid(*zip(self.goal_low, self.goal_high))).reshape(3, -1).T
        far = np.linalg.norm(corners - START_POSITION, axis=1).max()
        return np.linalg.norm(goals - START_POSITION, axis=1) / far

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._env.close()
            _OPEN.discard(self)

    def _obs(self) -> dict[str, np.ndarray]:
        robot = self._env.robot.get_obs().astype(np.float32)
        ee = np.asarray(self._env.robot.get_ee_position(), dtype=np.float32)
        return {"observation": robot, "achieved_goal": ee, "desired_goal": self._goal.astype(np.float32)}


class ReachDemonstrator:
    """Proportional control of the end effector: ``action = clip(gain (target - position))``,
    the target the waypoint until it is passed (NMR), then the goal. ``via_waypoint`` overrides
    the choice the env's reward makes (``False``: straight to the goal under either reward)."""

    def __init__(self, env: ReachGoalEnv, gain: float = 5.0, via_waypoint: bool | None = None) -> None:
        self.env = env
        self.gain = check_real("gain", gain, lambda x: x > 0, "a number > 0")
        self.via_waypoint = env.reward_type == "NMR" if via_waypoint is None else bool(via_waypoint)
        self._via = False

    def reset(self) -> None:
        """Call at every episode's reset."""
        self._via = self.via_waypoint

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        pos = np.asarray(obs["achieved_goal"], dtype=np.float64)
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        target = goal
        if self._via:
            w = waypoint(goal, self.env.waypoint_offset)
            if np.linalg.norm(pos - w) < 0.5 * self.env.waypoint_tolerance:
                self._via = False  # passed: the env counts it from the next step on
            else:
                target = w
        return np.clip(self.gain * (target - pos), -1.0, 1.0).astype(np.float32)
