"""What the DVC stages call: BC pre-training, value warm-up, GCPO training and evaluation.

Each function takes the validated parameter sections of :mod:`gcpo.config`, one replicate seed,
and an output directory; it writes its artifacts atomically (to a temporary sibling, then a
rename) so that a killed stage never leaves a file a later run would trust. The IRPO
refinement (:mod:`gcpo.demos.irpo`) calls the same functions with its own budgets.
"""

from __future__ import annotations

import io
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gcpo.config import BCParams, CurriculumParams, EnvParams, EvaluateParams, PPOParams, SACParams, TrainParams, WarmupParams
from gcpo.files import atomic_write, write_json, zip_entry  # noqa: F401 (write_json: for the stages)

STAGE_OFFSETS: dict[str, int] = {
    "pretrain_bc": 11,
    "warmup_value": 23,
    "train_gcpo": 37,
    "train_sac_her_mega": 53,
    "refine_demos": 71,
}
"""per-stage offsets, so that stages of one replicate draw independent random streams"""

TRAIN_VARIANTS: tuple[str, ...] = ("gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain")
"""GCPO and its two ablations of the paper's Table 2"""
EVAL_METHODS: tuple[str, ...] = ("bc", "gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain", "sac_her_mega")


def stage_seed(stage: str, replicate: int) -> int:
    """The seed of ``stage`` for replicate seed ``replicate`` (one seed per stage, from params)."""
    return int(replicate) * 1000 + STAGE_OFFSETS.get(stage, 0)


def log(msg: str) -> None:
    """Progress for people watching a stage (stderr, flushed)."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------ files
WALL_CLOCK_KEYS: frozenset[str] = frozenset({"time_s", "train_time_s", "steps_per_s", "wall_s"})
"""timings: they go to the stages' metrics files, never into an output a later stage depends on"""


def without_wall_clock(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """``metrics`` without its timings, so that the same params write byte-identical outputs
    (a timing inside ``models/`` or ``data/`` would change the output's hash on every run, and
    DVC would re-run every stage after it)."""
    return {k: v for k, v in metrics.items() if k not in WALL_CLOCK_KEYS}


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> None:
    """Write rows as CSV atomically (for ``dvc plots``)."""
    cols = list(columns) if columns is not None else (list(rows[0].keys()) if rows else [])
    lines = [",".join(cols)]
    for r in rows:
        lines.append(",".join(_csv_cell(r.get(c)) for c in cols))
    text = "\n".join(lines) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def run_replicates(fn: Callable[..., Any], jobs: Sequence[dict[str, Any]], n_workers: int | None = None) -> list[Any]:
    """Run ``fn(**job)`` for every job, in parallel processes (one per core at most)."""
    n = min(len(jobs), n_workers or os.cpu_count() or 1)
    if n <= 1:
        return [fn(**job) for job in jobs]
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes=n, maxtasksperchild=1) as pool:
        results = [pool.apply_async(_call, (fn, job)) for job in jobs]
        return [r.get() for r in results]


def _call(fn: Callable[..., Any], job: dict[str, Any]) -> Any:
    import torch

    torch.set_num_threads(1)
    return fn(**job)


# ------------------------------------------------------------------ models
def policy_spaces(env: EnvParams):
    """The observation (19 encoded features) and action spaces of every policy."""
    from gcpo.envs import N_FEATURES
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
    from gymnasium import spaces

    obs = spaces.Box(-np.inf, np.inf, shape=(N_FEATURES,), dtype=np.float32)
    act = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
    return obs, act


def load_policy(path: str | Path):
    """A policy saved by :func:`save_policy` (an SB3 ``ActorCriticPolicy``)."""
    from gcpo.rl.policies import load_policy as _load

    return _load(path)


