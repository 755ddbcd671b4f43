"""Behavioural cloning of the demonstrations (GCPO Algorithm 1, step 1) with ``imitation``'s BC.

The policy is SB3's ``ActorCriticPolicy`` with the architecture of
:func:`gcpo.rl.policies.make_policy_kwargs`, so its ``state_dict`` loads into PPO's policy with
``strict=True`` (:meth:`KLRegularizedPPO.load_pretrained`). The value head is trained by nothing
here (BC has no value target): :mod:`gcpo.rl.warmup` fits it afterwards.
"""

from __future__ import annotations

import copy
import dataclasses
import shutil
import tempfile
import warnings
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch as th
from imitation.algorithms import bc as imitation_bc
from imitation.data import types
from imitation.util import logger as imit_logger
from stable_baselines3.common.policies import ActorCriticPolicy

from gcpo.demos.rollout import clip_actions
from gcpo.rl.policies import make_policy_kwargs


def make_bc_policy(
    *,
    observation_space: gym.spaces.Box,
    action_space: gym.spaces.Box,
    seed: int,
    lr: float = 1e-3,
    use_sde: bool = False,
    log_std_init: float = 0.0,
) -> ActorCriticPolicy:
    """A fresh ``ActorCriticPolicy`` of the project's architecture, initialised from ``seed``.

    The weights are drawn inside ``torch.random.fork_rng`` with ``torch.manual_seed(seed)``, so
    the global torch generator is left untouched. ``lr`` only sets the policy's own (unused by
    BC) optimiser.
    """
    with th.random.fork_rng(devices=[]):
        th.manual_seed(int(seed))
        policy = ActorCriticPolicy(
            observation_space,
            action_space,
            lambda _: float(lr),
            use_sde=use_sde,
            **make_policy_kwargs(log_std_init=log_std_init),
        )
    return policy


def _batched_nll(policy: ActorCriticPolicy, obs: np.ndarray, acts: np.ndarray, *, batch_size: int = 8192) -> float:
    """Mean negative log-likelihood of ``acts`` under ``policy`` (no grad)."""
    total = 0.0
    n = len(obs)
    with th.no_grad():
        for i in range(0, n, batch_size):
            o = th.tensor(obs[i : i + batch_size], device=policy.device, dtype=th.float32)
            a = th.tensor(acts[i : i + batch_size], device=policy.device, dtype=th.float32)
            _, log_prob, _ = policy.evaluate_actions(o, a)
            total += float(-log_prob.sum())
    return total / max(n, 1)


class _RecordingLoss:
    """Wrap imitation's loss calculator and keep the per-batch loss and NLL of one epoch."""

    def __init__(self, inner: imitation_bc.BehaviorCloningLossCalculator) -> None:
        self.inner = inner
        self.losses: list[float] = []
        self.neglogps: list[float] = []

    def __call__(self, policy, obs, acts) -> imitation_bc.BCTrainingMetrics:
        metrics = self.inner(policy, obs, acts)
        self.losses.append(metrics.loss.item())
        self.neglogps.append(metrics.neglogp.item())
        return metrics

    def pop_epoch(self) -> tuple[float, float]:
        loss = float(np.mean(self.losses)) if self.losses else float("nan")
        nll = float(np.mean(self.neglogps)) if self.neglogps else float("nan")
        self.losses.clear()
        self.neglogps.clear()
        return loss, nll


class ShuffledBatches:
    """Minibatches ``{"obs", "acts"}`` of tensors, in a new random order on every pass.

    The batches ``DataLoader(transitions, batch_size, shuffle=True, drop_last=True,
    generator=generator, collate_fn=imitation.data.types.transitions_collate_fn)`` yields, in the
    same order from the same generator (per pass: one int64 draw for its worker seed, one
    ``randperm``, and, once the pass is run to its end, the second ``randperm`` whose empty
    slice ``RandomSampler`` yields as its tail), but gathered from two tensors by index instead of
    collated one sample dict at a time. imitation's BC takes any iterable of such batches.
    """

    def __init__(self, transitions: types.TransitionsMinimal, *, batch_size: int, generator: th.Generator) -> None:
        if not 1 <= batch_size <= len(transitions):
            raise ValueError(f"batch_size must be in [1, {len(transitions)}], got {batch_size}")
        self.obs = th.from_numpy(np.array(transitions.obs))  # copies: a writable tensor of its own
        self.acts = th.from_numpy(np.array(transitions.acts))
        self.batch_size = int(batch_size)
        self.generator = generator

    def __len__(self) -> int:
        return len(self.obs) // self.batch_size

    def __iter__(self):
        # the draw DataLoader makes per pass (its base seed for workers), so the order matches it
        th.empty((), dtype=th.int64).random_(generator=self.generator)
        perm = th.randperm(len(self.obs), generator=self.generator)
        b = self.batch_size
        for i in range(len(self)):
            idx = perm[i * b : (i + 1) * b]
            yield {"obs": self.obs[idx], "acts": self.acts[idx]}
        # a pass run to its end: RandomSampler then draws the (empty) tail of a second permutation
        th.randperm(len(self.obs), generator=self.generator)


