"""Value-function warm-up (GCPO Algorithm 1, step 2).

BC trains the actor only; PPO started with an untrained critic would follow noise advantages and
drift away from the pre-trained policy. So first freeze the policy and fit only the value path
(``mlp_extractor.value_net`` and ``value_net``, plus a separate critic feature extractor if the
policy has one) on online rollouts of the frozen policy, round by round, until the explained
variance of the value estimates stops improving.
"""

from __future__ import annotations

import copy
from collections import deque
from typing import Any, Callable

import numpy as np
import torch as th
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.logger import configure as sb3_configure_logger
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F


def value_modules(policy: ActorCriticPolicy) -> list[th.nn.Module]:
    """The modules on the critic's path only: ``mlp_extractor.value_net``, ``value_net`` and, if
    the policy does not share its features extractor, ``vf_features_extractor``."""
    modules: list[th.nn.Module] = [policy.mlp_extractor.value_net, policy.value_net]
    if not policy.share_features_extractor:
        modules.append(policy.vf_features_extractor)
    return modules


def value_parameters(policy: ActorCriticPolicy) -> list[th.nn.Parameter]:
    """The parameters of :func:`value_modules` (the only ones the warm-up trains)."""
    seen: set[int] = set()
    params = []
    for m in value_modules(policy):
        for p in m.parameters():
            if id(p) not in seen:
                seen.add(id(p))
                params.append(p)
    return params


def _rollout_value_metrics(model: OnPolicyAlgorithm) -> tuple[float, float]:
    """Explained variance and MSE of the rollout buffer's value estimates against its returns."""
    values = model.rollout_buffer.values.flatten()
    returns = model.rollout_buffer.returns.flatten()
    return float(explained_variance(values, returns)), float(np.mean((values - returns) ** 2))