def save_policy(policy, path: str | Path) -> None:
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
    ``str()`` dumps (:func:`_reproducible_sb3_data`), and every zip entry dated 1980-01-01, so the
    same params write the same bytes and DVC sees an unchanged output."""
    import zipfile

    raw = io.BytesIO()
    model.save(raw, exclude=[*exclude, "ep_info_buffer", "ep_success_buffer", "start_time"])
    raw.seek(0)

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(raw) as src, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                body = src.read(info.filename)
                if info.filename == "data":
                    body = _reproducible_sb3_data(body)
                entry = zip_entry(info.filename, info.compress_type)
                dst.writestr(entry, body)

    atomic_write(path, write, suffix=".zip")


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
    batch_size: int | None = None, n_epochs: int | None = None, kl_coef: float | None = None,
):
    """A :class:`gcpo.rl.KLRegularizedPPO` on ``n_envs`` training envs (policy 128x128 Tanh, separate nets)."""
    from gcpo.rl import KLRegularizedPPO, make_policy_kwargs, make_vec_env

    venv = make_vec_env(
        env_kwargs=env.env_kwargs(), n_envs=n_envs or ppo.n_envs, seed=seed, reward_scale=ppo.reward_scale
    )
    return KLRegularizedPPO(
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


# ------------------------------------------------------------------ BC
def pretrain_bc(*, demos_dir: str, p: BCParams, env: EnvParams, replicate: int, out_dir: str) -> dict[str, Any]:
    """BC on (a fraction of) a demonstration set; keep the best epoch by validation loss."""
    import torch

    from gcpo.demos.dataset import DemoSet
    from gcpo.envs import get_goal_space
    from gcpo.rl import evaluate_policy_on_goals, summarize, train_bc

    torch.set_num_threads(1)
    seed = stage_seed("pretrain_bc", replicate)
    rng = np.random.default_rng(seed)
    demos = DemoSet.load(demos_dir)
    used = demos.fraction(p.fraction, rng) if p.fraction < 1.0 else demos
    n = used.n_trajectories
    if n < 2:
        raise ValueError(f"{demos_dir} holds {n} demonstrations; BC needs at least 2")
    perm = rng.permutation(n)
    n_val = min(n - 1, max(1, int(round(p.val_fraction * n)))) if p.val_fraction > 0 else 0
    train_idx, val_idx = np.sort(perm[n_val:]), np.sort(perm[:n_val])
    train_t = used.subset(train_idx).to_transitions()
    val_t = used.subset(val_idx).to_transitions() if n_val else None
    obs_space, act_space = policy_spaces(env)
    t0 = time.perf_counter()

    def on_epoch(row: dict[str, Any]) -> None:
        if row["epoch"] % 5 == 0 or row["epoch"] == p.epochs:
            log(f"pretrain_bc seed {replicate}: epoch {row['epoch']}/{p.epochs} train {row['train_loss']:.4f} val {row.get('val_loss')}")

    policy, history = train_bc(
        transitions=train_t, val_transitions=val_t, observation_space=obs_space, action_space=act_space,
        rng=rng, batch_size=p.batch_size, epochs=p.epochs, ent_weight=p.ent_weight, l2_weight=p.l2_weight,
        lr=p.lr, seed=seed, on_epoch_end=on_epoch,
    )
    train_time = time.perf_counter() - t0
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_policy(policy, out / "policy.pt")
    metrics: dict[str, Any] = {
        "seed": replicate,
        "n_demos_total": int(demos.n_trajectories),
        "n_demos_used": int(n),
        "n_train_transitions": int(len(train_t)),
        "n_val_transitions": int(len(val_t)) if val_t is not None else 0,
        "train_time_s": round(train_time, 1),
    }
    best = min(history, key=lambda r: (r["val_loss"] if r.get("val_loss") is not None else r["train_loss"]))
    metrics.update(best_epoch=best["epoch"], train_loss=best["train_loss"], val_loss=best.get("val_loss"))
    if p.eval_goals > 0:
        goals = get_goal_space(env.goal_space).sample(np.random.default_rng(seed + 1), p.eval_goals)
        s = summarize(evaluate_policy_on_goals(policy, goals, env_kwargs=env.env_kwargs(), n_envs=16))
        metrics.update(
            eval_goals=p.eval_goals, success_rate_nmr=s["success_rate_nmr"], success_rate_mr=s["success_rate_mr"],
            mean_length=s["length_mean"],
        )
        log(f"pretrain_bc seed {replicate}: quick eval NMR {s['success_rate_nmr']:.3f} MR {s['success_rate_mr']:.3f}")
    write_json(out / "metrics.json", without_wall_clock(metrics))
    write_json(out / "history.json", history)
    return {"metrics": metrics, "history": history}


# ------------------------------------------------------------------ value warm-up
def warmup_value(*, bc_dir: str, p: WarmupParams, env: EnvParams, replicate: int, out_dir: str) -> dict[str, Any]:
    """Freeze the BC policy, train only the value net on online rollouts, save the model."""
    import torch

    from gcpo.rl import warmup_value as _warmup

    torch.set_num_threads(1)
    seed = stage_seed("warmup_value", replicate)
    # the warm-up trains the value path only (its own Adam at ``p.lr``): PPO's clip range, entropy,
    # value and KL coefficients and its learning-rate schedule play no part in it
    ppo = PPOParams(
        n_envs=p.n_envs, n_steps=p.n_steps, batch_size=p.batch_size, n_epochs=p.n_epochs, gae_lambda=p.gae_lambda,
        max_grad_norm=p.max_grad_norm, log_std=p.log_std, reward_scale=p.reward_scale, lr=p.lr, use_sde=p.use_sde,
        sde_sample_freq=p.sde_sample_freq,
    )
    model = build_kl_ppo(env=env, ppo=ppo, seed=seed)
    model.load_pretrained(load_policy(Path(bc_dir) / "policy.pt"), log_std=p.log_std)

    def on_round(row: dict[str, Any]) -> None:
        log(f"warmup_value seed {replicate}: round {row.get('round')} steps {row.get('steps')} EV {row.get('explained_variance', row.get('ev'))}")

    t0 = time.perf_counter()
    m = _warmup(model, max_steps=p.max_steps, lr=p.lr, patience=p.patience, min_delta=p.min_delta, on_round_end=on_round)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_model(model, out / "model.zip")
    save_policy(model.policy, out / "policy.pt")
    metrics = {"seed": replicate, "time_s": round(time.perf_counter() - t0, 1), **{k: v for k, v in m.items() if k != "history"}}
    write_json(out / "metrics.json", without_wall_clock(metrics))
    write_json(out / "history.json", m.get("history", []))
    return {"metrics": metrics, "history": m.get("history", [])}


# ------------------------------------------------------------------ GCPO
def make_curriculum(c: CurriculumParams, env: EnvParams, seed: int, expert_goals: np.ndarray | None):
    from gcpo.curriculum import Curriculum, make_sampler
    from gcpo.envs import get_goal_space

    space = get_goal_space(env.goal_space)
    sampler = make_sampler(
        c.sampler, low=space.low_array, high=space.high_array, rng=np.random.default_rng(seed),
        n_components=c.n_components, min_goals=c.min_goals, n_candidates=c.n_candidates, reg_covar=c.reg_covar,
        expert_goals=expert_goals if c.sampler == "expert" else None,
    )
    return Curriculum(sampler=sampler, kappa=c.kappa)


def variant_params(variant: str, p: TrainParams) -> TrainParams:
    """GCPO's ablations as parameter changes: no curriculum = uniform goals; no pre-training = no KL."""
    if variant == "gcpo":
        return p
    if variant == "gcpo_no_curriculum":
        return replace(p, curriculum=replace(p.curriculum, sampler="none"))
    if variant == "gcpo_no_pretrain":
        return replace(p, ppo=replace(p.ppo, kl_coef=0.0))
    raise ValueError(f"unknown variant {variant!r}; allowed: {list(TRAIN_VARIANTS)}")


