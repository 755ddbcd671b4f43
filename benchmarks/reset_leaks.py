"""Open file descriptors and resident memory over many resets in one process.

The FlyCraft reference leaks two descriptors per reset. Prints JSON with the growth (also written
to ``benchmarks/results/reset_leaks.json`` with the machine, ``record.py``).

    python benchmarks/reset_leaks.py [--resets 10000]
"""

from __future__ import annotations

import argparse
import os
import time

import record


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def measure(resets: int, steps_per_episode: int = 2) -> dict:
    from gcpo.envs import VelocityVectorControlEnv

    env = VelocityVectorControlEnv("hard", "NMR")
    env.reset(seed=0)
    for _ in range(50):  # let allocators settle
        env.reset()
    fd0, rss0 = open_fds(), rss_mib()
    t0 = time.perf_counter()
    trim = env.trim_action
    for _ in range(resets):
        env.reset()
        for _ in range(steps_per_episode):
            env.step(trim)
    dt = time.perf_counter() - t0
    fd1, rss1 = open_fds(), rss_mib()
    return {
        "resets": resets,
        "fd_before": fd0,
        "fd_after": fd1,
        "fd_growth": fd1 - fd0,
        "rss_mib_before": round(rss0, 2),
        "rss_mib_after": round(rss1, 2),
        "rss_growth_mib": round(rss1 - rss0, 2),
        "reset_ms": round(dt / resets * 1000, 3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resets", type=int, default=10_000)
    record.add_arguments(ap)
    args = ap.parse_args(argv)
    record.save("reset_leaks", measure(args.resets), args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
