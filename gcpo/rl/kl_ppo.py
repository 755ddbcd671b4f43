"""PPO with a KL penalty towards a frozen pre-trained (behaviour-cloned) policy (GCPO step 4).

Where the KL enters
-------------------
The paper writes the regulariser into the objective as ``-lambda * log(pi_theta / pi_theta0)``
(i.e. into the return); its authors' code instead adds ``lambda * KL(pi_theta0 || pi_theta)`` to
the PPO *loss* of every minibatch. This class does the latter: per minibatch

    loss = L_clip + ent_coef * L_ent + vf_coef * L_vf + kl_coef * mean_batch( sum_dims KL(pi_ref || pi_theta) )

with the analytic KL of two diagonal Gaussians (``torch.distributions.kl_divergence`` of the two
policies' ``Normal`` distributions at the minibatch's observations; also valid for gSDE, whose
action distribution is a state-dependent diagonal Gaussian). Rewards are left untouched.

With ``kl_coef == 0`` the KL is only computed for logging (under ``no_grad``) and the update is
*bit-identical* to SB3's ``PPO.train`` for the same seed (tested). With gSDE, SB3's ``train``
also redraws exploration matrices for every minibatch that neither the loss nor the next rollout
uses; they are not drawn here, so the first update is still bit-identical (tested) and later
rollouts draw other (equally distributed) noise.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple, Type, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F

#: log of the action std for online learning when none is given (std ~0.2; ``PPOParams.log_std``'s
#: default too)
DEFAULT_LOG_STD = -1.6


def gaussian_kl(reference: "Distribution | th.distributions.Normal", current: Distribution) -> th.Tensor:
    """``KL(reference || current)`` per sample, summed over action dims (analytic, diagonal
    Gaussians); ``reference`` is an SB3 distribution or the torch ``Normal`` inside one."""
    ref = reference if isinstance(reference, th.distributions.Distribution) else reference.distribution
    kl = th.distributions.kl_divergence(ref, current.distribution)
    return kl.sum(dim=-1) if kl.dim() > 1 else kl


class _ReferenceCache:
    """The frozen reference policy's action distribution at every state of a rollout, computed
    once per update instead of once per minibatch and epoch.

    The reference does not change during an update and the minibatches are rows of the rollout
    buffer, so its Gaussian (mean and std per row) is computed on the buffer's rows in blocks of
    ``batch_size`` (the rows a minibatch has) and each minibatch takes its rows by index: the same
    numbers as a forward pass on the minibatch itself wherever the CPU's matrix kernels give a
    row the same result whichever rows share its block (the case for blocks of full minibatches:
    ``tests/rl/test_kl_ppo.py`` checks the update bit for bit against the per-minibatch forward).
    Where the buffer does not split into full minibatches, or the reference's distribution is not
    a torch ``Normal``, every minibatch runs the reference's forward pass as before.
    """

    def __init__(self, reference: ActorCriticPolicy, buffer: RolloutBuffer, batch_size: int) -> None:
        self.reference = reference
        self.buffer = buffer
        self.batch_size = int(batch_size)
        size = buffer.buffer_size * buffer.n_envs
        self.enabled = type(buffer) is RolloutBuffer and size % self.batch_size == 0
        self.rows: np.ndarray | None = None  # the buffer rows of the current minibatch
        self.loc: th.Tensor | None = None
        self.scale: th.Tensor | None = None

    def minibatches(self):
        """``buffer.get(batch_size)``, noting each minibatch's buffer rows."""
        if not self.enabled:
            yield from self.buffer.get(self.batch_size)
            return
        buffer = self.buffer
        take = buffer._get_samples

        def samples(batch_inds: np.ndarray, env=None):
            self.rows = batch_inds
            return take(batch_inds, env)

        buffer._get_samples = samples  # type: ignore[method-assign]  # the instance only, for this update
        try:
            yield from buffer.get(self.batch_size)
        finally:
            del buffer._get_samples
            self.rows = None

    def distribution(self, observations: th.Tensor) -> "Distribution | th.distributions.Normal":
        """The reference's distribution at a minibatch's ``observations`` (no grad)."""
        if self.enabled and self.loc is None:
            self._fill()
        if not self.enabled or self.rows is None:
            with th.no_grad():
                return self.reference.get_distribution(observations)
        rows = th.as_tensor(self.rows)
        assert self.loc is not None and self.scale is not None
        return th.distributions.Normal(self.loc[rows], self.scale[rows])

    def _fill(self) -> None:
        obs = self.buffer.to_torch(self.buffer.observations)  # flattened by the first get()
        locs, scales = [], []
        with th.no_grad():
            for start in range(0, len(obs), self.batch_size):
                normal = self.reference.get_distribution(obs[start : start + self.batch_size]).distribution
                if not isinstance(normal, th.distributions.Normal):
                    self.enabled = False
                    return
                locs.append(normal.loc)
                scales.append(normal.scale)
        self.loc, self.scale = th.cat(locs), th.cat(scales)