def warmup_value(
    model: OnPolicyAlgorithm,
    *,
    max_steps: int,
    lr: float,
    patience: int,
    min_delta: float,
    callback: MaybeCallback = None,
    n_epochs: int | None = None,
    batch_size: int | None = None,
    restore_best: bool = True,
    on_round_end: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Fit the critic of ``model`` (a :class:`KLRegularizedPPO` or any SB3 on-policy model) with
    the policy frozen.

    Each round collects ``model.n_steps * n_envs`` transitions with the frozen (stochastic) policy
    into ``model.rollout_buffer`` (SB3's ``collect_rollouts``: GAE returns, timeout bootstrapping),
    measures the explained variance (EV) and MSE of the *current* critic on that fresh data, then
    trains the critic for ``n_epochs`` passes of minibatches of ``batch_size`` (default: the
    model's) on ``MSE(returns, V)`` with its own Adam (``lr``) and the model's ``max_grad_norm``.
    It stops when the EV has not improved by more than ``min_delta`` on the best so far for
    ``patience`` consecutive rounds, or when another round would exceed ``max_steps`` env steps.
    Every measurement is of a critic on data it was not trained on. The first (round 0, the
    untrained critic) is the "before" value only: it never counts as the best, since an
    untrained critic's EV against GAE returns (built from its own estimates) can look
    deceptively good. With ``max_steps < 2 * n_steps * n_envs`` nothing is trained.

    Only the value path is trained (:func:`value_parameters`); every other parameter has its
    ``requires_grad`` switched off meanwhile and is bit-identical afterwards. The flags are
    restored and ``model.policy.optimizer`` (never stepped, its state untouched) stays as it was.
    With ``restore_best`` the critic of the trained round of best EV is loaded at the end.

    Steps count into ``model.num_timesteps`` (they are real env samples); a following
    ``model.learn(..., reset_num_timesteps=True)`` restarts the count and resets the envs.

    Args:
        callback: an SB3 callback (or list / function) called on every env step as in ``learn``.
        on_round_end: called with each round's history row.

    Returns:
        ``ev_before``, ``value_loss_before`` (first measurement), ``ev_after``,
        ``value_loss_after`` (of the critic kept), ``steps``, ``rounds``, ``best_round``,
        ``stopped`` (``"patience"`` or ``"budget"``) and ``history``: one dict per measurement
        with ``round`` (0 = before any training), ``steps`` (cumulative), ``explained_variance``,
        ``value_loss`` and ``train_value_loss`` (mean minibatch loss of the training that
        followed it; None for the last).
    """
    if max_steps < 1 or patience < 1:
        raise ValueError(f"max_steps and patience must be >= 1, got {max_steps} and {patience}")
    if not (np.isfinite(lr) and lr > 0):
        raise ValueError(f"lr must be > 0, got {lr!r}")
    policy = model.policy
    if not isinstance(policy, ActorCriticPolicy):
        raise TypeError(f"expected an ActorCriticPolicy, got {type(policy).__name__}")
    env = model.env
    assert env is not None, "the model needs an env"
    n_epochs = int(n_epochs if n_epochs is not None else model.n_epochs)
    batch_size = int(batch_size if batch_size is not None else model.batch_size)
    rollout_size = model.n_steps * env.num_envs

    # the bits of `_setup_learn` that collect_rollouts needs (without resetting counters/loggers)
    if model._last_obs is None:
        model._last_obs = env.reset()  # type: ignore[assignment]
        model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
    if model.ep_info_buffer is None:
        model.ep_info_buffer = deque(maxlen=model._stats_window_size)
        model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    if not hasattr(model, "_logger"):
        model._logger = sb3_configure_logger(None, [])  # silent; `learn` replaces it
    sb3_callback = model._init_callback(callback)

    vparams = value_parameters(policy)
    vids = {id(p) for p in vparams}
    saved_flags = [(p, p.requires_grad) for p in policy.parameters()]
    for p in policy.parameters():
        p.requires_grad_(id(p) in vids)
    optimizer = th.optim.Adam(vparams, lr=float(lr))
    modules = value_modules(policy)

    def snapshot() -> list[dict[str, th.Tensor]]:
        return [copy.deepcopy(m.state_dict()) for m in modules]

    history: list[dict[str, Any]] = []
    steps = 0
    stopped = "budget"
    try:
        sb3_callback.on_training_start(locals(), globals())
        if not model.collect_rollouts(env, sb3_callback, model.rollout_buffer, n_rollout_steps=model.n_steps):
            raise RuntimeError("a callback stopped the value warm-up")
        steps += rollout_size
        ev, vl = _rollout_value_metrics(model)
        history.append({"round": 0, "steps": steps, "explained_variance": ev, "value_loss": vl, "train_value_loss": None})
        if on_round_end is not None:
            on_round_end(history[-1])
        # the untrained critic (round 0) is only the "before" measurement, never the one kept:
        # its EV against GAE returns (which contain its own estimates) can look deceptively good
        best_ev, best_round, best_state, bad = -np.inf, 0, snapshot(), 0
        while steps + rollout_size <= max_steps:
            policy.set_training_mode(True)
            losses = []
            for _ in range(n_epochs):
                for batch in model.rollout_buffer.get(batch_size):
                    values = policy.predict_values(batch.observations).flatten()
                    loss = F.mse_loss(batch.returns, values)
                    optimizer.zero_grad()
                    loss.backward()
                    th.nn.utils.clip_grad_norm_(vparams, model.max_grad_norm)
                    optimizer.step()
                    losses.append(loss.item())
            history[-1]["train_value_loss"] = float(np.mean(losses))
            if not model.collect_rollouts(env, sb3_callback, model.rollout_buffer, n_rollout_steps=model.n_steps):
                raise RuntimeError("a callback stopped the value warm-up")
            steps += rollout_size
            ev, vl = _rollout_value_metrics(model)
            history.append(
                {"round": len(history), "steps": steps, "explained_variance": ev, "value_loss": vl, "train_value_loss": None}
            )
            if on_round_end is not None:
                on_round_end(history[-1])
            if ev > best_ev + min_delta:
                bad = 0
            else:
                bad += 1
            if ev > best_ev:
                best_ev, best_round, best_state = ev, history[-1]["round"], snapshot()
            if bad >= patience:
                stopped = "patience"
                break
        sb3_callback.on_training_end()
    finally:
        for p, flag in saved_flags:
            p.requires_grad_(flag)
        policy.set_training_mode(False)

    kept = history[-1]
    if restore_best and best_round > 0 and best_round != history[-1]["round"]:
        for m, state in zip(modules, best_state):
            m.load_state_dict(state)
        kept = history[best_round]
    return {
        "ev_before": history[0]["explained_variance"],
        "value_loss_before": history[0]["value_loss"],
        "ev_after": kept["explained_variance"],
        "value_loss_after": kept["value_loss"],
        "steps": steps,
        "rounds": len(history) - 1,
        "best_round": int(best_round),
        "stopped": stopped,
        "history": history,
    }
