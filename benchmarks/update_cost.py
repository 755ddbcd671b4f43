"""The PPO update's cost per agent step, with the reference policy's Gaussian computed once per
update against once per minibatch and epoch, and where the update's time goes.

Builds ``params.yaml``'s ``train_gcpo`` learner (KL-PPO, gSDE, 16 envs x 256 steps, minibatches
of 1024, 5 epochs), fills its rollout buffer with one rollout, and then times
``KLRegularizedPPO.train`` on that buffer from the same policy and optimiser state, alternating
the two ways of computing the reference (``--repeats`` each, so the drift of a shared machine
hits them alike). The baseline is the per-minibatch forward pass (``_ReferenceCache`` disabled),
measured in the same run. Both must end with the same weights bit for bit (``same_update``).
A ``torch.profiler`` pass over one cached update gives each operator's share of it.

Prints JSON (also written to ``benchmarks/results/update_cost.json``, ``record.py``).

    python benchmarks/update_cost.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import record


def measure(repeats: int, seed: int) -> dict:
    import numpy as np
    import torch

    import gcpo.rl.kl_ppo as kl_ppo
    from gcpo.config import EnvParams, TrainParams, load_section
    from gcpo.pipeline.models import build_kl_ppo

    torch.set_num_threads(1)
    env = load_section(EnvParams, "env")
    tp = load_section(TrainParams, "train_gcpo")
    model = build_kl_ppo(env=env, ppo=tp.ppo, seed=seed)
    rows = model.n_envs * model.n_steps
    model.learn(rows)  # one rollout and its update: the buffer stays full
    policy0 = copy.deepcopy(model.policy.state_dict())
    optim0 = copy.deepcopy(model.policy.optimizer.state_dict())
    rng0 = (np.random.get_state(), torch.get_rng_state())  # the minibatches' permutations
    init = kl_ppo._ReferenceCache.__init__

    def per_minibatch(self, *a, **k):
        init(self, *a, **k)
        self.enabled = False

    def restore() -> None:
        model.policy.load_state_dict(policy0)
        model.policy.optimizer.load_state_dict(copy.deepcopy(optim0))  # it keeps (and updates) the given tensors
        np.random.set_state(rng0[0])
        torch.set_rng_state(rng0[1])

    def one(cached: bool) -> tuple[float, dict]:
        restore()
        kl_ppo._ReferenceCache.__init__ = init if cached else per_minibatch  # type: ignore[method-assign]
        try:
            t = time.perf_counter()
            model.train()
            dt = time.perf_counter() - t
        finally:
            kl_ppo._ReferenceCache.__init__ = init  # type: ignore[method-assign]
        return dt, {k: v.clone() for k, v in model.policy.state_dict().items()}

    times: dict[str, list[float]] = {"cached": [], "per_minibatch": []}
    finals: dict[str, dict] = {}
    one(True)  # warm-up
    for _ in range(repeats):
        for mode in ("per_minibatch", "cached"):
            dt, finals[mode] = one(mode == "cached")
            times[mode].append(dt)
    same = all(torch.equal(finals["cached"][k], finals["per_minibatch"][k]) for k in finals["cached"])

    from torch.profiler import ProfilerActivity, profile

    restore()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        model.train()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    top = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)[:8]
    model.env.close()

    def us(s: list[float]) -> float:
        return round(1e6 * statistics.median(s) / rows, 2)

    return {
        "rows_per_update": rows,
        "minibatches_per_update": model.n_epochs * (rows // model.batch_size),
        "update_us_per_step": {"cached": us(times["cached"]), "per_minibatch": us(times["per_minibatch"])},
        "update_s": {k: [round(x, 4) for x in v] for k, v in times.items()},
        "ratio_cached_to_per_minibatch": round(statistics.median(times["cached"]) / statistics.median(times["per_minibatch"]), 3),
        "same_update": same,
        "op_share_cached_update": {e.key: round(e.self_cpu_time_total / total, 3) for e in top},
        "op_calls_cached_update": {e.key: e.count for e in top},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: need at least 1")
    record.save("update_cost", measure(args.repeats, args.seed), args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