def frozen_copy(policy: BasePolicy, *, device: th.device | str | None = None) -> BasePolicy:
    """A copy of ``policy`` in eval mode with every parameter's ``requires_grad`` off.

    Rebuilt from the policy's constructor parameters and loaded with its ``state_dict``
    (``copy.deepcopy`` fails on gSDE policies, whose noise tensors are not graph leaves). The
    construction runs inside ``torch.random.fork_rng``, so it consumes no global random numbers.
    """
    with th.random.fork_rng(devices=[]):
        ref = type(policy)(**policy._get_constructor_parameters())
    ref.load_state_dict(policy.state_dict(), strict=True)
    ref = ref.to(device if device is not None else policy.device)
    ref.set_training_mode(False)
    for p in ref.parameters():
        p.requires_grad_(False)
    return ref


def evaluate_actions_with_distribution(
    policy: ActorCriticPolicy, obs: th.Tensor, actions: th.Tensor
) -> Tuple[th.Tensor, th.Tensor, Optional[th.Tensor], Distribution]:
    """SB3 2.2's ``ActorCriticPolicy.evaluate_actions``, op for op, also returning the distribution.

    The same operations in the same order as SB3's method, so values, log-probs and entropies are
    bit-identical to it (what the ``kl_coef = 0`` equivalence test checks).
    """
    features = policy.extract_features(obs)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        pi_features, vf_features = features
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
    distribution = policy._get_action_dist_from_latent(latent_pi)
    log_prob = distribution.log_prob(actions)
    values = policy.value_net(latent_vf)
    entropy = distribution.entropy()
    return values, log_prob, entropy, distribution


def silent_logger():
    """The logger SB3 builds for ``verbose=0`` without tensorboard (records kept, nothing written),
    without the empty ``SB3-<date>`` folder SB3's own ``configure`` makes in the temp directory at
    every ``learn``."""
    return Logger(folder=None, output_formats=[])


