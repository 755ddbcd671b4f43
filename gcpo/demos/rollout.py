"""Fly one controller on goals with the goal pinned, recording every trajectory.

A *controller spec* is a small picklable tuple that says how to build the controller inside a
worker process (the controller itself may hold a JSBSim-free PID state or a torch module that is
better built where it runs):

| spec | controller |
|------|------------|
| ``("pid", name)`` or ``("pid", name, kwargs)`` | ``gcpo.demos.pid.make_demonstrator(name, **kwargs)`` |
| ``("policy", path)`` | a saved policy acting deterministically: ``("import", POLICY_CONTROLLER, {"path": path})`` |
| ``("import", "module:factory", kwargs)`` | ``factory(**kwargs)``, anything with ``reset``/``act`` |

A policy controller belongs to the learners' layer (:class:`gcpo.rl.policies.PolicyController`),
which sits above this one: :func:`make_controller` imports it by the name in
:data:`POLICY_CONTROLLER` when a ``("policy", path)`` spec is built, and this module never imports
it otherwise.

A controller has ``reset(goal: np.ndarray) -> None`` (called after every env reset, with the
pinned goal) and ``act(obs: dict) -> np.ndarray`` (4 commands). Actions are clipped to the
env's action box and cast to float32 *before* they are applied (:func:`applied_action`), so the
stored actions are exactly the ones the simulator saw and every stored trajectory replays
bit-identically (:func:`replay_actions`).

Each episode is seeded from ``(seed, goal index)`` only (:func:`episode_seed`), so a goal's
episode never depends on which worker or chunk flies it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
from gcpo.envs.vvc_env import TERMINATION_REASONS, VelocityVectorControlEnv

REASONS: tuple[str, ...] = TERMINATION_REASONS + ("actions_exhausted",)
"""termination-reason codes used in stored records (index = code); the last one is a replay
that ran out of actions before the episode ended"""

REASON_CODE: dict[str, int] = {r: i for i, r in enumerate(REASONS)}

ControllerSpec = tuple
"""``("pid", name[, kwargs])``, ``("policy", path)`` or ``("import", "module:factory"[, kwargs])``"""

POLICY_CONTROLLER = "gcpo.rl.policies:PolicyController"
"""the factory of a ``("policy", path)`` spec, called as ``factory(path=path)``"""

_ACT_LOW32 = np.asarray(ACTION_LOW, dtype=np.float32)
_ACT_HIGH32 = np.asarray(ACTION_HIGH, dtype=np.float32)


class Controller(Protocol):
    """What a rollout needs from a demonstrator or a policy."""

    def reset(self, goal: np.ndarray) -> None: ...

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Episode:
    """One flown episode.

    Shapes (``T = length``; the trajectory arrays have 0 rows when it was not kept, see
    :attr:`has_trajectory`):

    - ``goal (3,)`` float64: the pinned goal (v, mu, chi)
    - ``observation (T+1, 8)``, ``achieved_goal (T+1, 3)``, ``desired_goal (T+1, 3)`` float32:
      the dict observations, from the reset one to the terminal one
    - ``actions (T, 4)`` float32: the (clipped) commands applied
    """

    index: int
    """position of the goal in the list that was flown"""
    seed: int
    """the env seed of this episode (:func:`episode_seed`)"""
    goal: np.ndarray
    success: bool
    """the episode ended with ``termination_reason == "success"``"""
    length: int
    """number of env steps T"""
    reason: str
    """termination reason, one of :data:`REASONS`"""
    observation: np.ndarray
    achieved_goal: np.ndarray
    desired_goal: np.ndarray
    actions: np.ndarray

    @property
    def has_trajectory(self) -> bool:
        return self.actions.shape[0] == self.length and self.observation.shape[0] == self.length + 1

    @property
    def obs(self) -> dict[str, np.ndarray]:
        return {"observation": self.observation, "achieved_goal": self.achieved_goal, "desired_goal": self.desired_goal}


def episode_seed(seed: int, index: int) -> int:
    """The env seed of goal ``index`` in a collection seeded with ``seed`` (a uint32)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, np.uint32)[0])