def train_bc(
    *,
    transitions: types.TransitionsMinimal,
    val_transitions: types.TransitionsMinimal | None,
    observation_space: gym.spaces.Box,
    action_space: gym.spaces.Box,
    rng: np.random.Generator,
    batch_size: int,
    epochs: int,
    ent_weight: float,
    l2_weight: float,
    lr: float,
    seed: int,
    use_sde: bool = False,
    on_epoch_end: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[ActorCriticPolicy, list[dict[str, Any]]]:
    """Behaviour-clone ``transitions`` with ``imitation.algorithms.bc.BC``; keep the best epoch.

    Args:
        transitions: training pairs; ``obs`` are the 19 encoded features
            (:func:`gcpo.envs.encoding.encode_observation`, the caller encodes), ``acts`` the
            demonstrator's commands. Actions are clipped into ``action_space`` first
            (:func:`gcpo.demos.rollout.clip_actions`: the Gaussian policy is unbounded; the env
            clips what it receives anyway).
        val_transitions: held-out pairs for model selection (or None: keep the last epoch).
        observation_space, action_space: the policy's spaces (``PolicyObservation``'s Box and the
            env's action Box).
        rng: passed to ``BC`` (it only uses it for rollout statistics, which are off here).
        batch_size: minibatch size (capped at ``len(transitions)``); incomplete batches dropped.
        epochs: passes over the data.
        ent_weight, l2_weight: imitation's entropy bonus and L2 weights (paper: 1e-2, 0).
        lr: Adam learning rate.
        seed: seeds the weight initialisation and the shuffling (a private ``torch.Generator``;
            no global randomness is touched).
        use_sde: build a gSDE policy (must match PPO's ``use_sde`` for a strict load).
        on_epoch_end: called with each epoch's history row.

    Returns:
        ``(policy, history)``: the policy with the weights of the epoch of lowest validation loss,
        and one dict per epoch: ``epoch`` (1-based), ``train_loss`` (imitation's loss: NLL - ent
        bonus + L2, mean over the epoch's batches), ``train_neglogp``, ``val_loss`` (mean negative
        log-likelihood of the clipped validation actions, None without validation data), ``std``
        (mean action std, diagonal Gaussian only) and ``best`` (whether this epoch is kept so far).
    """
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    if len(transitions) == 0:
        raise ValueError("no training transitions")
    if transitions.obs.shape[1:] != observation_space.shape:
        raise ValueError(
            f"observations have shape {transitions.obs.shape[1:]}, the observation space {observation_space.shape}; "
            "encode them with gcpo.envs.encoding.encode_observation"
        )
    def clipped(t: types.TransitionsMinimal) -> types.TransitionsMinimal:
        return dataclasses.replace(t, acts=clip_actions(t.acts, action_space.low, action_space.high))

    train = clipped(transitions)
    val = clipped(val_transitions) if val_transitions is not None and len(val_transitions) else None
    batch = int(min(batch_size, len(train)))

    policy = make_bc_policy(
        observation_space=observation_space, action_space=action_space, seed=seed, lr=lr, use_sde=use_sde
    )
    generator = th.Generator().manual_seed(int(seed))
    loader = ShuffledBatches(train, batch_size=batch, generator=generator)
    log_dir = tempfile.mkdtemp(prefix="gcpo-bc-")
    try:
        trainer = imitation_bc.BC(
            observation_space=observation_space,
            action_space=action_space,
            rng=rng,
            policy=policy,
            demonstrations=loader,
            batch_size=batch,
            optimizer_kwargs={"lr": float(lr)},
            ent_weight=float(ent_weight),
            l2_weight=float(l2_weight),
            device=policy.device,
            custom_logger=imit_logger.configure(folder=log_dir, format_strs=[]),
        )
        recorder = _RecordingLoss(trainer.loss_calculator)
        trainer.loss_calculator = recorder  # type: ignore[assignment]

        history: list[dict[str, Any]] = []
        best: dict[str, Any] = {"loss": float("inf"), "state": None}

        def _end_of_epoch() -> None:
            loss, nll = recorder.pop_epoch()
            p = trainer.policy
            p.set_training_mode(False)
            val_loss = _batched_nll(p, val.obs, val.acts) if val is not None else None
            p.set_training_mode(True)
            score = val_loss if val_loss is not None else -len(history)  # no validation: last wins
            is_best = score < best["loss"]
            if is_best:
                best["loss"] = score
                best["state"] = copy.deepcopy(p.state_dict())
            row: dict[str, Any] = {
                "epoch": len(history) + 1,
                "train_loss": loss,
                "train_neglogp": nll,
                "val_loss": val_loss,
                "std": float(th.exp(p.log_std).mean()) if not use_sde else None,
                "best": bool(is_best),
            }
            history.append(row)
            if on_epoch_end is not None:
                on_epoch_end(row)

        with warnings.catch_warnings():
            # imitation logs float(loss) of a grad-carrying tensor on its first batch
            warnings.filterwarnings("ignore", message="Converting a tensor with requires_grad", category=UserWarning)
            trainer.train(n_epochs=int(epochs), on_epoch_end=_end_of_epoch, progress_bar=False, log_interval=10**9)
    finally:
        shutil.rmtree(log_dir, ignore_errors=True)  # imitation's logger folder: it writes no file (format_strs=[])
    policy = trainer.policy
    if best["state"] is not None:
        policy.load_state_dict(best["state"], strict=True)
    policy.set_training_mode(False)
    return policy, history