class KLRegularizedPPO(PPO):
    """SB3 PPO plus ``kl_coef * KL(pi_ref || pi_theta)`` in every minibatch's loss.

    The reference ``pi_ref`` is a frozen deep copy of a policy, set with
    :meth:`set_reference_policy` (typically the behaviour-cloned policy, after
    :meth:`load_pretrained`). Until one is set, the reference is a frozen copy of the policy as
    it was built (so a fresh model starts at KL 0). It is saved and loaded with the model.

    Extra arguments (all others are SB3 ``PPO``'s, same defaults):
        kl_coef: the KL weight ``lambda`` (paper: 1e-3), >= 0.

    Extra logs: ``train/kl_ref`` (mean KL over all minibatches of the update, in nats per
    sample), ``train/kl_coef`` and ``train/kl_loss`` (``kl_coef * kl_ref``).

    ``update_threads`` (attribute, default 1; not saved with the model) is how many torch threads
    the update (:meth:`train`) runs on; the rollouts keep the process's own count. A speed knob
    only: the update's bytes do not depend on it (see :meth:`update_threads_exact`).
    """

    reference_policy: ActorCriticPolicy
    update_threads: int = 1

    def __init__(
        self,
        policy: Union[str, Type[ActorCriticPolicy]],
        env: Union[GymEnv, str],
        *,
        kl_coef: float = 1e-3,
        learning_rate: Union[float, Schedule] = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: Union[float, Schedule] = 0.2,
        clip_range_vf: Union[None, float, Schedule] = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: Optional[Type[RolloutBuffer]] = None,
        rollout_buffer_kwargs: Optional[Dict[str, Any]] = None,
        target_kl: Optional[float] = None,
        stats_window_size: int = 100,
        tensorboard_log: Optional[str] = None,
        policy_kwargs: Optional[Dict[str, Any]] = None,
        verbose: int = 0,
        seed: Optional[int] = None,
        device: Union[th.device, str] = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if not (np.isfinite(kl_coef) and kl_coef >= 0):
            raise ValueError(f"kl_coef must be a finite number >= 0, got {kl_coef!r}")
        self.kl_coef = float(kl_coef)
        super().__init__(
            policy=policy,
            env=env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=normalize_advantage,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            target_kl=target_kl,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )
        if verbose == 0 and tensorboard_log is None:
            self.set_logger(silent_logger())

    # ------------------------------------------------------------------ setup / persistence
    def _setup_model(self) -> None:
        super()._setup_model()
        # a placeholder reference (KL 0 at the start); also what `load` restores the saved one into
        self.reference_policy = frozen_copy(self.policy, device=self.device)  # type: ignore[assignment]
        self.last_kl_ref = float("nan")
        self.last_rollout_forward: Any = None  # the forward of the last rollout (a BlockForward with env workers)

    def _excluded_save_params(self) -> List[str]:
        # where it ran, not what it computed
        return [*super()._excluded_save_params(), "update_threads", "last_rollout_forward"]

    def _get_torch_save_params(self) -> Tuple[List[str], List[str]]:
        state_dicts, torch_vars = super()._get_torch_save_params()
        return [*state_dicts, "reference_policy"], torch_vars

    def set_parameters(self, load_path_or_dict, exact_match: bool = True, device="auto") -> None:  # type: ignore[override]
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        # load_state_dict keeps requires_grad flags, but be explicit: the reference stays frozen
        for p in self.reference_policy.parameters():
            p.requires_grad_(False)
        self.reference_policy.set_training_mode(False)

    def set_reference_policy(self, policy: BasePolicy, *, log_std: float | None = None) -> None:
        """Freeze a deep copy of ``policy`` as ``pi_ref``.

        ``log_std`` (optional) overwrites the copy's ``log_std``: after setting the trained
        policy's log-std (e.g. to ``DEFAULT_LOG_STD``), set the reference's too, so the KL starts at 0.
        The policy must have the same observation and action spaces as this model's.
        """
        if policy.observation_space != self.observation_space or policy.action_space != self.action_space:
            raise ValueError(
                "reference policy spaces differ from the model's: "
                f"{policy.observation_space}/{policy.action_space} vs {self.observation_space}/{self.action_space}"
            )
        ref = frozen_copy(policy, device=self.device)
        if log_std is not None:
            from gcpo.rl.policies import set_log_std

            set_log_std(ref, log_std)  # type: ignore[arg-type]
        self.reference_policy = ref  # type: ignore[assignment]

    def load_pretrained(
        self,
        policy_or_state_dict: BasePolicy | Dict[str, th.Tensor],
        *,
        log_std: float | None = None,
        calibration_obs: th.Tensor | np.ndarray | None = None,
    ) -> None:
        """Load pre-trained (BC) weights into the policy with ``strict=True`` and freeze them as
        the reference; ``log_std`` (optional) is then set in both (see :meth:`set_reference_policy`).

        With gSDE (``use_sde=True``) the policy's ``log_std`` is the log-std of the exploration
        *weights*, shape ``(latent, act_dim)``, not the BC policy's ``(act_dim,)``: every other
        tensor is still loaded strictly, and ``log_std`` is then set by :meth:`calibrate_sde`
        (so that the mean action std over ``calibration_obs`` is ``exp(log_std)``, default
        ``DEFAULT_LOG_STD``).
        """
        state = (
            policy_or_state_dict.state_dict()
            if isinstance(policy_or_state_dict, th.nn.Module)
            else policy_or_state_dict
        )
        if self.use_sde:
            state = {k: v for k, v in state.items() if k != "log_std"}
            missing, unexpected = self.policy.load_state_dict(state, strict=False)
            if list(missing) != ["log_std"] or list(unexpected):
                raise RuntimeError(
                    f"pre-trained weights do not fit the gSDE policy: missing {list(missing)}, "
                    f"unexpected {list(unexpected)} (only log_std may differ)"
                )
            self.calibrate_sde(DEFAULT_LOG_STD if log_std is None else log_std, obs=calibration_obs)
        else:
            self.policy.load_state_dict(state, strict=True)
            if log_std is not None:
                from gcpo.rl.policies import set_log_std

                set_log_std(self.policy, log_std)
        self.set_reference_policy(self.policy)

    def calibrate_sde(self, log_std: float, *, obs: th.Tensor | np.ndarray | None = None, n_steps: int = 64) -> float:
        """Set a gSDE policy's exploration log-std so that its mean action std is ``exp(log_std)``.

        gSDE's action noise is ``latent(s) @ W`` with ``W ~ N(0, sigma^2)`` entry-wise, so the
        action std at ``s`` is ``sigma * ||latent(s)||``. ``sigma`` is set to
        ``exp(log_std) / mean ||latent(s)||`` over ``obs`` or, without ``obs``, over the states of
        ``n_steps`` deterministic steps of the policy in this model's env (which is then reset).
        Returns the log of ``sigma`` that was set. This keeps ``log_std`` meaning the same
        exploration scale with or without gSDE.
        """
        if not self.use_sde:
            raise ValueError("calibrate_sde needs a model built with use_sde=True")
        if not np.isfinite(log_std):
            raise ValueError(f"log_std must be finite, got {log_std!r}")
        if obs is None:
            assert self.env is not None
            batches = []
            o = self.env.reset()
            for _ in range(int(n_steps)):
                batches.append(np.asarray(o, dtype=np.float32))
                act, _ = self.policy.predict(o, deterministic=True)
                o, _, _, _ = self.env.step(act)
            self.env.reset()
            self._last_obs = None  # the next learn() starts from fresh episodes
            obs = np.concatenate(batches)
        obs_t = th.as_tensor(obs, device=self.device, dtype=th.float32)
        with th.no_grad():
            features = self.policy.extract_features(obs_t, self.policy.pi_features_extractor)
            latent = self.policy.mlp_extractor.forward_actor(features)
            scale = float(latent.norm(dim=-1).mean())
        value = float(log_std) - float(np.log(max(scale, 1e-8)))
        from gcpo.rl.policies import set_log_std

        set_log_std(self.policy, value)
        self.policy.reset_noise(self.n_envs)
        return value

    def reference_kl(self, obs: th.Tensor | np.ndarray) -> th.Tensor:
        """Per-sample ``KL(pi_ref || pi_theta)`` at encoded observations ``obs`` (no grad)."""
        obs_t = th.as_tensor(obs, device=self.device, dtype=th.float32)
        with th.no_grad():
            return gaussian_kl(self.reference_policy.get_distribution(obs_t), self.policy.get_distribution(obs_t))

    # ------------------------------------------------------------------ the rollouts
    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:  # type: ignore[override]
        """SB3's ``collect_rollouts``, with the policy's forward pass done by
        :func:`gcpo.rl.policies.rollout_forward` where that is exact (the same actions, values,
        log-probabilities and random numbers, in less time), and in the env workers' blocks for a
        :class:`gcpo.rl.workers.WorkerVecEnv` where that is exact too
        (:class:`gcpo.rl.workers.BlockForward`); SB3's own otherwise."""
        from gcpo.rl.policies import base_vec_env, rollout_forward
        from gcpo.rl.workers import WorkerVecEnv

        fast = rollout_forward(self.policy)
        if fast is None:
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        base = base_vec_env(env)
        if isinstance(base, WorkerVecEnv):
            fast = base.rollout_forward(self.policy, fast)
        self.last_rollout_forward = fast
        self.policy.forward = fast  # type: ignore[method-assign]  # an instance attribute: module calls use it
        try:
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        finally:
            del self.policy.forward

    # ------------------------------------------------------------------ the update
    def update_threads_exact(self) -> bool:
        """Whether the update's bytes are the same on any number of torch threads.

        Threads split the update's matrix products (MKL's sgemm splits the output, never the
        inner sum, for these shapes: tested) and its element-wise operations, which are exact
        under any split, and the reductions of torch's CPU kernels over the rows of a minibatch to
        fewer outputs, which are split over the outputs. What a thread count can change is a
        reduction of one tensor to a single number, which torch splits over threads once the
        tensor has ``GRAIN_SIZE`` (32768) elements or more: here a minibatch's losses (``batch_size``
        rows, ``batch_size x act_dim`` for the summed log-probabilities) and each parameter's norm in
        the gradient clipping. So: exact while those stay below the grain.
        """
        grain = 32768  # at::internal::GRAIN_SIZE
        act = int(np.prod(self.action_space.shape)) if self.action_space.shape else 1
        largest = max(p.numel() for p in self.policy.parameters())
        return self.batch_size * max(act, 1) < grain and largest < grain

    def train(self) -> None:
        """The PPO update (:meth:`_train`) on ``update_threads`` torch threads, where that is
        exact (:meth:`update_threads_exact`); on this process's thread count otherwise."""
        threads = int(self.update_threads)
        before = th.get_num_threads()
        if threads <= 1 or threads == before or not self.update_threads_exact():
            return self._train()
        th.set_num_threads(threads)
        try:
            return self._train()
        finally:
            th.set_num_threads(before)

    def _train(self) -> None:
        """SB3 ``PPO.train`` (2.2.1) with the KL term added to every minibatch's loss."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]

        entropy_losses = []
        pg_losses, value_losses = [], []
        clip_fractions = []
        kl_refs: list[float] = []

        continue_training = True
        reference = _ReferenceCache(self.reference_policy, self.rollout_buffer, self.batch_size)
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            for rollout_data in reference.minibatches():
                actions = rollout_data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = rollout_data.actions.long().flatten()

                # (SB3 redraws the gSDE noise matrices here, batch_size x latent x actions normals
                # per minibatch: the loss does not use them, since log-probabilities and entropy
                # depend on log_std only, and the next rollout draws its own, so they are not drawn
                # here)

                values, log_prob, entropy, distribution = evaluate_actions_with_distribution(
                    self.policy, rollout_data.observations, actions
                )
                values = values.flatten()
                advantages = rollout_data.advantages
                if self.normalize_advantage and len(advantages) > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)

                ratio = th.exp(log_prob - rollout_data.old_log_prob)

                policy_loss_1 = advantages * ratio
                policy_loss_2 = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(policy_loss_1, policy_loss_2).mean()

                pg_losses.append(policy_loss.item())
                clip_fraction = th.mean((th.abs(ratio - 1) > clip_range).float()).item()
                clip_fractions.append(clip_fraction)

                if self.clip_range_vf is None:
                    values_pred = values
                else:
                    values_pred = rollout_data.old_values + th.clamp(
                        values - rollout_data.old_values, -clip_range_vf, clip_range_vf
                    )
                value_loss = F.mse_loss(rollout_data.returns, values_pred)
                value_losses.append(value_loss.item())

                if entropy is None:
                    entropy_loss = -th.mean(-log_prob)
                else:
                    entropy_loss = -th.mean(entropy)

                entropy_losses.append(entropy_loss.item())

                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss

                # --- the KL towards the frozen reference policy
                ref_distribution = reference.distribution(rollout_data.observations)
                if self.kl_coef > 0:
                    kl_ref = gaussian_kl(ref_distribution, distribution).mean()
                    loss = loss + self.kl_coef * kl_ref
                    kl_refs.append(kl_ref.item())
                else:  # logging only: leaves the update bit-identical to PPO
                    with th.no_grad():
                        kl_refs.append(gaussian_kl(ref_distribution, distribution).mean().item())

                with th.no_grad():
                    log_ratio = log_prob - rollout_data.old_log_prob
                    approx_kl_div = th.mean((th.exp(log_ratio) - 1) - log_ratio).cpu().numpy()
                    approx_kl_divs.append(approx_kl_div)

                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())

        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs))
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_var)
        kl_mean = float(np.mean(kl_refs)) if kl_refs else float("nan")
        self.last_kl_ref = kl_mean
        self.logger.record("train/kl_ref", kl_mean)
        self.logger.record("train/kl_coef", self.kl_coef)
        self.logger.record("train/kl_loss", self.kl_coef * kl_mean)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if self.clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)
