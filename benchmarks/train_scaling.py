"""One training on several cores: a seed's KL-PPO + curriculum steps/s with its envs stepped by
1, 2, ... worker processes and its PPO update on as many torch threads, measured in the same run,
and the wall time that these figures project for the default pipeline and the paper profile on
bigger machines.

Each run trains the same fresh policy with ``params.yaml``'s ``train_gcpo`` settings (16 envs,
gSDE, the curriculum's online evaluations) for ``--steps`` env steps; the worker counts
alternate (1, 2, 1, 2, ...) so that the drift of a shared machine hits them alike, and the
workers' start-up is left out of the timed part (it is reported on its own). ``--serial-update``
adds, in the same alternation, runs of 2 workers whose update stays on one thread (how a
training used its cores before the update was threaded), to show what the threads give;
``--central-forward`` runs of 2 workers whose rollouts' forward stays one pass in the training
process (before ``gcpo.rl.workers.BlockForward``).

The same run measures the vec env alone (random actions, no learner) with 1 and more workers,
and times the parts of the 1-worker runs: the share of a 1-worker training step that more cores
can shrink, ``f``, is the time in the vec env's steps, the PPO update, the curriculum's
evaluation rounds and the rollouts' policy forward (all four split over the workers: the
forward in the workers' blocks, ``gcpo.rl.workers.BlockForward``); the rest (SB3's
bookkeeping, the curriculum's mixture fits) stays on one core (Amdahl:
``s(w) = 1 / ((1 - f) + f / w)``). It also measures how fast a process steps an env while a
second one does on the other core, against alone (``two_process_contention``, the median of
``--contention-rounds`` alternations, each round's ratio beside it): with Amdahl's bound, the
most two workers could give if every split part split perfectly and pipes cost nothing.

The projection takes the measured rates of this run and the stage figures of the committed
default run (``metrics/``) and states its assumptions in the record. Prints JSON (also written
to ``benchmarks/results/train_scaling.json`` with the machine, ``record.py``).

    python benchmarks/train_scaling.py [--steps 200000] [--repeats 2] [--workers 1 2] [--serial-update]
                                       [--central-forward] [--contention-rounds 3]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import record
from train_profile import _Timer

REPO = Path(__file__).resolve().parents[1]


def train_rate(workers: int, steps: int, seed: int, *, update_threads: int | None = None,
               central_forward: bool = False) -> tuple[float, float, dict]:
    """(steps/s of ``learn``, seconds to build the model and start its workers, the shares of
    ``learn``'s time spent in the PPO update, in the vec env's steps, in the curriculum's
    evaluation rounds and in the rollouts' policy forward); the update on ``update_threads`` threads (default: ``workers``, as the
    training stages run it); with ``central_forward``, the rollouts' policy forward stays one pass
    in this process (as before ``gcpo.rl.workers.BlockForward``)."""
    import torch

    from gcpo.config import EnvParams, TrainParams, load_section
    from gcpo.pipeline.models import build_kl_ppo
    from gcpo.pipeline.train import make_curriculum
    from gcpo.rl import CurriculumCallback

    torch.set_num_threads(1)
    env = load_section(EnvParams, "env")
    tp = load_section(TrainParams, "train_gcpo")
    ppo = replace(tp.ppo, total_steps=steps)
    t0 = time.perf_counter()
    model = build_kl_ppo(env=env, ppo=ppo, seed=seed, env_workers=workers)
    cb = CurriculumCallback(
        curriculum=make_curriculum(tp.curriculum, env, seed + 1, None), env_kwargs=env.env_kwargs(),
        eval_freq=tp.curriculum.eval_freq, n_eval_goals=tp.curriculum.n_eval_goals, seed=seed + 2, n_eval_envs=8,
    )
    if update_threads is not None:
        model.update_threads = update_threads
    start = time.perf_counter() - t0
    timers = {k: _Timer() for k in ("update", "env", "evaluation", "forward")}
    model.train = timers["update"].wrap(model.train)  # type: ignore[method-assign]
    model.env.step = timers["env"].wrap(model.env.step)  # type: ignore[method-assign]
    cb._evaluate = timers["evaluation"].wrap(cb._evaluate)  # type: ignore[method-assign]
    import gcpo.rl.policies as policies

    exact_forward = policies.rollout_forward  # what collect_rollouts runs each step (this process's part)

    def timed_forward(policy):
        fast = exact_forward(policy)
        return None if fast is None else timers["forward"].wrap(fast)

    policies.rollout_forward = timed_forward
    from gcpo.rl.workers import WorkerVecEnv

    block_forward = WorkerVecEnv.rollout_forward
    if central_forward:
        WorkerVecEnv.rollout_forward = lambda self, policy, fast: fast  # type: ignore[method-assign]
    try:
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps, callback=[cb])
        wall = time.perf_counter() - t0
        return model.num_timesteps / wall, start, {k: t.s / wall for k, t in timers.items()}
    finally:
        policies.rollout_forward = exact_forward
        WorkerVecEnv.rollout_forward = block_forward  # type: ignore[method-assign]
        model.env.close()


def env_rate(workers: int, seconds: float, n_envs: int = 16) -> float:
    """Agent steps/s of the training vec env alone (random actions, resets included)."""
    import numpy as np

    from gcpo.config import EnvParams, load_section
    from gcpo.rl import make_vec_env

    env = load_section(EnvParams, "env")
    venv = make_vec_env(env_kwargs=env.env_kwargs(), n_envs=n_envs, seed=0, n_workers=workers)
    try:
        rng = np.random.default_rng(0)
        acts = rng.uniform(-1, 1, size=(64, n_envs, 4)).astype(np.float32)
        venv.reset()
        n = 0
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            venv.step(acts[n % 64])
            n += 1
        return n * n_envs / (time.perf_counter() - t0)
    finally:
        venv.close()


def _single_env_rate(seconds: float, seed: int, queue) -> None:
    from env_throughput import env_rate as one_env_rate

    queue.put(one_env_rate(seconds, seed=seed)[0])


def contention(seconds: float, rounds: int = 1) -> tuple[float, list[float]]:
    """How fast one env steps while another process steps its own on the other core, against
    alone (each in a fresh process): what the cores, caches and memory of this machine leave a
    process when every core is busy, the ceiling of any split of the work over two processes.
    ``rounds`` alternations of (alone, together): the median of their ratios, and each round's."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    q = ctx.Queue()

    def run(n: int) -> list[float]:
        procs = [ctx.Process(target=_single_env_rate, args=(seconds, i, q)) for i in range(n)]
        for p in procs:
            p.start()
        rates = [q.get() for _ in procs]
        for p in procs:
            p.join()
        return rates

    ratios = []
    for _ in range(rounds):
        alone = run(1)[0]
        together = run(2)
        ratios.append(sum(together) / len(together) / alone)
    return float(statistics.median(ratios)), [round(x, 3) for x in ratios]