def gcpo_model(
    *, variant: str, init_dir: str | None, p: TrainParams, env: EnvParams, replicate: int,
    expert_goals: np.ndarray | None = None, stage: str = "train_gcpo",
):
    """The KL-PPO model and curriculum callback that ``train_gcpo`` trains: built from ``p``
    (after ``variant_params``), loaded from the warmed-up model in ``init_dir`` (or, from
    scratch, with gSDE calibrated to the same initial action std), seeded from ``stage`` and
    ``replicate``. Returns ``(model, callback, params)``, ``params`` being ``p`` after the variant's changes."""
    from gcpo.rl import CurriculumCallback, KLRegularizedPPO

    p = variant_params(variant, p)
    seed = stage_seed(stage, replicate)
    model = build_kl_ppo(env=env, ppo=p.ppo, seed=seed)
    if init_dir is not None:
        from gcpo.rl.policies import load_sb3_model

        warm = load_sb3_model(KLRegularizedPPO, Path(init_dir) / "model.zip", device="cpu")
        model.load_pretrained(warm.policy.state_dict(), log_std=p.ppo.log_std)
        del warm
    elif p.ppo.use_sde:  # from scratch: the same initial action std as with pre-training
        model.calibrate_sde(p.ppo.log_std)
        model.set_reference_policy(model.policy)
    curriculum = make_curriculum(p.curriculum, env, seed + 1, expert_goals)
    cb = CurriculumCallback(
        curriculum=curriculum, env_kwargs=env.env_kwargs(), eval_freq=p.curriculum.eval_freq,
        n_eval_goals=p.curriculum.n_eval_goals, seed=seed + 2, n_eval_envs=8,
    )
    return model, cb, p


