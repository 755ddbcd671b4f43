"""Models of the learning stages: the policy spaces, the KL-PPO factory and its learning rate,
and saving policies and SB3 models atomically and byte-reproducibly (the same params write the
same bytes, so DVC sees an unchanged output)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from gcpo.config import EnvParams, PPOParams
from gcpo.files import atomic_write, zip_entry


def policy_spaces(env: EnvParams):
    """The observation (19 encoded features, 11 more per earlier state with ``env.frame_stack``)
    and action spaces of every policy; on a task of :mod:`gcpo.tasks`, its encoding's features and
    its actions in [-1, 1]."""
    from gcpo.envs import n_features
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
    from gymnasium import spaces

    if not env.is_vvc:
        from gcpo.tasks import task_class

        cls = task_class(env.task)
        obs = spaces.Box(-np.inf, np.inf, shape=(int(cls.n_policy_features),), dtype=np.float32)
        return obs, spaces.Box(-1.0, 1.0, shape=(int(cls.action_dim),), dtype=np.float32)
    obs = spaces.Box(-np.inf, np.inf, shape=(n_features(env.frame_stack),), dtype=np.float32)
    act = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
    return obs, act


def save_policy(policy, path: str | Path) -> None:
    """``policy.save`` atomically (read back with :func:`gcpo.rl.policies.load_policy`)."""
    atomic_write(path, lambda tmp: policy.save(str(tmp)))


def _reproducible_sb3_data(body: bytes) -> bytes:
    """SB3's ``data`` entry with each pickled item reduced to its ``:type:`` and ``:serialized:``
    (what ``load`` reads): SB3 also writes the ``str()`` of every attribute of such an item, and
    those carry memory addresses (``<function ... at 0x7f...>``) that change from run to run."""
    data = json.loads(body)
    for key, item in data.items():
        if isinstance(item, dict) and ":serialized:" in item:
            data[key] = {k: item[k] for k in (":type:", ":serialized:") if k in item}
    return json.dumps(data, indent=4).encode()


def save_model(model, path: str | Path, *, exclude: Sequence[str] = ()) -> None:
    """``model.save`` atomically and byte-reproducibly: without the episode-statistics buffers
    (their entries carry wall-clock times) and ``start_time``, pickled items without their
    ``str()`` dumps (:func:`_reproducible_sb3_data`), SB3's ``system_info.txt`` without its OS line
    (the kernel's version: another machine would write other bytes for the same weights), and every
    zip entry dated 1980-01-01, so the same params write the same bytes and DVC sees an unchanged
    output."""
    raw = io.BytesIO()
    model.save(raw, exclude=[*exclude, "ep_info_buffer", "ep_success_buffer", "start_time"])
    body = reproducible_sb3_zip(raw.getvalue())
    atomic_write(path, lambda tmp: tmp.write_bytes(body), suffix=".zip")


def reproducible_sb3_zip(data: bytes) -> bytes:
    """An SB3 model zip as :func:`save_model` writes it (idempotent)."""
    import zipfile

    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            body = src.read(info.filename)
            if info.filename == "data":
                body = _reproducible_sb3_data(body)
            elif info.filename == "system_info.txt":
                body = b"".join(line for line in body.splitlines(keepends=True) if not line.startswith(b"- OS:"))
            dst.writestr(zip_entry(info.filename, info.compress_type), body)
    return out.getvalue()


def learning_rate(ppo: PPOParams) -> float | Callable[[float], float]:
    """SB3's ``learning_rate`` for ``ppo.lr_schedule``: the constant ``lr``, or ``lr`` times the
    progress remaining (1 at the start of ``learn``, 0 at ``total_timesteps``)."""
    if ppo.lr_schedule == "constant":
        return ppo.lr
    if ppo.lr_schedule == "linear":
        lr = float(ppo.lr)
        return lambda progress_remaining: lr * progress_remaining
    raise ValueError(f"unknown lr_schedule {ppo.lr_schedule!r}")


def build_kl_ppo(
    *, env: EnvParams, ppo: PPOParams, seed: int, n_envs: int | None = None, n_steps: int | None = None,
    batch_size: int | None = None, n_epochs: int | None = None, kl_coef: float | None = None, env_workers: int = 1,
):
    """A :class:`gcpo.rl.KLRegularizedPPO` on ``n_envs`` training envs (policy 128x128 Tanh, separate nets),
    stepped in ``env_workers`` worker processes (1: in this process), its PPO update on as many
    torch threads (the workers wait while it runs): a pure speed knob, the same model for any
    value. Close ``model.env`` when done to stop the workers."""
    from gcpo.rl import KLRegularizedPPO, make_policy_kwargs, make_vec_env

    venv = make_vec_env(
        env_kwargs=env.env_kwargs(), n_envs=n_envs or ppo.n_envs, seed=seed, reward_scale=ppo.reward_scale,
        n_workers=env_workers,
    )
    model = KLRegularizedPPO(
        policy="MlpPolicy",
        env=venv,
        kl_coef=ppo.kl_coef if kl_coef is None else kl_coef,
        learning_rate=learning_rate(ppo),
        n_steps=n_steps or ppo.n_steps,
        batch_size=batch_size or ppo.batch_size,
        n_epochs=n_epochs or ppo.n_epochs,
        gamma=env.gamma,
        gae_lambda=ppo.gae_lambda,
        clip_range=ppo.clip_range,
        ent_coef=ppo.ent_coef,
        vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm,
        policy_kwargs=make_policy_kwargs(log_std_init=ppo.log_std),
        use_sde=ppo.use_sde,
        sde_sample_freq=ppo.sde_sample_freq,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    model.update_threads = max(1, int(env_workers))
    return model