def amdahl(f: float, w: float) -> float:
    return 1.0 / ((1.0 - f) + f / w)


# ---------------------------------------------------------------------------- projection
def _load(path: str) -> dict:
    return json.loads((REPO / path).read_text())


def _params(path: str) -> dict:
    import yaml

    return yaml.safe_load((REPO / path).read_text())


def project(r1: float, f: float, eff2: float) -> dict:
    """Hours of the default pipeline and of the paper profile on 2 cores, one 64-core machine and
    four of them, from this run's training rate ``r1`` (1 worker), parallel share ``f`` (env
    steps, update, evaluations, rollout forward) and the measured 2-worker efficiency ``eff2`` (measured speed-up / Amdahl's), and the
    committed default run's stage figures."""
    collect = _load("metrics/collect_demos.json")
    refine = _load("metrics/refine_demos.json")
    bc = _load("metrics/pretrain_bc.json")
    warm = _load("metrics/warmup_value.json")
    sac = _load("metrics/train_sac_her_mega.json")
    ev = [_load(f"metrics/evaluate/{m}.json") for m in ("bc", "gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain", "sac_her_mega")]
    default, paper = _params("params.yaml"), _params("profiles/paper.yaml")

    # per-core rates of the committed default run (2 workers for the grid rollouts)
    grid_core_steps_s = collect["flown_steps"] / (collect["collect_wall_s"] * collect["n_workers"])
    steps_per_goal = collect["flown_steps"] / collect["goals_tried"]
    sac_rate = default["train_sac_her_mega"]["total_steps"] / sac["time_s"]
    bc_s_per_epoch_transition = bc["train_time_s"] / (default["pretrain_bc"]["epochs"] * collect["n_transitions"])
    eval_s = sum(e["time_s"] for e in ev)  # one seed per core: the seeds run side by side

    def speed(workers: int, n_envs: int) -> float:
        w = max(1, min(workers, n_envs))
        return r1 * (1.0 if w == 1 else amdahl(f, w) * eff2)

    def hours(p: dict, cores: int, nodes: int, paper_scale: bool) -> float:
        seeds = len(p["seeds"])
        total = cores * nodes
        cpn = cores  # cores per node: one training runs on one node
        n_goals = 1
        for lo, hi, st in (p["collect_demos"]["grid"][a] for a in ("v", "mu", "chi")):
            n_goals *= int(round((hi - lo) / st)) + 1
        t_ratio = p["collect_demos"]["max_episode_steps"] / default["collect_demos"]["max_episode_steps"]
        goals_tried = n_goals * (2 if p["collect_demos"]["mirror"] else 1)
        grid_steps = goals_tried * steps_per_goal * t_ratio  # upper bound: failures fly to T_max
        grid_cores = min(total, math.ceil(goals_tried / p["collect_demos"]["chunk_size"]))
        t_grid = grid_steps / (grid_core_steps_s * grid_cores)
        transitions = collect["n_transitions"]
        if paper_scale:  # demonstrations grow with the grid (same coverage, same lengths)
            transitions *= n_goals / _default_goals(default)
        t_bc = bc_s_per_epoch_transition * p["pretrain_bc"]["epochs"] * transitions
        r = p["refine_demos"]
        ppo_workers = cpn  # the refinement trains one model at a time: the node's cores
        t_refine = r["iterations"] * (
            r["ppo"]["total_steps"] / speed(ppo_workers, r["ppo"]["n_envs"])
            + bc_s_per_epoch_transition * r["bc"]["epochs"] * transitions
            + r["warmup"]["max_steps"] / speed(ppo_workers, r["warmup"]["n_envs"])
            + t_grid
        )
        # the per-seed stages: seeds side by side, as many at once as the cluster holds
        waves = math.ceil(seeds / max(1, total))  # seeds per core at most
        per_node = max(1, math.ceil(seeds / nodes))  # seeds sharing a node
        w = max(1, cpn // per_node)
        tp = p["train_gcpo"]["ppo"]
        t_train = 3 * waves * tp["total_steps"] / speed(w, tp["n_envs"])  # three variants, one after another
        t_warm = waves * p["warmup_value"]["max_steps"] / speed(w, p["warmup_value"]["n_envs"])
        t_sac = waves * p["train_sac_her_mega"]["total_steps"] / sac_rate
        t_eval = waves * eval_s * p["evaluate"]["n_goals"] / default["evaluate"]["n_goals"]
        t_bc_all = waves * t_bc
        return (t_grid + t_refine + t_bc_all + t_warm + t_train + t_sac + t_eval) / 3600.0

    out = {}
    for name, p, scale in (("default_pipeline", default, False), ("paper_profile", paper, True)):
        out[name] = {
            "this_machine_2_cores_h": round(hours(p, 2, 1, scale), 2),
            "one_64_core_machine_h": round(hours(p, 64, 1, scale), 2),
            "four_64_core_machines_h": round(hours(p, 64, 4, scale), 2),
        }
    out["inputs"] = {
        "train_steps_per_s_1_worker": round(r1, 1),
        "parallel_share_f": round(f, 3),
        "two_worker_efficiency_vs_amdahl": round(eff2, 3),
        "grid_rollout_steps_per_s_per_core": round(grid_core_steps_s, 1),
        "grid_steps_per_goal_at_T400": round(steps_per_goal, 1),
        "sac_steps_per_s": round(sac_rate, 1),
        "warmup_value_committed_s": warm["time_s"],
        "refine_committed_s": refine["d1"]["time_s"],
    }
    out["assumptions"] = [
        "every core is as fast as one of this machine's; a training of w env workers (its update on w threads) "
        "runs at r1 * amdahl(f, w) * (measured 2-worker speed-up / amdahl(f, 2)), w capped at n_envs (one env "
        "per worker), f the share of a 1-worker step in the env steps, the update, the evaluation rounds and the rollout forward",
        "one training runs on one node; the seeds of a stage run side by side (on a cluster: spread over the nodes "
        "by the ray backend), the three training variants and the stages run one after another (dvc repro)",
        "the per-step cost of KL-PPO does not change with n_envs / n_steps / batch size (the paper profile's "
        "64 envs x 2048 steps and batch 4096 against the default's 16 x 256 and 1024)",
        "grid rollouts (collection, refinement rollouts) spread over min(cores, chunks) cores at the committed "
        "PID collection's per-core rate (a policy's rollouts add its forward pass); their steps per goal scale with "
        "T_max (an upper bound: only failures fly to T_max)",
        "BC time scales with epochs x transitions; the paper grid's demonstrations grow with its goal count at "
        "the default run's coverage and lengths; SAC and the evaluations run one core per seed",
        "the value warm-up runs to max_steps (early stopping ends it sooner); process start-up, imports and DVC's "
        "hashing are left out",
    ]
    return out


def _default_goals(p: dict) -> int:
    n = 1
    for lo, hi, st in (p["collect_demos"]["grid"][a] for a in ("v", "mu", "chi")):
        n *= int(round((hi - lo) / st)) + 1
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200_000, help="env steps per training run")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--env-seconds", type=float, default=5.0, help="seconds of the env-only measurement")
    ap.add_argument("--contention-rounds", type=int, default=3,
                    help="alternations of one env alone and two side by side (the median ratio is kept)")
    ap.add_argument("--serial-update", action="store_true",
                    help="also run 2 workers with the update on one thread (the update's threads' share)")
    ap.add_argument("--central-forward", action="store_true",
                    help="also run 2 workers with the rollouts' forward in one pass here (what the blocks' forward gives)")
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    if 1 not in args.workers:
        ap.error("--workers must include 1 (the baseline)")
    if args.contention_rounds < 1:
        ap.error(f"--contention-rounds {args.contention_rounds}: allowed: an integer >= 1")
    arms = ([(w, None) for w in args.workers] + ([(2, 1)] if args.serial_update else [])
            + ([(2, "central")] if args.central_forward else []))
    names = {None: "", 1: "_serial_update", "central": "_central_forward"}
    label = {a: f"{a[0]}{names[a[1]]}" for a in arms}
    rates: dict[tuple, list[float]] = {a: [] for a in arms}
    starts: dict[tuple, list[float]] = {a: [] for a in arms}
    shares: list[dict] = []
    for r in range(args.repeats):
        for a in arms:
            rate, start, share = train_rate(a[0], args.steps, seed=r, update_threads=a[1] if a[1] == 1 else None,
                                            central_forward=a[1] == "central")
            rates[a].append(rate)
            starts[a].append(start)
            if a == (1, None):
                shares.append(share)
            print(f"{label[a]} worker(s), run {r}: {rate:.0f} steps/s (start-up {start:.1f} s; of the run: update "
                  f"{100 * share['update']:.0f} %, env steps {100 * share['env']:.0f} %, evaluations "
                  f"{100 * share['evaluation']:.0f} %, forward {100 * share['forward']:.0f} %)", file=sys.stderr,
                  flush=True)
    env1 = env_rate(1, args.env_seconds)
    env_w = {w: env_rate(w, args.env_seconds) for w in args.workers if w != 1}
    busy, busy_rounds = contention(args.env_seconds, args.contention_rounds)
    mean = {a: sum(v) / len(v) for a, v in rates.items()}
    base = mean[(1, None)]
    env_share = min(0.999, base / env1)
    upd_share = sum(x["update"] for x in shares) / len(shares)
    eval_share = sum(x["evaluation"] for x in shares) / len(shares)
    step_share = sum(x["env"] for x in shares) / len(shares)
    fwd_share = sum(x["forward"] for x in shares) / len(shares)
    f = min(0.999, step_share + upd_share + eval_share + fwd_share)  # all that workers and threads split
    speedup = {a: mean[a] / base for a in arms}
    w2 = 2 if 2 in args.workers else max(args.workers)
    eff2 = speedup[(w2, None)] / amdahl(f, w2) if w2 != 1 else 1.0
    out = {
        "steps_per_run": args.steps,
        "train_steps_per_s": {label[a]: [round(x, 1) for x in v] for a, v in rates.items()},
        "train_mean_steps_per_s": {label[a]: round(v, 1) for a, v in mean.items()},
        "speedup_vs_1_worker": {label[a]: round(v, 3) for a, v in speedup.items()},
        "target_speedup_2_workers": 1.7,
        "worker_start_s": {label[a]: round(sum(v) / len(v), 2) for a, v in starts.items()},
        "env_only_steps_per_s": {"1": round(env1, 1), **{str(w): round(v, 1) for w, v in env_w.items()}},
        "env_share": round(env_share, 3),
        "update_share_1_worker": round(upd_share, 3),
        "parallel_share_f": round(f, 3),
        "shares_1_worker": {"env_steps": round(step_share, 3), "update": round(upd_share, 3),
                            "evaluations": round(eval_share, 3), "forward": round(fwd_share, 3),
                            "serial_rest": round(1 - f, 3)},
        "two_process_contention": round(busy, 3),
        "two_process_contention_rounds": busy_rounds,
        "two_worker_bound": {
            "amdahl_all_split": round(amdahl(f, 2), 3),
            "with_contention": round(amdahl(f, 2) * busy, 3),
            "assumes": "the env steps, the update, the evaluation rounds and the rollouts' policy forward split "
                       "perfectly over 2 cores, no pipe costs; SB3's bookkeeping and the mixture fits (serial_rest) on one; "
                       "with_contention: every process at two_process_contention of its speed alone",
        },
        "amdahl_speedup": {str(w): round(amdahl(f, w), 3) for w in (2, 4, 8, 16)},
        "projection": project(base, f, eff2),
    }
    record.save("train_scaling", out, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
