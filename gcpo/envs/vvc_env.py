"""The goal-conditioned F-16 velocity-vector control (VVC) environment on JSBSim."""

from __future__ import annotations

import math
import numbers
import reprlib
import struct
from collections.abc import Mapping
from typing import Any, Callable, Literal, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gcpo.envs.goals import (
    GOAL_SPACES,
    DistanceParams,
    GoalSpace,
    get_goal_space,
    goal_distance,
    distance_to,
)
from gcpo.envs.props import ACTION_HIGH, ACTION_LOW, STATE_HIGH, STATE_LOW
from gcpo.envs.sim import JSBSimF16, Simulator

RewardType = Literal["MR", "NMR"]
REWARD_TYPES: tuple[str, ...] = ("MR", "NMR")
TERMINATION_REASONS: tuple[str, ...] = ("success", "timeout", "crash", "extreme_state", "sim_diverged")

_STATE_LOWS = tuple(STATE_LOW.tolist())
_STATE_HIGHS = tuple(STATE_HIGH.tolist())
_A0_LOW, _A1_LOW, _A2_LOW, _A3_LOW = ACTION_LOW.tolist()
_A0_HIGH, _A1_HIGH, _A2_HIGH, _A3_HIGH = ACTION_HIGH.tolist()

GoalSource = Callable[[np.random.Generator], "np.ndarray | None"]

RECENT_GOALS_KEY = "recent_achieved_goals"
"""the NMR step info's key for the achieved goals of the last ``n_r`` steps
(see :meth:`VelocityVectorControlEnv.recent_achieved_goals`)"""

_PACK3 = struct.Struct("<3d").pack
_NAN3 = _PACK3(math.nan, math.nan, math.nan)  # a step that does not count (before the episode, or diverged)
_F32 = np.dtype(np.float32)
_F64 = np.dtype(np.float64)
_SHAPE4 = (4,)
_REPR = reprlib.Repr()
_REPR.maxstring = 60
_REPR.maxother = 60


