"""The policy architecture, vectorised training envs and reward scaling shared by BC and PPO;
loading saved policies and models, and a saved policy as a rollout controller.

BC (:mod:`gcpo.rl.bc`) and PPO (:mod:`gcpo.rl.kl_ppo`) build the *same* SB3
``ActorCriticPolicy`` from :func:`make_policy_kwargs`, so a behaviour-cloned policy's
``state_dict`` loads into PPO's policy with ``strict=True``. :func:`load_policy` reads every
saved form of a policy (a missing or corrupt file is one :class:`~gcpo.files.InputError`), and
:class:`PolicyController` flies one in :mod:`gcpo.demos.rollout` (the ``("policy", path)``
controller spec).
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch as th
from torch.nn import functional as F
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from gcpo.envs.encoding import PolicyObservation, encode_observation
from gcpo.envs.vvc_env import VelocityVectorControlEnv
from gcpo.tasks import make_goal_env
from gcpo.tasks.base import TaskEnv
from gcpo.files import InputError, MissingInputError, one_line

GoalSource = Callable[[np.random.Generator], "np.ndarray | None"]

POLICY_NET_ARCH: dict[str, list[int]] = {"pi": [128, 128], "vf": [128, 128]}
"""separate actor and critic MLPs, 128 x 128 each (paper: 128x128 Tanh MLP)"""


def make_policy_kwargs(*, log_std_init: float = 0.0) -> dict[str, Any]:
    """``policy_kwargs`` for SB3's ``ActorCriticPolicy``: separate 128x128 Tanh actor and critic.

    Pass the result as ``PPO(..., policy_kwargs=make_policy_kwargs())`` or
    ``ActorCriticPolicy(obs_space, act_space, lr_schedule, **make_policy_kwargs())``.
    (``use_sde`` is not part of it: PPO passes its own ``use_sde`` to the policy.)
    """
    return {
        "net_arch": {k: list(v) for k, v in POLICY_NET_ARCH.items()},
        "activation_fn": th.nn.Tanh,
        "log_std_init": float(log_std_init),
    }


def set_log_std(policy: ActorCriticPolicy, value: float) -> None:
    """Set every entry of the policy's ``log_std`` parameter to ``value`` (in place, no grad).

    For a diagonal Gaussian this sets the action std to ``exp(value)`` on every action dim
    (``-1.6`` gives std 0.2, wider than what BC leaves). With gSDE (``use_sde=True``)
    ``log_std`` holds the log-std of the exploration *weights* (shape ``(latent, act_dim)``), so
    the resulting action std also depends on the latent features.
    """
    if not hasattr(policy, "log_std") or not isinstance(policy.log_std, th.Tensor):
        raise TypeError(f"{type(policy).__name__} has no log_std parameter")
    if not np.isfinite(value):
        raise ValueError(f"log_std value must be finite, got {value!r}")
    with th.no_grad():
        policy.log_std.fill_(float(value))


def deterministic_actor(policy: Any) -> Callable[[th.Tensor], th.Tensor] | None:
    """The deterministic action of ``policy`` as one pass through its actor, without building
    the action distribution, or None where that is not exact.

    For SB3's ``ActorCriticPolicy`` with a diagonal Gaussian or gSDE and no squashing, the mode of
    the distribution is its mean, ``action_net(latent_pi)``: the same tensor, bit for bit, as
    ``policy._predict(obs, deterministic=True)``. Call it under ``torch.no_grad()``.
    """
    from stable_baselines3.common.distributions import DiagGaussianDistribution, StateDependentNoiseDistribution

    if not isinstance(policy, ActorCriticPolicy) or policy.squash_output:
        return None
    dist = policy.action_dist
    if type(dist) is StateDependentNoiseDistribution:
        if dist.bijector is not None:
            return None
    elif type(dist) is not DiagGaussianDistribution:
        return None
    cls = type(policy)
    if cls._predict is not ActorCriticPolicy._predict or cls.get_distribution is not ActorCriticPolicy.get_distribution:
        return None  # a subclass that acts otherwise

    def actor(obs: th.Tensor) -> th.Tensor:
        features = policy.extract_features(obs, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))

    return actor


_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def _mlp_ops(net: th.nn.Module) -> list[tuple[th.Tensor, th.Tensor] | None] | None:
    """An ``nn.Sequential`` of ``Linear`` and ``Tanh`` layers as ``(weight, bias)`` / ``None``
    (tanh) steps, or None for any other network."""
    if type(net) is not th.nn.Sequential:
        return None
    ops: list[tuple[th.Tensor, th.Tensor] | None] = []
    for layer in net:
        if type(layer) is th.nn.Linear and layer.bias is not None:
            ops.append((layer.weight, layer.bias))
        elif type(layer) is th.nn.Tanh:
            ops.append(None)
        else:
            return None
    return ops


def _run_mlp(ops: list[tuple[th.Tensor, th.Tensor] | None], x: th.Tensor) -> th.Tensor:
    for op in ops:
        x = th.tanh(x) if op is None else F.linear(x, op[0], op[1])
    return x


def rollout_forward(policy: Any) -> Callable[..., tuple[th.Tensor, th.Tensor, th.Tensor]] | None:
    """``policy.forward`` (actions, values, log-probabilities) as the same tensor operations without
    SB3's module and distribution objects, or None where that is not exact.

    For SB3 2.2's ``ActorCriticPolicy`` on a ``Box`` observation with flatten features, MLPs of
    ``Linear`` and ``Tanh`` layers, and a diagonal Gaussian or gSDE action distribution
    (full std, no squashing, no ``expln``, no learned features): the operations of
    ``ActorCriticPolicy.forward`` in the same order on the same tensors, so the results and the
    random numbers drawn are bit for bit the same (tested), at about 60 % of the time for the
    16 rows of a rollout step. It reads the parameters and gSDE's exploration matrices at each
    call, so it stays valid as they change. Call it under ``torch.no_grad()`` (it builds no
    distribution object, so ``policy.action_dist`` is left as the last SB3 call left it).
    """
    from gymnasium import spaces
    from stable_baselines3.common.distributions import DiagGaussianDistribution, StateDependentNoiseDistribution
    from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor

    if not isinstance(policy, ActorCriticPolicy) or policy.squash_output:
        return None
    cls = type(policy)
    for name in ("forward", "extract_features", "_get_action_dist_from_latent"):
        if getattr(cls, name) is not getattr(ActorCriticPolicy, name):
            return None  # a subclass that computes otherwise
    if type(policy.observation_space) is not spaces.Box or type(policy.action_space) is not spaces.Box:
        return None
    extractors = [policy.features_extractor] if policy.share_features_extractor else [
        policy.pi_features_extractor, policy.vf_features_extractor]  # fmt: skip
    if any(type(e) is not FlattenExtractor or e.flatten.start_dim != 1 or e.flatten.end_dim != -1 for e in extractors):
        return None
    mlp = policy.mlp_extractor
    if type(mlp) is not MlpExtractor:
        return None
    pi_ops, vf_ops = _mlp_ops(mlp.policy_net), _mlp_ops(mlp.value_net)
    if pi_ops is None or vf_ops is None or type(policy.action_net) is not th.nn.Linear:
        return None
    if type(policy.value_net) is not th.nn.Linear:
        return None
    dist = policy.action_dist
    sde = type(dist) is StateDependentNoiseDistribution
    if sde:
        if not dist.full_std or dist.use_expln or dist.learn_features or dist.bijector is not None:
            return None
    elif type(dist) is not DiagGaussianDistribution:
        return None
    action_net, value_net = policy.action_net, policy.value_net
    act_shape = policy.action_space.shape

    def forward(obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        x = obs.float().flatten(1)  # preprocess_obs (Box) and FlattenExtractor
        latent_pi = _run_mlp(pi_ops, x)
        latent_vf = _run_mlp(vf_ops, x)
        values = F.linear(latent_vf, value_net.weight, value_net.bias)
        mean = F.linear(latent_pi, action_net.weight, action_net.bias)
        if sde:  # StateDependentNoiseDistribution.proba_distribution, get_actions and log_prob
            latent_sde = latent_pi.detach()
            scale = th.sqrt(th.mm(latent_sde**2, th.exp(policy.log_std) ** 2) + dist.epsilon)
            if deterministic:
                actions = mean
            else:
                matrices = dist.exploration_matrices
                if len(latent_sde) == 1 or len(latent_sde) != len(matrices):
                    noise = th.mm(latent_sde, dist.exploration_mat)
                else:
                    noise = th.bmm(latent_sde.unsqueeze(dim=1), matrices).squeeze(dim=1)
                actions = mean + noise
        else:  # DiagGaussianDistribution: Normal(mean, ones * exp(log_std)), rsample
            scale = th.ones_like(mean) * policy.log_std.exp()
            if deterministic:
                actions = mean
            else:
                actions = mean + th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_() * scale
        # torch's Normal.log_prob, summed over the action dims
        log_prob = -((actions - mean) ** 2) / (2 * scale**2) - scale.log() - _LOG_SQRT_2PI
        log_prob = log_prob.sum(dim=1)  # the rows are always 2-d here (flatten(1))
        return actions.reshape((-1, *act_shape)), values, log_prob

    return forward


class InfoCopyDummyVecEnv(DummyVecEnv):
    """SB3's ``DummyVecEnv`` with a shallow copy of the step infos instead of a ``deepcopy``.

    The env builds a fresh ``info`` dict at every step (and SB3 adds a fresh terminal
    observation), so a copy of each dict is as safe as a deep copy, and cheaper.
    """

    def step_wait(self) -> VecEnvStepReturn:  # SB3 2.2.1's step_wait but for the last line
        for i in range(self.num_envs):
            obs, self.buf_rews[i], terminated, truncated, self.buf_infos[i] = self.envs[i].step(self.actions[i])
            self.buf_dones[i] = terminated or truncated
            self.buf_infos[i]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                self.buf_infos[i]["terminal_observation"] = obs
                obs, self.reset_infos[i] = self.envs[i].reset()
            self._save_obs(i, obs)
        return (self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), [dict(i) for i in self.buf_infos])


class ScaleReward(VecEnvWrapper):
    """Multiply every reward by ``scale`` (a scale below 1 keeps the value targets of a reward of
    -1 per step small). Episode statistics of an inner ``Monitor`` stay unscaled.
    """

    def __init__(self, venv: VecEnv, *, scale: float) -> None:
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"reward scale must be a finite number > 0, got {scale!r}")
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self):
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


def _training_env(env_kwargs: dict[str, Any]) -> Monitor:
    return Monitor(PolicyObservation(make_goal_env(env_kwargs)))


def base_vec_env(venv: VecEnv) -> VecEnv:
    """The innermost VecEnv below any ``VecEnvWrapper`` (``ScaleReward``, ``VecNormalize``...)."""
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return venv


def vvc_envs(venv: VecEnv) -> list[VelocityVectorControlEnv]:
    """The goal-conditioned envs (:class:`VelocityVectorControlEnv`, or a task env of
    :mod:`gcpo.tasks`) inside an in-process (``DummyVecEnv``) vec env.

    Works through VecEnv wrappers and gymnasium wrappers; raises ``TypeError`` for a vec env whose
    envs live in other processes (``SubprocVecEnv``), where a goal source cannot be shared.
    """
    base = base_vec_env(venv)
    if not isinstance(base, DummyVecEnv):
        raise TypeError(
            f"the training envs must live in this process (DummyVecEnv), got {type(base).__name__}; "
            "a curriculum's goal source cannot reach envs in subprocesses"
        )
    envs = [e.unwrapped for e in base.envs]
    bad = [type(e).__name__ for e in envs if not isinstance(e, (VelocityVectorControlEnv, TaskEnv))]
    if bad:
        raise TypeError(f"expected VelocityVectorControlEnv or a gcpo.tasks env inside the vec env, found {bad}")
    return envs  # type: ignore[return-value]


def set_goal_sources(venv: VecEnv, source: GoalSource | Sequence[GoalSource | None] | None) -> None:
    """Install a goal source (one for all envs, or one per env) in every env of ``venv``.

    Each later episode of env ``i`` (auto-reset included) draws its goal from ``source(rng)``;
    ``None`` restores uniform goals. See :meth:`VelocityVectorControlEnv.set_goal_source`.
    """
    from gcpo.rl.workers import WorkerVecEnv

    base = base_vec_env(venv)
    n = base.num_envs if isinstance(base, WorkerVecEnv) else len(vvc_envs(venv))
    if source is None or callable(source):
        sources = [source] * n
    else:
        sources = list(source)
        if len(sources) != n:
            raise ValueError(f"got {len(sources)} goal sources for {n} envs")
    if isinstance(base, WorkerVecEnv):  # the sources stay here; the workers' envs get their goals
        base.set_goal_sources(sources)
        return
    for env, src in zip(vvc_envs(venv), sources):
        env.set_goal_source(src)


def make_vec_env(
    *,
    env_kwargs: Mapping[str, Any],
    n_envs: int,
    seed: int,
    goal_source: GoalSource | None = None,
    reward_scale: float = 1.0,
    n_workers: int = 1,
) -> VecEnv:
    """``n_envs`` training envs, in this process or stepped by ``n_workers`` worker processes.

    Each env is ``Monitor(PolicyObservation(make_goal_env(env_kwargs)))`` (the F-16 without a
    ``task`` key, see :func:`gcpo.tasks.make_goal_env`); env ``i``
    is seeded with ``seed + i`` at its first reset. With ``n_workers == 1`` they live in an
    :class:`InfoCopyDummyVecEnv` in this process; with more, in a
    :class:`gcpo.rl.workers.WorkerVecEnv` (blocks of consecutive envs, one per worker), which
    gives the same observations, rewards and infos bit for bit: ``n_workers`` is a pure speed
    knob. ``goal_source`` (optional) is installed in every env (:func:`set_goal_sources`). With
    ``reward_scale != 1`` the vec env is wrapped in :class:`ScaleReward` (the returned object is
    then a ``ScaleReward``; :func:`base_vec_env` gives the vec env inside). Close it when done
    (``venv.close()``) to stop the workers.
    """
    if not (isinstance(n_envs, (int, np.integer)) and n_envs >= 1):
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    if not (isinstance(n_workers, (int, np.integer)) and n_workers >= 1):
        raise ValueError(f"n_workers must be an integer >= 1, got {n_workers!r}")
    kwargs = dict(env_kwargs)
    venv: VecEnv
    if n_workers > 1 and n_envs > 1:
        from gcpo.rl.workers import WorkerVecEnv

        venv = WorkerVecEnv(kwargs, int(n_envs), int(n_workers))
    else:
        venv = InfoCopyDummyVecEnv([lambda kw=kwargs: _training_env(kw) for _ in range(int(n_envs))])
    venv.seed(int(seed))
    if goal_source is not None:
        set_goal_sources(venv, goal_source)
    if reward_scale != 1.0:
        venv = ScaleReward(venv, scale=reward_scale)
    return venv


def _not_a_policy(path: Path, why: str) -> InputError:
    return InputError(f"{path} is not a policy saved by gcpo ({why})")


def read_policy_file(path: str | Path, device: str = "cpu") -> Any:
    """What ``torch.load`` reads from a policy file (any object), or :class:`InputError` naming
    ``path`` when it is missing or not a torch file.

    Loaded with ``weights_only=False``: SB3 2.2's ``BasePolicy.load`` relies on torch's default,
    which is ``weights_only=True`` since torch 2.6 and refuses the gymnasium spaces SB3 saved;
    these are our own files.
    """
    p = Path(path)
    if not p.exists():
        raise MissingInputError(f"policy file {p} does not exist")
    if not p.is_file():
        raise _not_a_policy(p, "it is a folder, not a file")
    try:
        return th.load(str(p), map_location=device, weights_only=False)
    except Exception as e:  # random bytes, a truncated archive, a pickle of a missing class...
        raise _not_a_policy(p, f"not a readable torch file: {type(e).__name__}: {one_line(e)}") from None


def policy_from_saved(saved: Any, path: str | Path, device: str = "cpu") -> ActorCriticPolicy:
    """The ``ActorCriticPolicy`` a ``policy.save`` dict ``{"data": kwargs, "state_dict": ...}``
    describes (strict ``load_state_dict``), or :class:`InputError` naming ``path``."""
    p = Path(path)
    is_dict = isinstance(saved, dict)
    if not (is_dict and isinstance(saved.get("data"), dict) and isinstance(saved.get("state_dict"), Mapping)):
        what = f"a dict with keys {sorted(map(str, saved))[:8]}" if is_dict else f"a {type(saved).__name__}"
        raise _not_a_policy(p, f"it holds {what}, not the {{'data', 'state_dict'}} dict policy.save writes")
    try:
        policy = ActorCriticPolicy(**saved["data"])
    except Exception as e:
        why = f"its data do not build an ActorCriticPolicy: {type(e).__name__}: {one_line(e)}"
        raise _not_a_policy(p, why) from None
    try:
        policy.load_state_dict(saved["state_dict"], strict=True)
    except Exception as e:
        raise _not_a_policy(p, f"its state_dict does not fit the policy: {one_line(e)}") from None
    return policy.to(device)


def load_policy(path: str | Path, device: str = "cpu") -> BasePolicy:
    """Load an SB3 policy on ``device``: from an SB3 algorithm zip (``model.save``; the policy
    class and its kwargs are read from the zip, so a PPO subclass works too), from a
    ``policy.save`` file (what gcpo writes: ``ActorCriticPolicy(**saved["data"])`` with a strict
    ``load_state_dict``), or from a whole pickled policy (``torch.save(policy, path)``, as
    imitation's ``save_policy`` writes).

    A ``.zip`` must pass :func:`check_sb3_zip`; any other file is read by
    :func:`read_policy_file` and, unless it holds a policy object, built by
    :func:`policy_from_saved`. A missing file, a file that cannot be read and one that holds no
    policy each raise :class:`gcpo.files.InputError` naming ``path``.
    """
    p = Path(path)
    if p.suffix == ".zip":
        return _policy_from_zip(p, device)
    obj = read_policy_file(p, device)
    if isinstance(obj, BasePolicy):
        return obj.to(device)
    return policy_from_saved(obj, p, device)


def _policy_from_zip(p: Path, device: str) -> BasePolicy:
    """The policy of an SB3 algorithm zip, rebuilt from its class, spaces and kwargs."""
    from stable_baselines3.common.save_util import load_from_zip_file

    check_sb3_zip(p)
    try:
        data, params, _ = load_from_zip_file(p, device=device)
    except Exception as e:
        raise InputError(f"{p} is an SB3 model zip that cannot be read: {type(e).__name__}: {one_line(e)}") from e
    if data is None or params is None or "policy" not in params or "policy_class" not in data:
        raise InputError(f"{p} is not an SB3 model zip with a policy")
    try:
        policy = data["policy_class"](
            observation_space=data["observation_space"],
            action_space=data["action_space"],
            lr_schedule=lambda _: 0.0,
            **(data.get("policy_kwargs") or {}),
        )
        policy.load_state_dict(params["policy"])
    except Exception as e:
        raise InputError(f"{p} holds a policy that cannot be rebuilt: {type(e).__name__}: {one_line(e)}") from e
    return policy.to(device)


class PolicyController:
    """A saved policy (anything :func:`load_policy` reads) as a controller of
    :mod:`gcpo.demos.rollout`: ``reset(goal)`` does nothing (a policy is stateless) and
    ``act(obs)`` is the deterministic action on :func:`~gcpo.envs.encoding.encode_observation`
    of the dict observation, unscaled for a squashing policy.

    The forward pass runs on one observation at a time, on one torch thread (set when the
    controller is built): the action of a state never depends on what else is in a batch, so
    results are the same however goals are split across workers. Where
    :func:`deterministic_actor` is exact, the action is the actor's output without building the
    action distribution.

    A ``("policy", path)`` controller spec builds it (:data:`gcpo.demos.rollout.POLICY_CONTROLLER`).
    """

    def __init__(self, path: str | Path) -> None:
        th.set_num_threads(1)
        self.path = str(path)
        self.policy = load_policy(self.path)
        self.policy.set_training_mode(False)
        self._actor = deterministic_actor(self.policy)

    def reset(self, goal: np.ndarray) -> None:
        pass

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        x = th.as_tensor(encode_observation(obs)[None, :])
        with th.no_grad():
            if self._actor is not None:
                a = self._actor(x)
            else:
                a = self.policy._predict(x, deterministic=True)
        a = a.cpu().numpy().reshape(-1)
        if getattr(self.policy, "squash_output", False):
            a = self.policy.unscale_action(a)
        return a


SB3_ZIP_ENTRIES: tuple[str, ...] = ("data", "policy.pth")
"""the entries every SB3 algorithm zip (``model.save``) holds"""


def check_sb3_zip(path: str | Path) -> Path:
    """``path`` as a ``Path`` if it is an SB3 model zip (exists, is a zip, holds
    :data:`SB3_ZIP_ENTRIES`); else :class:`InputError` naming it. Reads only the zip directory."""
    p = Path(path)
    if not p.exists():
        raise MissingInputError(f"SB3 model {p} does not exist")
    if not p.is_file() or not zipfile.is_zipfile(p):
        raise InputError(f"{p} is not an SB3 model zip (not a zip archive, or a truncated one)")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
    except (zipfile.BadZipFile, OSError) as e:
        raise InputError(f"{p} is not an SB3 model zip ({one_line(e)})") from None
    missing = [n for n in SB3_ZIP_ENTRIES if n not in names]
    if missing:
        raise InputError(f"{p} is not an SB3 model zip (it lacks the entries {', '.join(missing)})")
    return p


def load_sb3_model(cls: Any, path: str | Path, **kwargs: Any) -> Any:
    """``cls.load(path, **kwargs)`` (e.g. ``KLRegularizedPPO``, ``SAC``) after
    :func:`check_sb3_zip`; any failure of the load becomes an :class:`InputError` naming ``path``
    (the original exception is chained as its ``__cause__``). ``path`` is passed on unchanged, so
    a valid zip loads exactly as ``cls.load`` would load it."""
    check_sb3_zip(path)
    try:
        return cls.load(path, **kwargs)
    except InputError:
        raise
    except Exception as e:
        name = getattr(cls, "__name__", str(cls))
        why = f"{type(e).__name__}: {one_line(e)}"
        raise InputError(f"{Path(path)} is an SB3 model zip that {name} cannot load: {why}") from e

