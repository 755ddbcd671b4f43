"""The goal-conditioned F-16 velocity-vector control (VVC) environment on JSBSim."""

from __future__ import annotations

import math
from typing import Any, Callable, Literal, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gcpo.envs.goals import DistanceParams, GoalSpace, get_goal_space, goal_distance, goal_distance_scalar
from gcpo.envs.props import ACTION_HIGH, ACTION_LOW, STATE_HIGH, STATE_LOW
from gcpo.envs.sim import JSBSimF16, Simulator

RewardType = Literal["MR", "NMR"]
REWARD_TYPES: tuple[str, ...] = ("MR", "NMR")
TERMINATION_REASONS: tuple[str, ...] = ("success", "timeout", "crash", "extreme_state", "sim_diverged")

_ACT_LOW64 = ACTION_LOW.astype(np.float64)
_ACT_HIGH64 = ACTION_HIGH.astype(np.float64)
_STATE_LOW64 = STATE_LOW.astype(np.float64)
_STATE_HIGH64 = STATE_HIGH.astype(np.float64)

GoalSource = Callable[[np.random.Generator], "np.ndarray | None"]


class VelocityVectorControlEnv(gym.Env):
    """Bring an F-16's velocity vector to a goal ``(v, mu, chi)``.

    ## Description

    The aircraft is JSBSim's ``f16`` (with its own fly-by-wire). Every episode starts trimmed in
    level flight at 5000 m, 200 m/s, heading 0. The agent acts at 10 Hz (6 JSBSim steps of 1/60 s
    per agent step) and must bring the true airspeed ``v``, flight-path elevation ``mu`` and
    flight-path azimuth ``chi`` to the episode's goal (paper appendix A).

    ## Observation Space

    A ``Dict`` of float32 Boxes, in physical units (the policy's normalised encoding is
    :func:`gcpo.envs.encoding.encode_observation`):

    | key | index | quantity | unit | bounds |
    |-----|-------|----------|------|--------|
    | observation | 0 | roll phi | deg | [-180, 180] |
    | observation | 1 | pitch theta | deg | [-90, 90] |
    | observation | 2 | yaw psi | deg | [-180, 180) |
    | observation | 3 | true airspeed v | m/s | [0, 1000] |
    | observation | 4 | flight-path elevation mu | deg | [-90, 90] |
    | observation | 5 | flight-path azimuth chi | deg | [-180, 180) |
    | observation | 6 | roll rate p | deg/s | [-720, 720] |
    | observation | 7 | altitude h | m | [-1000, 30000] |
    | achieved_goal | 0-2 | (v, mu, chi) now | m/s, deg, deg | goal bounds |
    | desired_goal | 0-2 | (v_g, mu_g, chi_g) | m/s, deg, deg | goal bounds |

    Values outside the bounds (possible only in the terminal step of a failure) are clipped.

    ## Action Space

    ``Box([-1, -1, -1, 0], [1, 1, 1, 1])``: aileron, elevator, rudder and throttle commands into
    the F-16's flight-control system (``fcs/*-cmd-norm``). The elevator command is added to the
    pitch trim, so ``(0, 0, 0, throttle_trim)`` holds the trimmed level flight (see
    :attr:`trim_action`). Throttle 0.5 is full military power, 1.0 full afterburner. Actions
    outside the box are clipped to it; a NaN or infinite action raises ``ValueError``.

    ## Reward

    With the distance ``d = w_v |v - v_g| / sigma_v + w_d angle(v, v_g) / sigma_d`` (appendix A.3):

    - ``MR`` (Markovian, eq. 4): 0 if ``d < delta`` at this step, else -1.
    - ``NMR`` (non-Markovian, eq. 5): 0 if ``d < delta`` at each of the last ``n_r`` steps, else -1.

    A failure (crash, extreme state, diverged simulation) pays ``-1 / (1 - gamma)`` instead: the
    discounted value of -1 at every step for ever. That is what a learner whose value net does
    not see the time bootstraps at a timeout (SB3 adds ``gamma * V(s_T)`` to a truncated
    episode's last reward), so a failure is never cheaper than flying on. (A penalty of only the
    steps left to ``T_max`` made an early crash cheaper than a late timeout plus its bootstrap,
    and KL-PPO learnt to crash: 25 % -> 4 % NMR success in 0.5M steps on the hard space.)

    ``compute_reward(achieved_goal, desired_goal, info)`` recomputes the Markovian reward from one
    state (what SB3's ``HerReplayBuffer`` needs; the failure penalty is read from
    ``info["failure_penalty"]``). A non-Markovian reward depends on the last ``n_r`` states and
    cannot be relabelled from one state: ``compute_reward`` raises ``NotImplementedError`` then.

    ## Starting State

    Trimmed level flight at 5000 m, 200 m/s, heading 0; always the same state (an exact JSBSim
    reset). The goal is drawn uniformly from the goal space (``self.np_random``), or from the
    goal source set by :meth:`set_goal_source`, or pinned by ``reset(options={"goal": g})``.

    ## Episode End

    Terminated on success (reward 0, see above); on a crash (altitude < 0 m); on an extreme
    state (``v > 400`` m/s, ``|p| > 300`` deg/s, or ``v < 30`` m/s); or when JSBSim returns a
    non-finite state (``sim_diverged``). Truncated after ``max_episode_steps`` (a timeout).
    ``info["termination_reason"]`` says which (``None`` while running) and ``info["distance"]``
    holds ``d`` at every step.

    ## Arguments

    - ``goal_space``: ``"easy"``, ``"medium"``, ``"hard"``, a :class:`GoalSpace` or ``(low, high)``.
    - ``reward_type``: ``"MR"`` or ``"NMR"``.
    - ``delta``: success tolerance on ``d`` (0.058 ~ 10 m/s plus 3 deg), > 0.
    - ``n_r``: steps the NMR looks back on (10), >= 1.
    - ``max_episode_steps``: the episode cap ``T_max`` (400).
    - ``gamma``: discount used for the failure penalty (0.995).
    - ``distance``: :class:`DistanceParams` (w_v, w_d, sigma_v, sigma_d).
    - ``simulator``: anything with the :class:`gcpo.envs.sim.Simulator` protocol (default: JSBSim F-16).
    """

    metadata = {"render_modes": []}

    MAX_SPEED_MPS = 400.0
    """extreme state: faster than this"""
    MIN_SPEED_MPS = 30.0
    """extreme state: slower than this (a stall far below any goal)"""
    MAX_ROLL_RATE_DPS = 300.0
    """extreme state: roll rate beyond this"""

    def __init__(
        self,
        goal_space: str | GoalSpace | Sequence[Sequence[float]] = "hard",
        reward_type: RewardType = "NMR",
        *,
        delta: float = 0.058,
        n_r: int = 10,
        max_episode_steps: int = 400,
        gamma: float = 0.995,
        distance: DistanceParams = DistanceParams(),
        simulator: Simulator | None = None,
    ) -> None:
        super().__init__()
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type={reward_type!r} is unknown; allowed: {list(REWARD_TYPES)}")
        if not (isinstance(delta, (int, float)) and np.isfinite(delta) and delta > 0):
            raise ValueError(f"delta={delta!r} must be a finite number > 0")
        if not (isinstance(n_r, (int, np.integer)) and not isinstance(n_r, bool) and n_r >= 1):
            raise ValueError(f"n_r={n_r!r} must be an integer >= 1")
        if not (isinstance(max_episode_steps, (int, np.integer)) and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps={max_episode_steps!r} must be an integer >= 1")
        if not (0.0 < gamma < 1.0):
            raise ValueError(f"gamma={gamma!r} must lie in (0, 1)")
        self.goal_space = get_goal_space(goal_space)
        self.reward_type: RewardType = reward_type
        self.delta = float(delta)
        self.n_r = int(n_r) if reward_type == "NMR" else 1
        self.max_episode_steps = int(max_episode_steps)
        self.gamma = float(gamma)
        self.distance_params = distance
        self.sim: Simulator = simulator if simulator is not None else JSBSimF16()
        self._goal_source: GoalSource | None = None

        glow = np.asarray(self.goal_space.low, dtype=np.float32)
        ghigh = np.asarray(self.goal_space.high, dtype=np.float32)
        # achieved goals may leave the goal box while flying: bound them by the state bounds
        ag_low = STATE_LOW[[3, 4, 5]]
        ag_high = STATE_HIGH[[3, 4, 5]]
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(STATE_LOW, STATE_HIGH, dtype=np.float32),
                "achieved_goal": spaces.Box(ag_low, ag_high, dtype=np.float32),
                "desired_goal": spaces.Box(
                    np.minimum(glow, ag_low), np.maximum(ghigh, ag_high), dtype=np.float32
                ),
            }
        )
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._goal = np.zeros(3, dtype=np.float64)
        self._goal_list = [0.0, 0.0, 0.0]
        self._goal32 = np.zeros(3, dtype=np.float32)
        self._state = np.zeros(8, dtype=np.float64)
        self._steps = 0
        self._under = 0
        self._done = True

    # ------------------------------------------------------------------ API
    @property
    def trim_action(self) -> np.ndarray:
        """The commands that hold the trimmed start condition (float32, in the action box)."""
        return np.clip(self.sim.trim_action, ACTION_LOW, ACTION_HIGH).astype(np.float32)

    @property
    def goal(self) -> np.ndarray:
        """The current episode's goal (v, mu, chi)."""
        return self._goal.copy()

    def set_goal_source(self, source: GoalSource | None) -> None:
        """Draw the goal of each later episode (without a pinned goal) from ``source(np_random)``.

        ``source`` returns a goal inside the goal space, or None for a uniform goal. This is how a
        curriculum sets behavioural goals inside a vectorised env that resets itself.
        """
        self._goal_source = source

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"goal"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: ['goal']")
        goal = options.get("goal")
        if goal is None and self._goal_source is not None:
            goal = self._goal_source(self.np_random)
        if goal is None:
            goal = self.goal_space.sample(self.np_random)
        goal = np.asarray(goal, dtype=np.float64).reshape(-1)
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be 3 finite numbers (v, mu, chi), got {goal.tolist()}")
        if not self.goal_space.contains(goal):
            raise ValueError(
                f"goal {goal.tolist()} lies outside the {self.goal_space.name} goal space "
                f"low={list(self.goal_space.low)}, high={list(self.goal_space.high)}"
            )
        self._goal = goal
        self._goal_list = goal.tolist()
        self._goal32 = goal.astype(np.float32)
        self._state = self.sim.reset()
        self._steps = 0
        self._under = 0
        self._done = False
        d = self._distance(*self._state[3:6].tolist())
        return self._obs(), {"distance": d, "goal": self._goal.copy()}

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (4,):
            raise ValueError(f"action must have 4 entries (aileron, elevator, rudder, throttle), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action {a.tolist()} contains NaN or infinite values")
        a = np.minimum(np.maximum(a, _ACT_LOW64), _ACT_HIGH64)
        state = self.sim.step(a)
        self._steps += 1
        reason: str | None = None
        # plain floats from here on: math on numpy scalars costs several times more
        phi, theta, psi, v, mu, chi, p, h = state.tolist()
        if not math.isfinite(phi + theta + psi + v + mu + chi + p + h):
            reason = "sim_diverged"  # keep the last finite state for the observation
            d = float("nan")
        else:
            self._state = state
            d = self._distance(v, mu, chi)
            self._under = self._under + 1 if d < self.delta else 0
            if self._under >= self.n_r:
                reason = "success"
            elif h < 0.0:
                reason = "crash"
            elif v > self.MAX_SPEED_MPS or v < self.MIN_SPEED_MPS or abs(p) > self.MAX_ROLL_RATE_DPS:
                reason = "extreme_state"
        terminated = reason is not None
        truncated = not terminated and self._steps >= self.max_episode_steps
        if truncated:
            reason = "timeout"
        penalty = 0.0
        if reason in ("crash", "extreme_state", "sim_diverged"):
            # this step's -1 plus -1 at every later step for ever, discounted: -1 / (1 - gamma) in all
            penalty = -1.0 / (1.0 - self.gamma) + 1.0
        reward = (0.0 if reason == "success" else -1.0) + penalty
        self._done = terminated or truncated
        info = {
            "distance": d,
            "is_success": reason == "success",
            "termination_reason": reason,
            "steps": self._steps,
            "steps_under_delta": self._under,
            "failure_penalty": penalty,
        }
        return self._obs(), float(reward), terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """The Markovian reward of eq. 4 for (batches of) achieved and desired goals.

        ``info`` is a dict or a sequence of dicts (as SB3's ``HerReplayBuffer`` passes them); its
        ``failure_penalty`` is added, so this equals ``step``'s reward for the MR env exactly.
        """
        if self.reward_type != "MR":
            raise NotImplementedError(
                "the non-Markovian reward depends on the last n_r states and cannot be recomputed "
                "from one (achieved_goal, desired_goal) pair; hindsight relabelling needs reward_type='MR'"
            )
        d = goal_distance(achieved_goal, desired_goal, self.distance_params)
        r = np.where(d < self.delta, 0.0, -1.0)
        if isinstance(info, dict):
            r = r + float(info.get("failure_penalty", 0.0))
        elif info is not None:
            pen = np.array([float(i.get("failure_penalty", 0.0)) if isinstance(i, dict) else 0.0 for i in np.ravel(info)])
            r = r + pen.reshape(r.shape) if pen.size == r.size else r
        return float(r) if np.ndim(r) == 0 else r.astype(np.float64)

    # ------------------------------------------------------------------ helpers
    def _distance(self, v: float, mu: float, chi: float) -> float:
        """``d`` between the velocity vector ``(v, mu, chi)`` (plain floats) and the goal."""
        g0, g1, g2 = self._goal_list
        return goal_distance_scalar(v, mu, chi, g0, g1, g2, self.distance_params)

    def _achieved(self) -> np.ndarray:
        s = self._state
        return np.array([s[3], s[4], s[5]], dtype=np.float64)

    def _obs(self) -> dict[str, np.ndarray]:
        state = np.minimum(np.maximum(self._state, _STATE_LOW64), _STATE_HIGH64).astype(np.float32)
        return {"observation": state, "achieved_goal": state[3:6].copy(), "desired_goal": self._goal32.copy()}
