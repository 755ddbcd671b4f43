"""PointMaze: Gymnasium-Robotics' ``PointMaze_Large_Diverse_G-v3`` (MuJoCo) with 45 desired goals.

The paper's change (appendix D): the large "diverse goals" maze offers 7 goal cells; here every
free cell but the start (the ``r`` cell, row 1 column 1) is one, 45 in all (:data:`MAZE_MAP`). A
goal is its cell's centre plus the env's own uniform noise of ±0.25 on each axis; the start is
the ``r`` cell's centre with the same noise. The ball is pushed by a force in ``[-1, 1]^2``;
the observation is ``(x, y, vx, vy)``, the achieved goal ``(x, y)``.

Rewards (``reward_type``):

- ``MR``, the env's own (sparse): ``1`` when ``|achieved - goal| <= 0.45``, else ``0``; the
  episode ends at the first success.
- ``NMR``: the ball must reach the goal, then move at least ``away_distance`` from it, then come
  back within 0.45: the reward is ``1`` at that step, else ``0`` (:func:`nmr_success`). The step
  info carries the path (:mod:`gcpo.tasks.path`), so :meth:`PointMazeGoalEnv.compute_reward`
  judges any goal exactly.

The demonstrator, :class:`MazeDemonstrator`, is the way the maze datasets (D4RL's, Minari's
``pointmaze-large-v1``) were made: a shortest path over the maze's cells (breadth-first search)
and a PD controller on the next cell's centre; under NMR it leaves for the nearest cell far
enough from the goal and comes back.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import warnings
from collections import deque
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces

from gcpo.tasks import missing_extra
from gcpo.tasks.base import TaskEnv, check_real, check_steps
from gcpo.tasks.path import PATH_KEY, path_rows

REWARD_TYPES: tuple[str, ...] = ("MR", "NMR")
SUCCESS_RADIUS = 0.45
"""the env's own success distance"""
N_FEATURES = 8
"""length of :func:`encode_observation`'s features"""

_R, _G = "r", "g"
_LARGE = (  # Gymnasium-Robotics' LARGE_MAZE layout (1 wall, 0 free)
    "111111111111",
    "100001000001",
    "101101010101",
    "100000010001",
    "101111011101",
    "100101000001",
    "110101010111",
    "100100010001",
    "111111111111",
)
START_CELL = (1, 1)
MAZE_MAP: list[list[Any]] = [
    [1 if c == "1" else (_R if (i, j) == START_CELL else _G) for j, c in enumerate(row)] for i, row in enumerate(_LARGE)
]
"""the maze: walls 1, the start ``r``, every other free cell a goal ``g`` (45)"""
GOAL_CELLS: tuple[tuple[int, int], ...] = tuple(
    (i, j) for i, row in enumerate(MAZE_MAP) for j, c in enumerate(row) if c == _G
)


def goal_bounds() -> tuple[np.ndarray, np.ndarray]:
    """The box of the free cells' centres ``(low, high)`` (x, y) [m]: where the goals lie."""
    rows, cols = len(MAZE_MAP), len(MAZE_MAP[0])
    low = np.array([-cols / 2.0 + 1.0, -rows / 2.0 + 1.0])
    return low, -low


def cell_xy(cell: tuple[int, int]) -> np.ndarray:
    """The centre ``(x, y)`` of maze cell ``(row, col)`` (the env's convention, cells 1 m wide)."""
    rows, cols = len(MAZE_MAP), len(MAZE_MAP[0])
    return np.array([cell[1] + 0.5 - cols / 2.0, rows / 2.0 - (cell[0] + 0.5)])


def xy_cell(xy: np.ndarray) -> tuple[int, int]:
    """The cell ``(row, col)`` holding the point ``(x, y)``."""
    rows, cols = len(MAZE_MAP), len(MAZE_MAP[0])
    return (int(math.floor(rows / 2.0 - float(xy[1]))), int(math.floor(float(xy[0]) + cols / 2.0)))


def _free(cell: tuple[int, int]) -> bool:
    i, j = cell
    return 0 <= i < len(MAZE_MAP) and 0 <= j < len(MAZE_MAP[0]) and MAZE_MAP[i][j] != 1