def _short(value: Any, limit: int = 100) -> str:
    """``repr(value)`` on one line, shortened to about ``limit`` characters."""
    try:
        r = _REPR.repr(value) if isinstance(value, (list, tuple, dict, set, str, bytes)) else repr(value)
    except Exception:  # a broken __repr__ must not hide the real error
        r = f"<{type(value).__name__} object>"
    r = " ".join(r.split())
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _is_real(x: Any) -> bool:
    """A real number that is not a bool (``True`` is an ``int`` in Python)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


_BOOL_TYPES = frozenset((bool, np.bool_))
_NONE = object()  # "none found" where None is a value


def _holds_bool(seq: list | tuple) -> bool:
    """Whether a (nested) list holds a bool, which numpy turns into a number next to ints or floats."""
    return any(_holds_bool(x) if isinstance(x, (list, tuple)) else type(x) in _BOOL_TYPES for x in seq)


def _is_int(x: Any) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, (bool, np.bool_))


def _real_array(value: Any, name: str, allowed: str) -> np.ndarray:
    """``value`` as a float64 array, or ``TypeError`` if it is not made of real numbers.

    Integers and floats of any width are real; bools, complex numbers, strings, bytes and other
    objects are not. The shape is the caller's to check.
    """
    try:
        a = np.asarray(value)
    except (ValueError, TypeError):  # ragged nesting, or an object numpy cannot read
        raise ValueError(f"{name}={_short(value)} is not an array of numbers; allowed: {allowed}") from None
    if isinstance(value, (list, tuple)) and a.dtype.kind in "iuf" and _holds_bool(value):
        raise TypeError(f"{name}={_short(value)} holds bools (not numbers); allowed: {allowed}")
    kind = a.dtype.kind
    if kind == "O":
        items = a.ravel().tolist()
        if a.ndim == 0 or not all(_is_real(x) for x in items):
            bad = next((x for x in items if not _is_real(x)), value)
            raise TypeError(f"{name}={_short(value)} holds {type(bad).__name__} values; allowed: {allowed}")
        try:
            return a.astype(np.float64)
        except OverflowError:
            raise ValueError(f"{name}={_short(value)} holds numbers too large for floats; allowed: {allowed}") from None
    if kind not in "fiu":
        raise TypeError(f"{name}={_short(value)} has dtype {a.dtype} (not real numbers); allowed: {allowed}")
    return a.astype(np.float64, copy=False)


def _check_number(name: str, value: Any, allowed: str, ok: Callable[[float], bool]) -> None:
    if not _is_real(value):
        raise TypeError(f"{name}={_short(value)} is not a number ({type(value).__name__}); allowed: {allowed}")
    if not (math.isfinite(value) and ok(float(value))):
        raise ValueError(f"{name}={value!r} is out of range; allowed: {allowed}")


def _check_integer(name: str, value: Any, low: int) -> None:
    if not _is_int(value):
        raise TypeError(
            f"{name}={_short(value)} is not an integer ({type(value).__name__}); allowed: an integer >= {low}"
        )
    if value < low:
        raise ValueError(f"{name}={value!r} is out of range; allowed: an integer >= {low}")


def _check_goal_space(spec: Any) -> GoalSpace:
    allowed = (
        f"one of {sorted(GOAL_SPACES)}, a GoalSpace, a (low, high) pair of 3 numbers each "
        "(v [m/s], mu [deg], chi [deg]) or a {'low': ..., 'high': ...} dict"
    )
    if isinstance(spec, str):
        if spec not in GOAL_SPACES:
            raise ValueError(f"goal_space={spec!r}: unknown goal space {spec!r}; allowed: {allowed}")
        return GOAL_SPACES[spec]
    if isinstance(spec, GoalSpace):
        return spec
    if isinstance(spec, Mapping):
        bounds = [spec.get("low"), spec.get("high")]
        name = spec.get("name", "custom")
        if not isinstance(name, str):
            raise TypeError(f"goal_space={_short(spec)}: its name {_short(name)} is not a string; allowed: {allowed}")
    elif (isinstance(spec, (list, tuple)) and len(spec) == 2) or (
        isinstance(spec, np.ndarray) and spec.shape[:1] == (2,)
    ):
        bounds = list(spec)
    else:
        raise TypeError(f"goal_space={_short(spec)} is a {type(spec).__name__}; allowed: {allowed}")
    for bound in bounds:
        try:
            b = _real_array(bound, "bound", allowed) if bound is not None else None
        except TypeError:
            raise TypeError(
                f"goal_space={_short(spec)}: bound {_short(bound)} is not 3 numbers; allowed: {allowed}"
            ) from None
        except ValueError:
            b = None
        if b is None or b.shape != (3,):
            raise ValueError(f"goal_space={_short(spec)}: bound {_short(bound)} is not 3 numbers; allowed: {allowed}")
    try:
        return get_goal_space(spec if isinstance(spec, Mapping) else (tuple(bounds[0]), tuple(bounds[1])))
    except ValueError as e:
        raise ValueError(
            f"goal_space={_short(spec)}: {e}; allowed: finite bounds, low <= high, v > 0 m/s, "
            "mu in [-90, 90] deg, chi in [-180, 180] deg"
        ) from None


def _check_distance(distance: Any) -> None:
    if not isinstance(distance, DistanceParams):
        raise TypeError(f"distance={_short(distance)} is a {type(distance).__name__}; allowed: a DistanceParams")
    for field in ("w_v", "w_d", "sigma_v", "sigma_d"):
        value = getattr(distance, field)
        weight = field.startswith("w")
        allowed = "a finite number >= 0" if weight else "a finite number > 0"
        if not _is_real(value):
            raise TypeError(f"distance.{field}={_short(value)} is not a number; allowed: {allowed}")
        if not (math.isfinite(value) and (value >= 0 if weight else value > 0)):
            raise ValueError(f"distance.{field}={value!r} is out of range; allowed: {allowed}")
    if distance.w_v == 0 and distance.w_d == 0:
        raise ValueError(
            f"distance={distance!r} has both weights 0 (every state would be a success); allowed: w_v + w_d > 0"
        )


def _check_simulator(simulator: Any) -> None:
    if simulator is None:
        return
    missing = [m for m in ("reset", "step") if not callable(getattr(simulator, m, None))]
    if not hasattr(simulator, "trim_action"):
        missing.append("trim_action")
    if missing:
        raise TypeError(
            f"simulator={_short(simulator)} lacks {missing}; allowed: None (JSBSim F-16) or an object with "
            "reset() -> state, step(action) -> state and trim_action (gcpo.envs.sim.Simulator)"
        )


def _penalty(info: Mapping[str, Any]) -> float:
    """A step info's failure penalty (0 when it has none, e.g. a reset info)."""
    p = info.get("failure_penalty", 0.0)
    if not _is_real(p):
        raise TypeError(f"info['failure_penalty']={_short(p)} is not a number; allowed: a step info of this env")
    return float(p)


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

    With ``frame_stack`` k > 1 (paper appendix F: the policy's input extended with earlier states,
    a basic remedy for a non-Markovian reward), ``observation`` holds the last k states, newest
    first, ``(8 k,)``; at the reset the first state stands in for the k - 1 before it
    (:func:`gcpo.envs.encoding.stack_states` does the same to a stored episode).

    ## Action Space

    ``Box([-1, -1, -1, 0], [1, 1, 1, 1])``: aileron, elevator, rudder and throttle commands into
    the F-16's flight-control system (``fcs/*-cmd-norm``). The elevator command is added to the
    pitch trim, so ``(0, 0, 0, throttle_trim)`` holds the trimmed level flight (see
    :attr:`trim_action`). Throttle 0.5 is full military power, 1.0 full afterburner. Actions
    outside the box are clipped to it. An action must be 4 real numbers (an array of shape ``(4,)``
    of any int or float dtype, or a list of 4 numbers): another shape, a NaN or infinite entry
    raise ``ValueError``; bools, complex numbers, strings or other objects ``TypeError``.

    ## Reward

    With the distance ``d = w_v |v - v_g| / sigma_v + w_d angle(v, v_g) / sigma_d`` (appendix A.3):

    - ``MR`` (Markovian, eq. 4): 0 if ``d < delta`` at this step, else -1.
    - ``NMR`` (non-Markovian, eq. 5): 0 if ``d < delta`` at each of the last ``n_r`` steps, else -1.

    A failure (crash, extreme state, diverged simulation) pays ``-1 / (1 - gamma)`` instead: the
    discounted value of -1 at every step for ever. That is what a learner whose value net does
    not see the time bootstraps at a timeout (SB3 adds ``gamma * V(s_T)`` to a truncated
    episode's last reward), so a failure is never cheaper than flying on. (A penalty of only the
    steps left to ``T_max``, as in v0, makes an early crash cheaper than a late timeout plus its
    bootstrap, which a learner can exploit by crashing.)

    ``compute_reward(achieved_goal, desired_goal, info)`` recomputes the reward of a step for any
    desired goal (what SB3's ``HerReplayBuffer`` needs to relabel; SB3's ``check_env`` checks it):
    ``0 if <success for desired_goal> else -1``, plus the step's ``info["failure_penalty"]``.

    - ``MR``: success is ``d(achieved_goal, desired_goal) < delta``.
    - ``NMR``: success is ``d < delta`` at each of the last ``n_r`` steps. Every NMR step's info
      carries what that needs: ``info["recent_achieved_goals"]``, the achieved goals of the last
      ``n_r`` steps of the episode, oldest first, this step's last (``bytes`` of ``n_r x 3``
      little-endian float64, unclipped; rows of NaN stand for steps before the episode started
      and for a diverged step, and never count as under ``delta``).
      :meth:`recent_achieved_goals` reads them as an array. ``compute_reward`` judges the desired
      goal against these rows, not against ``achieved_goal`` (whose shape only sets the batch):
      the rows are what the step judged, in full precision. ``bytes`` are immutable: ``deepcopy``
      shares them rather than copying, and they pickle as one flat buffer.
      SB3's ``HerReplayBuffer`` passes the step infos only with ``copy_info_dict=True`` (else
      empty dicts: the MR reward then lacks the failure penalty, the NMR reward raises).

    For the episode's own goal this is the step's reward (up to the float32 rounding of the goal
    in the observation, which matters only for a distance within ~1e-6 of ``delta``). For a
    relabelled goal it is the reward the step would have paid for it, with two simplifications
    that hindsight relabelling makes anyway: the episode's history is the one flown (an earlier
    success for the new goal did not end it), and the failure penalty is the step's, added even
    when the new goal is met on a failure step (``step`` checks success first, so for the
    episode's own goal the two never meet).

    ## Starting State

    Trimmed level flight at 5000 m, 200 m/s, heading 0; always the same state (an exact JSBSim
    reset). The goal is drawn uniformly from the goal space (``self.np_random``), or from the
    goal source set by :meth:`set_goal_source`, or pinned by ``reset(options={"goal": g})``.

    ## Episode End

    Terminated on success (reward 0, see above); on a crash (altitude < 0 m); on an extreme
    state (``v > 400`` m/s, ``|p| > 300`` deg/s, or ``v < 30`` m/s); or when JSBSim returns a
    non-finite state (``sim_diverged``). Truncated after ``max_episode_steps`` (a timeout).
    ``info["termination_reason"]`` says which (``None`` while running) and ``info["distance"]``
    holds ``d`` at every step. ``step`` raises ``RuntimeError`` before the first ``reset``, after
    the episode ended (call ``reset``) and after ``close`` (``reset`` too, then).

    ## Arguments

    - ``goal_space``: ``"easy"``, ``"medium"``, ``"hard"``, a :class:`GoalSpace`, a ``(low, high)``
      pair of 3 numbers each or a ``{"low", "high"[, "name"]}`` dict.
    - ``reward_type``: ``"MR"`` or ``"NMR"``.
    - ``delta``: success tolerance on ``d`` (0.058 ~ 10 m/s plus 3 deg), a finite number > 0.
    - ``n_r``: steps the NMR looks back on (10), an integer >= 1 and, for NMR, <= ``max_episode_steps``
      (success would be impossible otherwise); ignored by MR.
    - ``max_episode_steps``: the episode cap ``T_max`` (400), an integer >= 1.
    - ``gamma``: discount used for the failure penalty (0.995), in (0, 1).
    - ``distance``: :class:`DistanceParams` (w_v, w_d >= 0, not both 0; sigma_v, sigma_d > 0; all finite).
    - ``simulator``: anything with the :class:`gcpo.envs.sim.Simulator` protocol (``reset()``,
      ``step(action)``, ``trim_action``; default: JSBSim F-16).

    Integers are ``int`` or numpy integers (not bools, not floats); numbers are ints or floats.
    A wrong type raises ``TypeError``, a value out of range ``ValueError``, each naming the
    argument, its value and what is allowed.

    ## Version history

    Registered as ``gcpo/VVC-{Easy,Medium,Hard}-{MR,NMR}-v1``; v0 is no longer registered.

    - v1: every reset restores the cached trim exactly (:class:`gcpo.envs.sim.JSBSimF16`: the
      trim's solution is the initial condition, no trim per reset), so every episode starts from
      the bit-identical state; JSBSim's inert models (ground reactions, external and buoyant
      forces, input) are off after the trim; a failure pays ``-1 / (1 - gamma)`` (see Reward);
      the arguments, actions, goals, seeds, options and ``compute_reward`` inputs are checked
      for type and range (``TypeError`` / ``ValueError`` naming what is allowed; v0 checked some
      values only), and ``step`` also refuses to run before the first ``reset`` and after
      ``close``; every NMR step's info carries the last ``n_r`` achieved goals
      (``info["recent_achieved_goals"]``), so ``compute_reward`` relabels any goal under NMR too.
    - v0: first release. Every reset after the first re-ran JSBSim's trim; a failure at step
      ``t`` paid the discounted penalty of the steps left to the horizon,
      ``-(1 - gamma^(T - t + 1)) / (1 - gamma)``; the NMR ``compute_reward`` raised
      ``NotImplementedError``.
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
        frame_stack: int = 1,
    ) -> None:
        super().__init__()
        space = _check_goal_space(goal_space)
        if not isinstance(reward_type, str):
            raise TypeError(f"reward_type={_short(reward_type)} is not a string; allowed: {list(REWARD_TYPES)}")
        if reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type={reward_type!r} is unknown; allowed: {list(REWARD_TYPES)}")
        _check_number("delta", delta, "a finite number > 0", lambda x: x > 0)
        _check_integer("n_r", n_r, 1)
        _check_integer("max_episode_steps", max_episode_steps, 1)
        if reward_type == "NMR" and n_r > max_episode_steps:
            raise ValueError(
                f"n_r={n_r!r} exceeds max_episode_steps={max_episode_steps!r}: an NMR success needs n_r steps "
                f"under delta, so no episode could succeed; allowed: 1 <= n_r <= max_episode_steps"
            )
        _check_number("gamma", gamma, "a number in (0, 1)", lambda x: 0.0 < x < 1.0)
        _check_integer("frame_stack", frame_stack, 1)
        _check_distance(distance)
        _check_simulator(simulator)
        self.goal_space = space
        self.reward_type: RewardType = reward_type
        self.delta = float(delta)
        self.n_r = int(n_r) if reward_type == "NMR" else 1
        self.max_episode_steps = int(max_episode_steps)
        self.gamma = float(gamma)
        self.frame_stack = int(frame_stack)
        self._history: list[np.ndarray] = []  # the k - 1 states before the newest (frame_stack > 1)
        self.distance_params = distance
        self.sim: Simulator = simulator if simulator is not None else JSBSimF16()
        self._goal_source: GoalSource | None = None
        self._nmr = reward_type == "NMR"

        glow = np.asarray(self.goal_space.low, dtype=np.float32)
        ghigh = np.asarray(self.goal_space.high, dtype=np.float32)
        # achieved goals may leave the goal box while flying: bound them by the state bounds
        ag_low = STATE_LOW[[3, 4, 5]]
        ag_high = STATE_HIGH[[3, 4, 5]]
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(
                    np.tile(STATE_LOW, self.frame_stack), np.tile(STATE_HIGH, self.frame_stack), dtype=np.float32
                ),
                "achieved_goal": spaces.Box(ag_low, ag_high, dtype=np.float32),
                "desired_goal": spaces.Box(
                    np.minimum(glow, ag_low), np.maximum(ghigh, ag_high), dtype=np.float32
                ),
            }
        )
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._goal = np.zeros(3, dtype=np.float64)
        self._distance = distance_to(0.0, 0.0, 0.0, distance)  # d(v, mu, chi) to the episode's goal
        self._goal32 = np.zeros(3, dtype=np.float32)
        self._state = [0.0] * 8  # the last finite state, plain floats
        # JSBSimF16's float paths (any other Simulator goes through its protocol's arrays)
        self._step_values = self.sim.step_values if isinstance(self.sim, JSBSimF16) else None
        self._steps = 0
        self._under = 0
        self._recent = _NAN3 * self.n_r
        self._done = True  # no episode running: before the first reset, after its end, after close
        self._was_reset = False
        self._closed = False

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
        if source is not None and not callable(source):
            raise TypeError(f"source={_short(source)} is not callable; allowed: None or a function rng -> goal | None")
        self._goal_source = source

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if self._closed:
            raise RuntimeError("reset() called on a closed env; make a new env")
        if seed is not None:
            if not _is_int(seed):
                raise TypeError(f"seed={_short(seed)} is not an integer; allowed: None or an integer >= 0")
            if seed < 0:
                raise ValueError(f"seed={seed!r} is negative; allowed: None or an integer >= 0")
            seed = int(seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options={_short(options)} is not a dict; allowed: None or {{'goal': (v, mu, chi)}}")
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"goal"}
        if unknown:
            raise ValueError(
                f"options={_short(options)} has unknown reset options {sorted(map(str, unknown))}; allowed: ['goal']"
            )
        goal = options.get("goal")
        name = "options['goal']"
        if goal is None and self._goal_source is not None:
            goal = self._goal_source(self.np_random)
            name = "the goal from the goal source"
        if goal is None:
            goal = self.goal_space.sample(self.np_random)
            name = "the sampled goal"
        goal = self._check_goal(goal, name)
        self._goal = goal
        self._distance = distance_to(*goal.tolist(), self.distance_params)
        self._goal32 = goal.astype(np.float32)
        if self._step_values is not None:
            self._state = self.sim.reset_values()  # type: ignore[attr-defined]
        else:
            self._state = np.asarray(self.sim.reset(), dtype=np.float64).tolist()
        self._steps = 0
        self._under = 0
        self._recent = _NAN3 * self.n_r
        self._done = False
        self._was_reset = True
        self._history = []
        d = self._distance(*self._state[3:6])
        return self._obs(), {"distance": d, "goal": self._goal.copy()}

    def step(self, action):
        if self._done:
            self._refuse_step()
        # the fast path: SB3's float32 (4,) arrays and float64 ones, as plain floats (exact)
        if type(action) is np.ndarray and action.shape == _SHAPE4 and (action.dtype is _F32 or action.dtype is _F64):
            a0, a1, a2, a3 = action.tolist()
        else:
            a0, a1, a2, a3 = self._action_array(action).tolist()
        if not math.isfinite(a0 + a1 + a2 + a3) and not all(map(math.isfinite, (a0, a1, a2, a3))):
            raise ValueError(
                f"action={_short(action)} contains NaN or infinite values; allowed: finite numbers "
                f"(values outside [{ACTION_LOW.tolist()}, {ACTION_HIGH.tolist()}] are clipped)"
            )
        # clipped to the action box as np.minimum(np.maximum(a, low), high) clips (a value equal to a
        # bound gives the bound: -0.0 at a bound of 0.0 gives 0.0)
        a0 = _A0_LOW if a0 <= _A0_LOW else _A0_HIGH if a0 >= _A0_HIGH else a0
        a1 = _A1_LOW if a1 <= _A1_LOW else _A1_HIGH if a1 >= _A1_HIGH else a1
        a2 = _A2_LOW if a2 <= _A2_LOW else _A2_HIGH if a2 >= _A2_HIGH else a2
        a3 = _A3_LOW if a3 <= _A3_LOW else _A3_HIGH if a3 >= _A3_HIGH else a3
        if self._step_values is not None:
            state = self._step_values(a0, a1, a2, a3)
        else:  # any other Simulator: the protocol's array in, array out
            state = np.asarray(self.sim.step(np.array([a0, a1, a2, a3], dtype=np.float64)), dtype=np.float64).tolist()
        self._steps += 1
        reason: str | None = None
        phi, theta, psi, v, mu, chi, p, h = state  # plain floats (math on numpy scalars is slower)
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
        if self._nmr:  # what compute_reward needs to judge any goal (immutable bytes: shared, never copied)
            info[RECENT_GOALS_KEY] = self._recent = self._recent[24:] + (
                _NAN3 if reason == "sim_diverged" else _PACK3(v, mu, chi)
            )
        return self._obs(), float(reward), terminated, truncated, info

    def close(self) -> None:
        """End the env: later ``step`` and ``reset`` calls raise ``RuntimeError``. Idempotent."""
        self._closed = True
        self._done = True
        super().close()

    def recent_achieved_goals(self, info: Mapping[str, Any]) -> np.ndarray:
        """The achieved goals ``(n_r, 3)`` of the last ``n_r`` steps (oldest first) that an NMR step's
        ``info`` carries; NaN rows for steps before the episode started or a diverged step."""
        return self._recent_rows(info, "info").reshape(self.n_r, 3)

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        """The reward of eq. 4 (MR) or eq. 5 (NMR) for (batches of) goals, plus the failure penalty.

        ``achieved_goal`` and ``desired_goal`` have shape ``(..., 3)`` (broadcast against each
        other); ``info`` is one step's info dict (applied to the whole batch) or a sequence or
        array of them, one per element of the batch (as SB3's ``HerReplayBuffer`` passes them).
        Returns a float for a single pair, else a float64 array of the batch's shape. The MR
        reward judges ``achieved_goal``; the NMR reward judges the achieved goals of the last
        ``n_r`` steps in ``info["recent_achieved_goals"]`` (see the class doc), so it equals the
        step's reward for the episode's goal and relabels exactly for any other goal.
        """
        ag = _real_array(achieved_goal, "achieved_goal", "an array of shape (..., 3) of numbers (v, mu, chi)")
        dg = _real_array(desired_goal, "desired_goal", "an array of shape (..., 3) of numbers (v, mu, chi)")
        for name, g, raw in (("achieved_goal", ag, achieved_goal), ("desired_goal", dg, desired_goal)):
            if g.ndim == 0 or g.shape[-1] != 3:
                raise ValueError(f"{name}={_short(raw)} has shape {g.shape}; allowed: (..., 3) (v, mu, chi)")
            if not np.isfinite(g).all():
                raise ValueError(f"{name}={_short(raw)} contains NaN or infinite values; allowed: finite numbers")
        try:
            batch = np.broadcast_shapes(ag.shape[:-1], dg.shape[:-1])
        except ValueError:
            raise ValueError(
                f"achieved_goal of shape {ag.shape} and desired_goal of shape {dg.shape} do not broadcast; "
                "allowed: shapes (..., 3) that broadcast against each other"
            ) from None
        if isinstance(info, Mapping):
            infos = None
        elif isinstance(info, (list, tuple, np.ndarray)):
            infos = np.asarray(info, dtype=object).ravel().tolist() if not isinstance(info, list) else info
            size = math.prod(batch)
            bad = next((i for i in infos if type(i) is not dict and not isinstance(i, Mapping)), _NONE)
            if bad is not _NONE:
                raise TypeError(f"info holds a {type(bad).__name__} ({_short(bad)}); allowed: step info dicts")
            if len(infos) != size:
                raise ValueError(
                    f"info holds {len(infos)} step infos for a batch of {size} goals (shape {batch}); allowed: one "
                    "info dict for the whole batch, or one per goal (the failure penalties would be misassigned)"
                )
        elif info is None and not self._nmr:
            infos = None
            info = {}
        else:
            raise TypeError(
                f"info={_short(info)} is a {type(info).__name__}; allowed: a step info dict or a sequence of them"
                + ("" if self._nmr else " (or None: no failure penalty)")
            )
        if infos is None:
            pen: float | np.ndarray = _penalty(info)
        else:
            pens = [i.get("failure_penalty", 0.0) for i in infos]
            if not all(type(p) is float for p in pens):  # the env's own are floats: check the others
                pens = [_penalty(i) for i in infos]
            pen = np.array(pens, dtype=np.float64).reshape(batch)
        if not self._nmr:
            d = goal_distance(ag, dg, self.distance_params)
            success = d < self.delta
        else:
            if infos is None:
                rows = self._recent_rows(info, "info").reshape(self.n_r, 3)
            else:
                blobs = [i.get(RECENT_GOALS_KEY) for i in infos]
                size = 24 * self.n_r
                if not all(type(b) is bytes and len(b) == size for b in blobs):
                    blobs = [self._recent_bytes(i, f"info[{k}]") for k, i in enumerate(infos)]  # raises
                blob = b"".join(blobs)
                rows = np.frombuffer(blob, dtype="<f8").reshape(batch + (self.n_r, 3))
            d = goal_distance(rows, dg[..., None, :], self.distance_params)  # (..., n_r); NaN rows fail
            success = np.all(d < self.delta, axis=-1)
            success = np.broadcast_to(success, batch)
        r = np.where(success, 0.0, -1.0) + pen
        return float(r) if np.ndim(r) == 0 else r.astype(np.float64)

    # ------------------------------------------------------------------ checks
    def _refuse_step(self) -> None:
        if self._closed:
            raise RuntimeError("step() called on a closed env; make a new env")
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        raise RuntimeError("step() called on a finished episode; call reset() first")

    def _action_array(self, action: Any) -> np.ndarray:
        """An action that is not a float32 or float64 array of shape (4,) as such an array (or raises)."""
        if type(action) is list and len(action) == 4 and _BOOL_TYPES.isdisjoint(map(type, action)):
            try:
                a = np.asarray(action)  # other objects inside are caught below
            except (ValueError, TypeError):  # ragged
                return self._check_action(action)
        elif type(action) is np.ndarray:
            a = action
        else:
            return self._check_action(action)
        if a.shape != _SHAPE4 or (a.dtype is not _F32 and a.dtype is not _F64):
            a = self._check_action(action)
        return a

    def _check_action(self, action: Any) -> np.ndarray:
        """The slow path of ``step``'s action check: any other dtype or shape (raises, or a float64 array)."""
        allowed = "4 real numbers (aileron, elevator, rudder, throttle), an array of shape (4,) or a list"
        a = _real_array(action, "action", allowed)
        if a.shape != _SHAPE4:
            raise ValueError(f"action={_short(action)} has shape {a.shape}; allowed: {allowed}")
        return a

    def _check_goal(self, goal: Any, name: str) -> np.ndarray:
        allowed = f"3 finite numbers (v [m/s], mu [deg], chi [deg]) inside the {self.goal_space.name} goal space"
        g = _real_array(goal, name, allowed)
        if g.shape != (3,):
            raise ValueError(f"{name}={_short(goal)} has shape {g.shape}; allowed: {allowed} (shape (3,))")
        if not np.isfinite(g).all():
            raise ValueError(f"{name}={_short(goal)} contains NaN or infinite values; allowed: {allowed}")
        if not self.goal_space.contains(g):
            raise ValueError(
                f"{name}={_short(goal)}: goal {g.tolist()} lies outside the {self.goal_space.name} goal space; "
                f"allowed: low={list(self.goal_space.low)} <= goal <= high={list(self.goal_space.high)}"
            )
        return np.array(g, dtype=np.float64)  # a copy: the caller's array may change later

    def _recent_bytes(self, info: Mapping[str, Any], name: str) -> bytes:
        rows = info.get(RECENT_GOALS_KEY)
        if type(rows) is not bytes or len(rows) != 24 * self.n_r:
            if rows is None:
                raise ValueError(
                    f"{name} has no {RECENT_GOALS_KEY!r} (keys {sorted(map(str, info))}): the NMR reward needs the "
                    "achieved goals of the last n_r steps; allowed: the info of a step of this env (SB3's "
                    "HerReplayBuffer passes the step infos only with copy_info_dict=True)"
                )
            raise ValueError(
                f"{name}[{RECENT_GOALS_KEY!r}]={_short(rows)} is not {self.n_r} x 3 float64 bytes "
                f"({24 * self.n_r} bytes); allowed: the info of a step of an NMR env with n_r={self.n_r}"
            )
        return rows

    def _recent_rows(self, info: Any, name: str) -> np.ndarray:
        if not isinstance(info, Mapping):
            raise TypeError(f"{name}={_short(info)} is a {type(info).__name__}; allowed: a step info dict")
        return np.frombuffer(self._recent_bytes(info, name), dtype="<f8")

    # ------------------------------------------------------------------ helpers
    def _obs(self) -> dict[str, np.ndarray]:
        # clipped to the state bounds in float64 (as np.minimum(np.maximum(s, low), high)), then
        # rounded to float32; unrolled, the per-step path
        x0, x1, x2, x3, x4, x5, x6, x7 = self._state
        (l0, l1, l2, l3, l4, l5, l6, l7), (h0, h1, h2, h3, h4, h5, h6, h7) = _STATE_LOWS, _STATE_HIGHS
        state = np.array(
            [
                l0 if x0 <= l0 else h0 if x0 >= h0 else x0, l1 if x1 <= l1 else h1 if x1 >= h1 else x1,
                l2 if x2 <= l2 else h2 if x2 >= h2 else x2, l3 if x3 <= l3 else h3 if x3 >= h3 else x3,
                l4 if x4 <= l4 else h4 if x4 >= h4 else x4, l5 if x5 <= l5 else h5 if x5 >= h5 else x5,
                l6 if x6 <= l6 else h6 if x6 >= h6 else x6, l7 if x7 <= l7 else h7 if x7 >= h7 else x7,
            ],
            dtype=np.float32,
        )  # fmt: skip
        if self.frame_stack == 1:
            return {"observation": state, "achieved_goal": state[3:6].copy(), "desired_goal": self._goal32.copy()}
        hist = self._history or [state] * (self.frame_stack - 1)  # after a reset: the first state
        stacked = np.concatenate([state, *hist])
        self._history = [state, *hist[:-1]]
        return {"observation": stacked, "achieved_goal": state[3:6].copy(), "desired_goal": self._goal32.copy()}