def train_gcpo(
    *, variant: str, init_dir: str | None, p: TrainParams, env: EnvParams, replicate: int, out_dir: str,
    expert_goals: np.ndarray | None = None, stage: str = "train_gcpo",
) -> dict[str, Any]:
    """KL-PPO + self-curriculum from the warmed-up model (or from scratch for ``gcpo_no_pretrain``)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    model, cb, p = gcpo_model(variant=variant, init_dir=init_dir, p=p, env=env, replicate=replicate,
                              expert_goals=expert_goals, stage=stage)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    total = p.ppo.total_steps
    t0 = time.perf_counter()

    class Watch(BaseCallback):
        """Progress lines, and the best policy by online evaluation success."""

        def __init__(self) -> None:
            super().__init__()
            self.best = -1.0
            self.seen = 0
            self.last_log = 0

        def _on_step(self) -> bool:
            if len(cb.history) > self.seen:
                self.seen = len(cb.history)
                h = cb.history[-1]
                rate = float(h["eval_success_rate"])
                if rate > self.best:
                    self.best = rate
                    save_policy(self.model.policy, out / "best_policy.pt")
                fps = self.num_timesteps / max(time.perf_counter() - t0, 1e-9)
                log(
                    f"{stage} {variant} seed {replicate}: {self.num_timesteps}/{total} steps "
                    f"({100 * self.num_timesteps / total:.0f}%, {fps:.0f} steps/s) eval success {rate:.3f} "
                    f"goal difficulty {h.get('behaviour_goal_difficulty')}"
                )
            return True

    watch = Watch()
    model.learn(total_timesteps=total, callback=[cb, watch], progress_bar=False)
    cb.evaluate_and_update()  # the final evaluation
    h = cb.history[-1]
    if float(h["eval_success_rate"]) > watch.best:
        save_policy(model.policy, out / "best_policy.pt")
    save_policy(model.policy, out / "final_policy.pt")
    elapsed = time.perf_counter() - t0
    history = [dict(r, seed=replicate) for r in cb.history]
    metrics = {
        "seed": replicate,
        "variant": variant,
        "total_steps": int(model.num_timesteps),
        "time_s": round(elapsed, 1),
        "steps_per_s": round(model.num_timesteps / elapsed, 1),
        "final_eval_success_rate": float(h["eval_success_rate"]),
        "best_eval_success_rate": max(float(r["eval_success_rate"]) for r in cb.history),
        "final_kl_ref": float(getattr(model, "last_kl_ref", float("nan"))),
    }
    write_json(out / "metrics.json", without_wall_clock(metrics))
    write_json(out / "history.json", history)
    return {"metrics": metrics, "history": history}


# ------------------------------------------------------------------ SAC + HER + MEGA
def train_sac_her_mega(*, p: SACParams, env: EnvParams, replicate: int, out_dir: str) -> dict[str, Any]:
    from stable_baselines3.common.callbacks import BaseCallback

    from gcpo.baselines import train_sac_her_mega as _train

    seed = stage_seed("train_sac_her_mega", replicate)
    t0 = time.perf_counter()

    class Progress(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % 10_000 < self.training_env.num_envs:
                log(f"train_sac_her_mega seed {replicate}: {self.num_timesteps}/{p.total_steps} steps")
            return True

    model = _train(
        env_kwargs=env.env_kwargs(), total_steps=p.total_steps, seed=seed, n_envs=p.n_envs,
        learning_starts=p.learning_starts, batch_size=p.batch_size, train_freq=p.train_freq,
        gradient_steps=p.gradient_steps, lr=p.lr, gamma=env.gamma, n_sampled_goal=p.n_sampled_goal,
        mega={"refit_every": p.refit_every, "n_candidates": p.n_candidates}, callback=Progress(),
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_model(model, out / "model.zip", exclude=["replay_buffer", "mega_callback"])
    metrics = {"seed": replicate, "total_steps": int(model.num_timesteps), "time_s": round(time.perf_counter() - t0, 1)}
    write_json(out / "metrics.json", without_wall_clock(metrics))
    return {"metrics": metrics}


# ------------------------------------------------------------------ evaluation
ACTOR_FILES: dict[str, str] = {
    "bc": "policy.pt",
    "gcpo": "final_policy.pt",
    "gcpo_no_curriculum": "final_policy.pt",
    "gcpo_no_pretrain": "final_policy.pt",
    "sac_her_mega": "model.zip",
}
"""the file in each seed's model folder that :func:`load_actor` evaluates"""


