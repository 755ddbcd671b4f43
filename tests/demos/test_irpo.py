"""IRPO refinement (gcpo.pipeline.refine, stage refine_demos) on a small easy grid, real JSBSim and learners."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcpo.config import CollectParams, EnvParams, RefineParams, load_section, make_grid
from gcpo.demos.collect import collect
from gcpo.demos.dataset import DemoSet, goal_key
from gcpo.pipeline.refine import refine_demos
from gcpo.demos.rollout import make_env, replay_actions
from gcpo.repo import tiny_params

ROOT = Path(__file__).resolve().parents[2]
GRID = {"v": [150, 250, 50], "mu": [-10, 10, 10], "chi": [-30, 30, 15]}  # 45 easy goals


def _params(grid=GRID, chunk_size=4) -> dict:
    raw = tiny_params(yaml.safe_load((ROOT / "params.yaml").read_text()))
    raw["collect_demos"]["grid"] = grid
    raw["refine_demos"]["chunk_size"] = chunk_size
    return raw


def _sections(raw):
    return (
        load_section(RefineParams, "refine_demos", params=raw),
        load_section(CollectParams, "collect_demos", params=raw),
        load_section(EnvParams, "env", params=raw),
    )


def _d0(collect_p: CollectParams) -> DemoSet:
    # the classic PID with a cap that leaves some goals unreached, so that the policy can add goals
    env_kw = {"goal_space": collect_p.goal_space, "reward_type": collect_p.reward_type, "max_episode_steps": 60}
    eps, _ = collect(make_grid(collect_p.grid), ("pid", "classic"), env_kwargs=env_kw, seed=0, n_workers=1,
                  chunk_size=8, progress=False)  # fmt: skip
    return DemoSet.from_episodes(eps, source="pid", iteration=0)


@pytest.mark.slow
def test_one_iteration_never_lengthens_never_drops_and_every_new_trajectory_replays(tmp_path):
    refine, collect_p, env = _sections(_params())
    d0 = _d0(collect_p)
    assert 0 < d0.n_trajectories < len(make_grid(collect_p.grid))
    (res,) = refine_demos(d0, refine=refine, collect_params=collect_p, env=env, work_dir=tmp_path, progress=False,
                          log=lambda s: None)  # fmt: skip
    d1 = res.demos
    before, after = d0.by_goal(), d1.by_goal()
    assert set(before) <= set(after), "a goal lost its demonstration"
    for g, i in before.items():
        assert d1.length[after[g]] <= d0.length[i], g
    new = [i for i in range(d1.n_trajectories) if d1.iteration[i] == 1]
    m = res.metrics  # the policy's own trajectories, then the chi-mirrored ones (also iteration 1)
    assert m["replaced"] + m["added"] > 0, "the refined policy improved nothing on this grid"
    assert len(new) <= m["replaced"] + m["added"] + m["mirror_replaced"] + m["mirror_added"]
    assert m["n_trajectories"] == d1.n_trajectories == len(before) + m["added"] + m["mirror_added"]
    rollout_env = make_env({"goal_space": collect_p.goal_space, "reward_type": collect_p.reward_type,
                            "max_episode_steps": collect_p.max_episode_steps})  # fmt: skip
    for i in new:  # replay determinism: the recorded actions reproduce the recorded flight
        e = replay_actions(rollout_env, d1.goal[i], d1.acts(i), seed=777 + i)
        assert e.success and e.length == d1.length[i], i
        assert np.array_equal(e.observation, d1.obs(i)["observation"])
    # reruns reuse the finished iteration
    (again,) = refine_demos(d0, refine=refine, collect_params=collect_p, env=env, work_dir=tmp_path,
                            progress=False, log=lambda s: None)  # fmt: skip
    assert again.demos.content_hash() == d1.content_hash()


def _stage(cache: str, out: str) -> list[str]:
    return [sys.executable, str(ROOT / "stages/refine_demos.py"), "--params", "params.yaml", "--d0", "d0",
            "--out", out, "--metrics", f"{out}.json", "--plots", f"{out}_plots", "--cache", cache, "--no-progress"]  # fmt: skip


@pytest.mark.slow
def test_killed_mid_rollout_resumes_to_the_same_refined_set(tmp_path):
    raw = _params(chunk_size=3)  # 45 goals, 15 chunks
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    _, collect_p, _ = _sections(raw)
    _d0(collect_p).save(tmp_path / "d0")
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    # uninterrupted
    subprocess.run(_stage("cache_a", "ref_a"), cwd=tmp_path, env=env, check=True, capture_output=True)
    # killed once the grid rollout has written some, not all, of its chunks
    p = subprocess.Popen(_stage("cache_b", "ref_b"), cwd=tmp_path, env=env, start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    n_chunks = -(-45 // 3)
    deadline = time.time() + 600
    chunks: list[Path] = []
    while time.time() < deadline and p.poll() is None:
        chunks = list((tmp_path / "cache_b").glob("*/iter_1/rollout_chunks/*/chunk_*.npz"))
        if len(chunks) >= 3:
            break
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    assert 3 <= len(chunks) < n_chunks, f"the kill missed the rollout ({len(chunks)} chunks)"
    assert not (tmp_path / "ref_b").exists(), "a killed run must leave no output"
    rerun = subprocess.run(_stage("cache_b", "ref_b"), cwd=tmp_path, env=env, check=True,
                           capture_output=True, text=True)  # fmt: skip
    log = rerun.stdout + rerun.stderr
    assert "BC on" not in log and "KL-PPO for" not in log, "the rerun must reuse the finished learner steps"
    a, b = DemoSet.load(tmp_path / "ref_a/d1"), DemoSet.load(tmp_path / "ref_b/d1")
    assert a.content_hash() == b.content_hash()
    assert {goal_key(g) for g in a.goal} == {goal_key(g) for g in b.goal}