def clip_actions(
    actions: np.ndarray, low: np.ndarray = _ACT_LOW32, high: np.ndarray = _ACT_HIGH32, *, dtype: Any = np.float32
) -> np.ndarray:
    """``(..., 4)`` actions as ``dtype`` (float32 unless told), clipped into the box
    ``[low, high]`` (default: the env's action box)."""
    a = np.minimum(np.maximum(np.asarray(actions, dtype=dtype), low), high)
    return a.astype(dtype, copy=False)


def applied_action(action: np.ndarray) -> np.ndarray:
    """A controller's output as the float32 action the env applies (:func:`clip_actions`);
    ``ValueError`` unless it is 4 finite numbers."""
    a = np.asarray(action, dtype=np.float32).reshape(-1)
    if a.shape != (4,):
        raise ValueError(f"a controller must return 4 commands, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"a controller returned a non-finite action {a.tolist()}")
    return clip_actions(a)


# ---------------------------------------------------------------------------- controllers
def check_spec(spec: ControllerSpec) -> ControllerSpec:
    """Validate a controller spec's shape (not that its target exists); return it as a tuple."""
    if not isinstance(spec, (tuple, list)) or not spec or not isinstance(spec[0], str):
        raise ValueError(f"controller spec must be a tuple like ('pid', 'classic'), got {spec!r}")
    spec = tuple(spec)
    kind = spec[0]
    if kind == "pid" and len(spec) in (2, 3) and isinstance(spec[1], str):
        return spec
    if kind == "policy" and len(spec) == 2:
        return (kind, str(spec[1]))
    if kind == "import" and len(spec) in (2, 3) and isinstance(spec[1], str) and ":" in spec[1]:
        return spec
    raise ValueError(
        f"controller spec {spec!r} is not one of ('pid', name[, kwargs]), ('policy', path), "
        "('import', 'module:factory'[, kwargs])"
    )


def make_controller(spec: ControllerSpec) -> Controller:
    """Build the controller a spec describes (in the process that will use it)."""
    spec = check_spec(spec)
    kind = spec[0]
    kwargs = dict(spec[2]) if len(spec) > 2 and spec[2] else {}
    if kind == "pid":
        from gcpo.demos.pid import make_demonstrator

        return make_demonstrator(spec[1], **kwargs)
    if kind == "policy":
        target, kwargs = POLICY_CONTROLLER, {"path": spec[1]}
    else:
        target = spec[1]
    module, _, attr = target.partition(":")
    factory = getattr(importlib.import_module(module), attr)
    return factory(**kwargs)


def make_env(env_kwargs: Mapping[str, Any]) -> VelocityVectorControlEnv:
    """A fresh VVC env from keyword arguments."""
    return VelocityVectorControlEnv(**dict(env_kwargs))


# ---------------------------------------------------------------------------- episodes
def empty_trajectory() -> dict[str, np.ndarray]:
    """The trajectory fields of an :class:`Episode` that keeps only its outcome (0 rows each)."""
    return {
        "observation": np.zeros((0, 8), np.float32),
        "achieved_goal": np.zeros((0, 3), np.float32),
        "desired_goal": np.zeros((0, 3), np.float32),
        "actions": np.zeros((0, 4), np.float32),
    }


def _episode(index, seed, goal, success, length, reason, obs_rows, act_rows, keep) -> Episode:
    if keep:
        traj = {
            "observation": np.stack([o["observation"] for o in obs_rows]).astype(np.float32, copy=False),
            "achieved_goal": np.stack([o["achieved_goal"] for o in obs_rows]).astype(np.float32, copy=False),
            "desired_goal": np.stack([o["desired_goal"] for o in obs_rows]).astype(np.float32, copy=False),
            "actions": np.stack(act_rows).astype(np.float32, copy=False) if act_rows else np.zeros((0, 4), np.float32),
        }
    else:
        traj = empty_trajectory()
    return Episode(
        index=int(index),
        seed=int(seed),
        goal=np.asarray(goal, dtype=np.float64).copy(),
        success=bool(success),
        length=int(length),
        reason=str(reason),
        **traj,
    )


def _copy_obs(obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: np.array(obs[k], dtype=np.float32, copy=True) for k in ("observation", "achieved_goal", "desired_goal")}


def run_episode(
    env: VelocityVectorControlEnv,
    controller: Controller,
    goal: np.ndarray,
    *,
    seed: int,
    index: int = 0,
    keep_trajectory: bool = True,
) -> Episode:
    """Fly ``controller`` on ``goal`` (pinned) until the episode terminates or is truncated."""
    goal = np.asarray(goal, dtype=np.float64).reshape(3)
    obs, _ = env.reset(seed=int(seed), options={"goal": goal})
    controller.reset(goal.copy())
    obs_rows = [_copy_obs(obs)]
    act_rows: list[np.ndarray] = []
    while True:
        a = applied_action(controller.act(obs))
        obs, _, terminated, truncated, info = env.step(a)
        act_rows.append(a)
        obs_rows.append(_copy_obs(obs))
        if terminated or truncated:
            break
    reason = info["termination_reason"]
    success = reason == "success"
    return _episode(index, seed, goal, success, len(act_rows), reason, obs_rows, act_rows, keep_trajectory or success)


def replay_actions(
    env: VelocityVectorControlEnv, goal: np.ndarray, actions: np.ndarray, *, seed: int, index: int = 0
) -> Episode:
    """Apply a fixed action sequence open-loop with ``goal`` pinned; record what happens.

    The episode stops where the env ends it (which may be before the last action, e.g. an earlier
    success) or when the actions run out (reason ``actions_exhausted``, not a success).
    """
    goal = np.asarray(goal, dtype=np.float64).reshape(3)
    actions = np.asarray(actions, dtype=np.float32)
    obs, _ = env.reset(seed=int(seed), options={"goal": goal})
    obs_rows = [_copy_obs(obs)]
    act_rows: list[np.ndarray] = []
    reason = "actions_exhausted"
    for a in actions:
        a = applied_action(a)
        obs, _, terminated, truncated, info = env.step(a)
        act_rows.append(a)
        obs_rows.append(_copy_obs(obs))
        if terminated or truncated:
            reason = info["termination_reason"]
            break
    success = reason == "success"
    return _episode(index, seed, goal, success, len(act_rows), reason, obs_rows, act_rows, True)


def rollout(
    goals: Sequence[Sequence[float]] | np.ndarray,
    controller_spec: ControllerSpec,
    *,
    env_kwargs: Mapping[str, Any],
    seed: int,
    indices: Sequence[int] | None = None,
    keep_failures: bool = False,
    env: VelocityVectorControlEnv | None = None,
    controller: Controller | None = None,
) -> list[Episode]:
    """Fly every goal in one process; goal ``k`` is seeded with ``episode_seed(seed, indices[k])``.

    ``indices`` are the goals' positions in the whole collection (default ``0..len-1``).
    Failed episodes keep only their outcome unless ``keep_failures``.
    """
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    idx = list(range(len(goals))) if indices is None else [int(i) for i in indices]
    if len(idx) != len(goals):
        raise ValueError(f"{len(idx)} indices for {len(goals)} goals")
    env = env if env is not None else make_env(env_kwargs)
    controller = controller if controller is not None else make_controller(controller_spec)
    return [
        run_episode(env, controller, g, seed=episode_seed(seed, i), index=i, keep_trajectory=keep_failures)
        for i, g in zip(idx, goals)
    ]