def shortest_path(start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
    """The cells from ``start`` to ``goal`` (both included) along a shortest 4-connected path."""
    if not (_free(start) and _free(goal)):
        raise ValueError(f"cells {start} -> {goal}: allowed: free cells of the maze")
    prev: dict[tuple[int, int], tuple[int, int] | None] = {start: None}
    queue = deque([start])
    while queue:
        c = queue.popleft()
        if c == goal:
            break
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            n = (c[0] + di, c[1] + dj)
            if _free(n) and n not in prev:
                prev[n] = c
                queue.append(n)
    path, c = [], goal
    while c is not None:
        path.append(c)
        c = prev[c]
    return path[::-1]


def cell_steps(start: tuple[int, int]) -> dict[tuple[int, int], int]:
    """The number of moves from ``start`` to every free cell along the maze's corridors."""
    steps = {start: 0}
    queue = deque([start])
    while queue:
        c = queue.popleft()
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            n = (c[0] + di, c[1] + dj)
            if _free(n) and n not in steps:
                steps[n] = steps[c] + 1
                queue.append(n)
    return steps


_FROM_START = cell_steps(START_CELL)


def nmr_success(path: np.ndarray, goal: np.ndarray, away_distance: float, radius: float = SUCCESS_RADIUS) -> bool:
    """Whether the path's last row succeeds under NMR for ``goal``: an earlier row came within
    ``radius`` of the goal, a later earlier row was at least ``away_distance`` from it, and the
    last row is within ``radius`` again."""
    d = np.linalg.norm(np.asarray(path, dtype=np.float64) - np.asarray(goal, dtype=np.float64), axis=-1)
    if len(d) < 3 or not d[-1] <= radius:
        return False
    near = np.flatnonzero(d[:-1] <= radius)
    if not len(near):
        return False
    far = np.flatnonzero(d[near[0] + 1 : -1] >= away_distance)
    return bool(len(far))


def encode_observation(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """The policy's features ``(..., 8)``: position, velocity, the goal and the goal error, each
    divided by 5 (the maze spans ±6 m by ±4.5 m)."""
    s = np.asarray(obs["observation"], dtype=np.float64)
    g = np.asarray(obs["desired_goal"], dtype=np.float64)
    pos, vel = s[..., :2], s[..., 2:4]
    return (np.concatenate([pos, vel, g, g - pos], axis=-1) / 5.0).astype(np.float32)


class PointMazeGoalEnv(TaskEnv):
    """The 45-goal large maze with a choice of MR or NMR (module doc).

    ``reset(options={"goal": xy})`` pins the goal, ``options={"goal_cell": (row, col)}`` picks
    its cell (with the env's noise); otherwise a goal source set by :meth:`set_goal_source` (the
    curriculum) or a uniformly drawn goal cell gives it. The episode is truncated after
    ``max_episode_steps`` steps. ``info`` holds ``is_success``, ``distance``, ``phase`` (NMR: 0
    not yet at the goal, 1 at it once, 2 away after it) and the path (``info["achieved_path"]``).
    """

    goal_dim = 2
    action_dim = 2
    n_policy_features = N_FEATURES
    encode_observation = staticmethod(encode_observation)

    def __init__(self, reward_type: str = "MR", max_episode_steps: int = 800, away_distance: float = 1.0) -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type={reward_type!r}; allowed: one of {list(REWARD_TYPES)}")
        self.reward_type = reward_type
        self._init_episode_state(check_steps(max_episode_steps, 3))
        self.away_distance = check_real("away_distance", away_distance, lambda x: SUCCESS_RADIUS < x <= 4.0,
                                        f"a number in ({SUCCESS_RADIUS}, 4] [m]")
        try:
            with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
                warnings.simplefilter("ignore")
                from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

                self._env = PointMazeEnv(maze_map=MAZE_MAP, reward_type="sparse", continuing_task=True,
                                         reset_target=False)
        except ImportError as e:
            raise missing_extra("gymnasium-robotics", e) from None
        # the maze's MJCF file, which Gymnasium-Robotics writes into the temp directory and leaves there
        # (MuJoCo has loaded it: the model does not read it again)
        with contextlib.suppress(OSError, TypeError):
            os.remove(self._env.tmp_xml_file_path)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64),
                "achieved_goal": spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64),
                "desired_goal": spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64),
            }
        )
        self.goal_low, self.goal_high = goal_bounds()
        self._phase = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """A new episode; its goal: ``options["goal"]``, else a point of ``options["goal_cell"]``,
        else the goal source's, else a point of a goal cell drawn uniformly."""
        super().reset(seed=seed)
        options = dict(options or {})
        inner_seed = self._inner_seed(seed)
        cell = options.get("goal_cell")
        if cell is None and options.get("goal") is None and self._goal_source is None:
            cell = GOAL_CELLS[int(self.np_random.integers(len(GOAL_CELLS)))]
        if cell is not None:
            cell = tuple(int(c) for c in cell)
            if cell not in GOAL_CELLS:
                raise ValueError(f"goal_cell={cell}; allowed: one of the {len(GOAL_CELLS)} goal cells (free, not the start {START_CELL})")
        obs, _ = self._env.reset(seed=inner_seed, options={"goal_cell": np.array(cell or GOAL_CELLS[0]),
                                                          "reset_cell": np.array(START_CELL)})
        goal = options.get("goal")
        if goal is None and cell is None:
            goal = self._goal_source(self.np_random)
            if goal is None:  # the source declined: a goal cell as without one
                cell = GOAL_CELLS[int(self.np_random.integers(len(GOAL_CELLS)))]
                goal = cell_xy(cell) + self.np_random.uniform(-0.25, 0.25, size=2)
        if goal is not None:
            goal = np.asarray(goal, dtype=np.float64)
            if goal.shape != (2,) or not np.all(np.isfinite(goal)):
                raise ValueError(f"goal={goal!r}; allowed: 2 finite numbers [m]")
            self._env.goal = goal.copy()
            self._env.update_target_site_pos()
        self._goal = np.asarray(self._env.goal, dtype=np.float64).copy()
        obs = self._obs(obs["observation"])
        view = self._start_episode(obs["achieved_goal"])
        d = float(np.linalg.norm(obs["achieved_goal"] - self._goal))
        self._phase = 1 if (self.reward_type == "NMR" and d <= SUCCESS_RADIUS) else 0
        return obs, {"is_success": False, "distance": d, "phase": self._phase, PATH_KEY: view}

    def step(self, action):
        inner, _, _, _, _ = self._env.step(self._checked_action(action).astype(np.float64))
        obs = self._obs(inner["observation"])
        ag = obs["achieved_goal"]
        d = float(np.linalg.norm(ag - self._goal))
        if self.reward_type == "MR":
            success = d <= SUCCESS_RADIUS
        else:
            success = False
            if self._phase == 2 and d <= SUCCESS_RADIUS:
                success = True
            elif self._phase == 1 and d >= self.away_distance:
                self._phase = 2
            elif self._phase == 0 and d <= SUCCESS_RADIUS:
                self._phase = 1
        view, terminated, truncated = self._end_step(ag, success)
        info = {"is_success": bool(success), "distance": d, "phase": self._phase, PATH_KEY: view}
        return obs, (1.0 if success else 0.0), terminated, truncated, info

    her_goal_center = np.zeros(2)
    her_goal_scale = np.full(2, 5.0)

    def her_state_features(self, s: np.ndarray) -> np.ndarray:
        """The goal-free part of the policy's features, for SAC + HER (:meth:`her_observation`)."""
        return s[..., :4] / 5.0

    def sample_desired_goals(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` goals of the task's desired distribution ``(n, 2)``: a goal cell drawn uniformly,
        its centre plus uniform noise of ±0.25 per axis (as the env's own goals)."""
        cells = rng.integers(len(GOAL_CELLS), size=int(n))
        centres = np.array([cell_xy(GOAL_CELLS[int(c)]) for c in cells]).reshape(-1, 2)
        return centres + rng.uniform(-0.25, 0.25, size=(int(n), 2))

    def goal_difficulty(self, goals: np.ndarray) -> np.ndarray:
        """Moves from the start cell to each goal's cell along the corridors, over the farthest
        cell's, in [0, 1] (a goal outside the free cells counts as the farthest)."""
        far = max(_FROM_START.values())
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
        return np.array([_FROM_START.get(xy_cell(g), far) / far for g in goals])

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """The reward of ``achieved_goal`` for ``desired_goal`` (batches along the first axis, with
        one info per row): MR from the distance; NMR from the path in each info."""
        ag = np.asarray(achieved_goal, dtype=np.float64)
        g = np.asarray(desired_goal, dtype=np.float64)
        if self.reward_type == "MR":
            return (np.linalg.norm(ag - g, axis=-1) <= SUCCESS_RADIUS).astype(np.float64)
        if ag.ndim == 1:
            return 1.0 if nmr_success(path_rows(info), g, self.away_distance) else 0.0
        return np.array(
            [1.0 if nmr_success(path_rows(inf, f"info[{i}]"), g[i], self.away_distance) else 0.0
             for i, inf in enumerate(info)]
        )

    def close(self) -> None:
        self._env.close()

    def _obs(self, point: np.ndarray) -> dict[str, np.ndarray]:
        point = np.asarray(point, dtype=np.float64).copy()
        return {"observation": point, "achieved_goal": point[:2].copy(), "desired_goal": self._goal.copy()}


class MazeDemonstrator:
    """Breadth-first shortest path over the cells and a PD controller on the next cell's centre
    (``action = clip(kp (target - pos) - kd vel)``), the goal itself once in its cell; under NMR,
    after reaching the goal it heads for the nearest cell whose centre is ``away_distance`` + 0.2
    from the goal, and once that far, back. ``leave_and_return`` overrides the choice the env's
    reward makes (``False``: to the goal and stay, under either reward)."""

    def __init__(self, env: PointMazeGoalEnv, kp: float = 10.0, kd: float = 1.0,
                 leave_and_return: bool | None = None) -> None:
        self.env = env
        self.kp, self.kd = float(kp), float(kd)
        self.leave_and_return = env.reward_type == "NMR" if leave_and_return is None else bool(leave_and_return)
        self._stage = 0
        self._away: np.ndarray | None = None

    def reset(self) -> None:
        """Call at every episode's reset."""
        self._stage = 0  # 0 to the goal, 1 away from it, 2 back (NMR)
        self._away = None  # where stage 1 heads: found once per episode

    def _away_cell(self, goal: np.ndarray) -> tuple[int, int]:
        start = xy_cell(goal)
        seen, queue = {start}, deque([start])
        while queue:
            c = queue.popleft()
            if np.linalg.norm(cell_xy(c) - goal) >= self.env.away_distance + 0.2:
                return c
            for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                n = (c[0] + di, c[1] + dj)
                if _free(n) and n not in seen:
                    seen.add(n)
                    queue.append(n)
        raise ValueError(f"no cell of the maze lies {self.env.away_distance} m from the goal {goal}")

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        s = np.asarray(obs["observation"], dtype=np.float64)
        pos, vel = s[:2], s[2:4]
        goal = np.asarray(obs["desired_goal"], dtype=np.float64)
        d = float(np.linalg.norm(pos - goal))
        if self.leave_and_return:
            if self._stage == 0 and d <= SUCCESS_RADIUS - 0.1:
                self._stage = 1
            elif self._stage == 1 and d >= self.env.away_distance + 0.05:
                self._stage = 2
        if self._stage == 1 and self._away is None:
            self._away = cell_xy(self._away_cell(goal))
        target_point = self._away if self._stage == 1 else goal
        here, there = xy_cell(pos), xy_cell(target_point)
        if not (_free(here) and _free(there)):  # a point in a wall's cell (the goal noise, a curriculum's goal): aim straight
            target = target_point
        elif here == there:
            target = target_point
        else:
            path = shortest_path(here, there)
            target = cell_xy(path[1]) if len(path) > 2 else target_point
        return np.clip(self.kp * (target - pos) - self.kd * vel, -1.0, 1.0).astype(np.float32)
