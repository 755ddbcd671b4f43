"""Evaluate a policy on pinned goals; success under both rewards, length and control smoothness.

MR and NMR success from one rollout
-----------------------------------
Every goal is flown once, on an env with the **non-Markovian** reward (``reward_type="NMR"``,
the given ``n_r``) and otherwise the caller's ``env_kwargs``. The policy never sees the reward
type, so an MR episode is exactly the prefix of that rollout up to its first step with
``d < delta`` (an MR env ends the episode on its first success). From the distance sequence:

- MR success: some step has ``d < delta``; MR length = the first such step (1-based);
- NMR success: ``n_r`` consecutive steps with ``d < delta`` (the NMR env's own ``success``);
  NMR length = the rollout's length.

Failures (crash, extreme state) and timeouts end both alike. ``EvalResult.success``,
``length``, ``final_achieved`` and ``termination_reason`` follow ``env_kwargs["reward_type"]``
(default NMR, like the env).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy

from gcpo.demos.rollout import Controller, applied_action, clip_actions
from gcpo.envs.encoding import encode_observation
from gcpo.envs.vvc_env import VelocityVectorControlEnv
from gcpo.quality import control_smoothness  # noqa: F401  (re-exported: I_s of demos and policies alike)
from gcpo.rl.policies import deterministic_actor


@dataclass
class EvalResult:
    """Per-goal results of :func:`evaluate_policy_on_goals` (arrays of length ``n``)."""

    goals: np.ndarray
    """(n, 3) the requested goals, in order"""
    reward_type: str
    """the reward type of ``env_kwargs`` (which the generic fields follow)"""
    delta: float
    n_r: int
    success_nmr: np.ndarray
    """(n,) bool: ``n_r`` consecutive steps with d < delta"""
    success_mr: np.ndarray
    """(n,) bool: some step with d < delta"""
    length_nmr: np.ndarray
    """(n,) int: steps of the NMR episode"""
    length_mr: np.ndarray
    """(n,) int: steps of the MR episode (first d < delta, else as the NMR episode)"""
    achieved_nmr: np.ndarray
    """(n, 3) achieved goal (v, mu, chi) at the end of the NMR episode"""
    achieved_mr: np.ndarray
    """(n, 3) achieved goal at the end of the MR episode"""
    reason_nmr: list[str]
    """termination reason of the NMR episode"""
    reason_mr: list[str]
    """termination reason of the MR episode"""
    final_distance_nmr: np.ndarray
    """(n,) distance d at the last step of the NMR episode"""
    actions_nmr: list[np.ndarray] | None = field(default=None, repr=False)
    """per goal, the (T, 4) clipped actions of the NMR episode (``record_actions=True``)"""

    def __len__(self) -> int:
        return len(self.goals)

    @property
    def is_mr(self) -> bool:
        return self.reward_type == "MR"

    @property
    def success(self) -> np.ndarray:
        """success under ``reward_type``"""
        return self.success_mr if self.is_mr else self.success_nmr

    @property
    def length(self) -> np.ndarray:
        """episode length under ``reward_type``"""
        return self.length_mr if self.is_mr else self.length_nmr

    @property
    def final_achieved(self) -> np.ndarray:
        """final achieved goal under ``reward_type``"""
        return self.achieved_mr if self.is_mr else self.achieved_nmr

    @property
    def termination_reason(self) -> list[str]:
        """termination reason under ``reward_type``"""
        return self.reason_mr if self.is_mr else self.reason_nmr

    @property
    def actions(self) -> list[np.ndarray] | None:
        """per goal, the actions of the episode under ``reward_type`` (None unless recorded)"""
        if self.actions_nmr is None:
            return None
        if not self.is_mr:
            return self.actions_nmr
        return [a[:n] for a, n in zip(self.actions_nmr, self.length_mr)]


def concat_results(parts: Sequence[EvalResult]) -> EvalResult:
    """One :class:`EvalResult` of the goals of ``parts``, in their order (the parts of one
    evaluation flown by several processes: the same reward type, delta and n_r)."""
    if not parts:
        raise ValueError("no evaluation results to join")
    first = parts[0]
    if any((p.reward_type, p.delta, p.n_r) != (first.reward_type, first.delta, first.n_r) for p in parts):
        raise ValueError("the parts come from evaluations of different reward types, deltas or n_r")
    if len(parts) == 1:
        return first
    arrays = ("goals", "success_nmr", "success_mr", "length_nmr", "length_mr", "achieved_nmr", "achieved_mr",
              "final_distance_nmr")  # fmt: skip
    actions = None if any(p.actions_nmr is None for p in parts) else [a for p in parts for a in p.actions_nmr]
    return EvalResult(
        reward_type=first.reward_type, delta=first.delta, n_r=first.n_r,
        reason_nmr=[r for p in parts for r in p.reason_nmr], reason_mr=[r for p in parts for r in p.reason_mr],
        actions_nmr=actions, **{name: np.concatenate([getattr(p, name) for p in parts]) for name in arrays},
    )


def _as_policy(policy_or_model: BasePolicy | BaseAlgorithm) -> BasePolicy:
    if isinstance(policy_or_model, BaseAlgorithm):
        return policy_or_model.policy
    if isinstance(policy_or_model, BasePolicy):
        return policy_or_model
    raise TypeError(f"expected an SB3 policy or model, got {type(policy_or_model).__name__}")


FORWARD_BLOCK = 16
"""rows per policy forward in :func:`blockwise`"""


def blockwise(fn: Callable[[th.Tensor], th.Tensor], x: th.Tensor, block: int = FORWARD_BLOCK) -> th.Tensor:
    """``fn(x)`` computed on blocks of exactly ``block`` rows (the last one padded with zeros), so
    that each row's result does not depend on how many rows were batched with it: the CPU's
    matrix kernels round differently for different batch sizes, and a forward of 7 rows differs
    in the last bits from the same rows among 16. With blocks of a fixed size the evaluation's
    number of envs is a pure speed knob (tests/rl/test_evaluation.py checks it)."""
    n = x.shape[0]
    pad = (-n) % block
    if pad:
        x = th.cat([x, x.new_zeros((pad, *x.shape[1:]))])
    if x.shape[0] == block:
        return fn(x)[:n]
    return th.cat([fn(x[i : i + block]) for i in range(0, x.shape[0], block)])[:n]


@dataclass(frozen=True)
class Controllers:
    """A demonstrator as an evaluated actor: ``make()`` builds one controller of
    :mod:`gcpo.demos` (``reset(goal)`` at every episode, ``act(raw observation)``) per evaluation
    env, so each keeps its own state (a PID's integrators) across its episode's steps. Its
    actions go through :func:`gcpo.demos.rollout.applied_action`, as in a demonstration rollout,
    so a goal flown here is the episode the collection would fly."""

    make: Callable[[], Controller]


class GoalEvaluator:
    """Reusable evaluation envs (``n_envs`` NMR :class:`VelocityVectorControlEnv` objects).

    Building a JSBSim model takes time; a callback that evaluates often keeps one evaluator.
    See :func:`evaluate_policy_on_goals` for the semantics.
    """

    def __init__(self, *, env_kwargs: Mapping[str, Any], n_envs: int = 8) -> None:
        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        kwargs = dict(env_kwargs)
        self.reward_type = str(kwargs.get("reward_type", "NMR"))
        kwargs["reward_type"] = "NMR"
        self.env_kwargs = kwargs
        self.envs = [VelocityVectorControlEnv(**kwargs) for _ in range(int(n_envs))]
        self.goal_space = self.envs[0].goal_space
        self.delta = self.envs[0].delta
        self.n_r = self.envs[0].n_r

    def evaluate(
        self,
        policy_or_model: BasePolicy | BaseAlgorithm | Controllers | Callable[..., Any],
        goals: np.ndarray,
        *,
        deterministic: bool = True,
        record_actions: bool = False,
        seed: int = 0,
    ) -> EvalResult:
        """Fly every goal once; see :func:`evaluate_policy_on_goals`."""
        raw_actor = None
        controllers: list[Controller] | None = None
        if isinstance(policy_or_model, Controllers):
            controllers = [policy_or_model.make() for _ in self.envs]
            policy = _RawActorShim(self.envs[0].action_space)
        elif callable(policy_or_model) and not isinstance(policy_or_model, (BasePolicy, BaseAlgorithm)):
            # any actor on raw (batched) dict observations, e.g. the SAC+HER baseline's
            raw_actor = policy_or_model
            policy = _RawActorShim(self.envs[0].action_space)
        else:
            policy = _as_policy(policy_or_model)
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
        n = len(goals)
        if n and not np.all(self.goal_space.contains(goals)):
            bad = goals[~self.goal_space.contains(goals)][0]
            raise ValueError(f"goal {bad.tolist()} lies outside the {self.goal_space.name} goal space")
        delta = self.delta
        gen = th.Generator(device=policy.device).manual_seed(int(seed)) if not deterministic else None
        actor = deterministic_actor(policy) if deterministic and raw_actor is None else None
        low = policy.action_space.low
        high = policy.action_space.high

        success_nmr = np.zeros(n, dtype=bool)
        success_mr = np.zeros(n, dtype=bool)
        length_nmr = np.zeros(n, dtype=np.int64)
        length_mr = np.zeros(n, dtype=np.int64)
        achieved_nmr = np.zeros((n, 3))
        achieved_mr = np.full((n, 3), np.nan)
        reason_nmr = [""] * n
        reason_mr = [""] * n
        final_d = np.zeros(n)
        actions_out: list[np.ndarray] | None = [np.empty((0, 4), np.float32)] * n if record_actions else None

        slots: list[int | None] = [None] * len(self.envs)  # goal index flown by each env
        obs_rows: list[dict[str, np.ndarray] | None] = [None] * len(self.envs)
        act_buf: list[list[np.ndarray]] = [[] for _ in self.envs]
        next_goal = 0

        def start(k: int) -> None:
            nonlocal next_goal
            if next_goal >= n:
                slots[k] = None
                return
            i = next_goal
            next_goal += 1
            obs, _ = self.envs[k].reset(options={"goal": goals[i]})
            if controllers is not None:
                controllers[k].reset(goals[i].copy())
            slots[k] = i
            obs_rows[k] = obs
            act_buf[k] = []

        for k in range(len(self.envs)):
            start(k)
        was_training = policy.training
        policy.set_training_mode(False)
        try:
            while any(s is not None for s in slots):
                active = [k for k, s in enumerate(slots) if s is not None]
                batch = {
                    key: np.stack([obs_rows[k][key] for k in active])  # type: ignore[index]
                    for key in ("observation", "achieved_goal", "desired_goal")
                }
                if controllers is not None:  # each env's own controller on its own raw observation
                    acts = np.stack([applied_action(controllers[k].act(obs_rows[k])) for k in active])
                elif raw_actor is not None:
                    raw = np.asarray(raw_actor(batch), dtype=np.float64).reshape(len(active), -1)
                    acts = clip_actions(raw, low, high, dtype=np.float64)
                else:
                    feats = th.as_tensor(encode_observation(batch), device=policy.device)
                    with th.no_grad():
                        if actor is not None:  # the mean, without building the distribution
                            act_t = blockwise(actor, feats)
                        elif deterministic:
                            act_t = blockwise(lambda f: policy.get_distribution(f).get_actions(deterministic=True), feats)
                        else:  # the per-step marginal Gaussian, sampled from a private generator
                            normal = policy.get_distribution(feats).distribution
                            noise = th.randn(normal.mean.shape, generator=gen, device=policy.device)
                            act_t = normal.mean + normal.stddev * noise
                    acts = clip_actions(act_t.cpu().numpy(), low, high)
                for row, k in enumerate(active):
                    i = slots[k]
                    assert i is not None
                    env = self.envs[k]
                    obs, _, term, trunc, info = env.step(acts[row])
                    obs_rows[k] = obs
                    if record_actions:
                        act_buf[k].append(acts[row].astype(np.float32))
                    t = info["steps"]
                    d = info["distance"]
                    if not success_mr[i] and d < delta:  # NaN (diverged) compares False
                        success_mr[i] = True
                        length_mr[i] = t
                        achieved_mr[i] = obs["achieved_goal"]
                        reason_mr[i] = "success"
                    if term or trunc:
                        reason = str(info["termination_reason"])
                        success_nmr[i] = reason == "success"
                        length_nmr[i] = t
                        achieved_nmr[i] = obs["achieved_goal"]
                        reason_nmr[i] = reason
                        final_d[i] = d
                        if not success_mr[i]:
                            length_mr[i] = t
                            achieved_mr[i] = obs["achieved_goal"]
                            reason_mr[i] = reason
                        if actions_out is not None:
                            actions_out[i] = np.asarray(act_buf[k], dtype=np.float32).reshape(-1, 4)
                        start(k)
        finally:
            policy.set_training_mode(was_training)

        return EvalResult(
            goals=goals.copy(),
            reward_type=self.reward_type,
            delta=float(delta),
            n_r=int(self.n_r),
            success_nmr=success_nmr,
            success_mr=success_mr,
            length_nmr=length_nmr,
            length_mr=length_mr,
            achieved_nmr=achieved_nmr,
            achieved_mr=achieved_mr,
            reason_nmr=reason_nmr,
            reason_mr=reason_mr,
            final_distance_nmr=final_d,
            actions_nmr=actions_out,
        )


class _RawActorShim:
    """Stands in for an SB3 policy's attributes when a plain callable actor is evaluated."""

    def __init__(self, action_space) -> None:
        self.action_space = action_space
        self.device = th.device("cpu")
        self.training = False

    def set_training_mode(self, mode: bool) -> None:
        self.training = mode


def evaluate_policy_on_goals(
    policy_or_model: BasePolicy | BaseAlgorithm | Controllers | Callable[..., Any],
    goals: np.ndarray,
    *,
    env_kwargs: Mapping[str, Any],
    deterministic: bool = True,
    n_envs: int = 8,
    record_actions: bool = False,
    seed: int = 0,
) -> EvalResult:
    """Fly each goal of ``goals`` (n, 3) once with the policy and report per-goal outcomes.

    ``policy_or_model`` is an SB3 policy or model (on the encoded observation), a callable on the
    raw batched observations, or :class:`Controllers` (a demonstrator, one per env).

    Every goal is pinned with ``reset(options={"goal": g})`` on one of ``n_envs`` envs
    ``VelocityVectorControlEnv(**env_kwargs)`` (with ``reward_type`` forced to NMR, see the module
    docstring for how MR and NMR results both come from that one rollout); the envs are stepped
    in lockstep with one batched policy forward per step, each env taking the next goal when its
    episode ends. Results are in the order of ``goals``. The policy sees
    :func:`gcpo.envs.encoding.encode_observation` features.

    ``deterministic=True`` flies the policy's mean action (JSBSim resets exactly and the policy
    forward runs in blocks of a fixed size, :func:`blockwise`, so the result is bit-reproducible
    for the same goals, whatever ``n_envs``); otherwise actions are drawn from the policy's
    per-step Gaussian with a private ``torch.Generator`` seeded by ``seed`` (for gSDE policies
    this samples the marginal Gaussian, without gSDE's temporally correlated noise). Actions are
    clipped into the action box (as SB3 does, :func:`gcpo.demos.rollout.clip_actions`), and
    ``record_actions`` keeps them.
    """
    evaluator = GoalEvaluator(env_kwargs=env_kwargs, n_envs=max(1, min(int(n_envs), len(np.atleast_2d(goals)))))
    return evaluator.evaluate(
        policy_or_model, goals, deterministic=deterministic, record_actions=record_actions, seed=seed
    )


def _mean_std(x: Sequence[float] | np.ndarray) -> tuple[float | None, float | None]:
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return None, None
    return float(np.mean(x)), float(np.std(x))


def summarize(result: EvalResult) -> dict[str, Any]:
    """Plain, JSON-able summary of an :class:`EvalResult`.

    Keys: ``n_goals``, ``reward_type``, ``success_rate`` (under the env's reward type),
    ``success_rate_nmr``, ``success_rate_mr``, ``length_mean`` / ``length_std`` (``I_l``: over
    the successful episodes under the env's reward type), ``length_nmr_mean`` /
    ``length_nmr_std`` and ``length_mr_mean`` / ``length_mr_std`` (over the respective
    successes), ``smoothness_mean`` / ``smoothness_std`` (``I_s`` of :func:`control_smoothness`
    over the successful episodes under the env's reward type; None without recorded actions),
    ``n_successes`` and ``termination_reasons`` (counts, under the env's reward type, and
    ``termination_reasons_nmr``). Statistics over an empty set are None.
    """
    n = len(result)
    succ = result.success
    out: dict[str, Any] = {
        "n_goals": int(n),
        "reward_type": result.reward_type,
        "success_rate": float(np.mean(succ)) if n else None,
        "success_rate_nmr": float(np.mean(result.success_nmr)) if n else None,
        "success_rate_mr": float(np.mean(result.success_mr)) if n else None,
        "n_successes": int(np.sum(succ)),
    }
    out["length_mean"], out["length_std"] = _mean_std(result.length[succ])
    out["length_nmr_mean"], out["length_nmr_std"] = _mean_std(result.length_nmr[result.success_nmr])
    out["length_mr_mean"], out["length_mr_std"] = _mean_std(result.length_mr[result.success_mr])
    acts = result.actions
    if acts is not None:
        sm = [control_smoothness(acts[i]) for i in np.flatnonzero(succ)]
        out["smoothness_mean"], out["smoothness_std"] = _mean_std(sm)
    else:
        out["smoothness_mean"], out["smoothness_std"] = None, None
    out["termination_reasons"] = {str(k): int(v) for k, v in sorted(Counter(result.termination_reason).items())}
    out["termination_reasons_nmr"] = {str(k): int(v) for k, v in sorted(Counter(result.reason_nmr).items())}
    return out