def load_actor(method: str, model_dir: str | Path):
    """The evaluated actor of a method: an SB3 policy, or a callable on raw observations; a
    missing or corrupt file is an :class:`gcpo.files.InputError` naming it."""
    from gcpo.rl.policies import load_sb3_model

    path = Path(model_dir) / ACTOR_FILES[method]
    if method == "sac_her_mega":
        from stable_baselines3 import SAC
        from stable_baselines3.common.buffers import DictReplayBuffer

        from gcpo.baselines import SACHERPolicy

        # the replay buffer is not saved; load the actor without rebuilding HER's buffer
        custom = {"replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}, "buffer_size": 1}
        return SACHERPolicy(load_sb3_model(SAC, path, device="cpu", custom_objects=custom))
    return load_policy(path)


def evaluation_goals(p: EvaluateParams, env: EnvParams) -> np.ndarray:
    """The fixed, seeded evaluation goals (uniform on the desired space)."""
    from gcpo.envs import get_goal_space

    return get_goal_space(env.goal_space).sample(np.random.default_rng(p.seed), p.n_goals)


def evaluate(*, method: str, model_dir: str, p: EvaluateParams, env: EnvParams, replicate: int) -> dict[str, Any]:
    import torch

    from gcpo.rl import evaluate_policy_on_goals, summarize

    torch.set_num_threads(1)
    goals = evaluation_goals(p, env)
    t0 = time.perf_counter()
    res = evaluate_policy_on_goals(
        load_actor(method, model_dir), goals, env_kwargs=env.env_kwargs(), n_envs=p.n_envs, record_actions=True
    )
    s = summarize(res)
    metrics = {
        "method": method,
        "seed": replicate,
        "n_goals": int(len(goals)),
        "success_rate_nmr": s["success_rate_nmr"],
        "success_rate_mr": s["success_rate_mr"],
        "mean_length": s["length_mean"],
        "std_length": s["length_std"],
        "mean_smoothness": s["smoothness_mean"],
        "std_smoothness": s["smoothness_std"],
        "termination_reasons": s["termination_reasons"],
        "time_s": round(time.perf_counter() - t0, 1),
    }
    succ = res.success
    achieved = res.final_achieved[succ]
    return {"metrics": metrics, "achieved": achieved, "goals": goals, "success": succ}


def flat_summary(per_seed: Sequence[Mapping[str, Any]], **extra: Any) -> dict[str, Any]:
    """Flat metrics for ``dvc metrics``: every numeric key as mean and std over seeds, plus per seed."""
    out: dict[str, Any] = dict(extra)
    out["seeds"] = [int(m["seed"]) for m in per_seed]
    keys = [k for k in per_seed[0] if k != "seed"] if per_seed else []
    for k in keys:
        vals = [m.get(k) for m in per_seed]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            arr = np.asarray(vals, dtype=float)
            out[k] = float(arr.mean())
            out[f"{k}_std"] = float(arr.std())
        elif all(isinstance(v, str) for v in vals) and len(set(vals)) == 1:
            out[k] = vals[0]
    out["per_seed"] = {str(int(m["seed"])): {k: v for k, v in m.items() if k != "seed"} for m in per_seed}
    return out
