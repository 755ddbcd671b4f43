"""Grid collection: determinism across workers and chunks, resumption after a kill, the stage."""

from __future__ import annotations

import json
import os
import runpy
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from gcpo.config import GridParams, make_grid
from gcpo.demos import collect as collect_mod
from gcpo.demos.collect import chunk_path, collect
from gcpo.demos.dataset import DemoSet

ROOT = Path(__file__).resolve().parents[2]
STAGE = ROOT / "stages" / "collect_demos.py"
ENV_KW = {"goal_space": "easy", "reward_type": "NMR", "max_episode_steps": 400}
GOALS = make_grid(GridParams(v=(180.0, 220.0, 40.0), mu=(-10.0, 10.0, 10.0), chi=(-20.0, 20.0, 40.0)))  # 12
SPEC = ("pid", "classic")


def _same(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert (x.index, x.seed, x.success, x.length, x.reason) == (y.index, y.seed, y.success, y.length, y.reason)
        assert np.array_equal(x.goal, y.goal)
        for name in ("observation", "achieved_goal", "desired_goal", "actions"):
            assert np.array_equal(getattr(x, name), getattr(y, name)), name


@pytest.fixture(scope="module")
def reference():
    return collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=3, n_workers=1, chunk_size=12, keep_failures=True,
                   progress=False).episodes  # fmt: skip


def test_results_do_not_depend_on_workers_or_chunks(reference):
    assert [e.index for e in reference] == list(range(12))
    assert sum(e.success for e in reference) >= 10
    two, stats = collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=3, n_workers=2, chunk_size=5, keep_failures=True,
                         progress=False)  # fmt: skip
    assert stats.n_workers == 2 and stats.chunks == 3
    _same(reference, two)
    three, _ = collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=3, n_workers=1, chunk_size=3, keep_failures=True,
                       progress=False)  # fmt: skip
    _same(reference, three)
    # failures keep their outcome only, unless asked
    lean, _ = collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=3, n_workers=1, chunk_size=4, progress=False)
    for e, r in zip(lean, reference):
        assert (e.success, e.length, e.reason) == (r.success, r.length, r.reason)
        assert e.has_trajectory == r.success or e.success


SLOW_CONTROLLER = '''
import time
from gcpo.demos.pid import make_demonstrator

class Slow:
    """The classic PID, slowed down so that a test can kill a collection half-way."""
    def __init__(self, delay):
        self.inner, self.delay = make_demonstrator("classic"), delay
    def reset(self, goal):
        self.inner.reset(goal)
    def act(self, obs):
        time.sleep(self.delay)
        return self.inner.act(obs)

def make(delay=0.002):
    return Slow(delay)
'''


def test_resume_after_a_real_kill_gives_the_uninterrupted_result(tmp_path, monkeypatch, reference):
    (tmp_path / "slowctl.py").write_text(SLOW_CONTROLLER)
    resume = tmp_path / "cache"
    spec = ("import", "slowctl:make", {"delay": 0.002})
    script = textwrap.dedent(
        f"""
        import numpy as np
        from gcpo.demos.collect import collect
        goals = np.array({GOALS.tolist()!r})
        collect(goals, {spec!r}, env_kwargs={ENV_KW!r}, seed=3, n_workers=1, chunk_size=2,
                resume_dir={str(resume)!r}, progress=False)
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while not list(resume.glob("*/chunk_00000.npz")):
            assert proc.poll() is None, "the collection ended before its first chunk appeared"
            assert time.monotonic() < deadline, "no chunk file after 60 s"
            time.sleep(0.005)
        proc.kill()  # SIGKILL: no cleanup, possibly mid-write
    finally:
        proc.kill()
        proc.wait()
    done = sorted(p.name for p in resume.glob("*/chunk_*.npz"))
    assert 1 <= len(done) < 6, done  # killed part-way
    (next(resume.iterdir()) / "chunk_00005.npz.tmp999").write_bytes(b"half-written")  # as a kill mid-write leaves

    monkeypatch.syspath_prepend(str(tmp_path))
    resumed, stats = collect(GOALS, spec, env_kwargs=ENV_KW, seed=3, n_workers=1, chunk_size=2, resume_dir=resume,
                             progress=False)  # fmt: skip
    assert stats.reused_chunks == len(done) and stats.flown_chunks == 6 - len(done)
    assert not list(resume.glob("*/*.tmp*"))
    # same episodes as one uninterrupted run (of the unslowed controller: the delay changes nothing)
    assert DemoSet.from_episodes(resumed).content_hash() == DemoSet.from_episodes(reference).content_hash()
    for e, r in zip(resumed, reference):
        assert (e.success, e.length, e.reason) == (r.success, r.length, r.reason)


def test_resume_reuses_finished_chunks_and_never_stale_ones(tmp_path, monkeypatch):
    resume = tmp_path / "cache"
    first, stats = collect(GOALS[:6], SPEC, env_kwargs=ENV_KW, seed=0, n_workers=1, chunk_size=2, resume_dir=resume,
                           progress=False)  # fmt: skip
    key_dir = Path(stats.directory)
    assert sorted(p.name for p in key_dir.glob("chunk_*.npz")) == [f"chunk_{i:05d}.npz" for i in range(3)]
    chunk_path(key_dir, 1).write_bytes(b"not a zip")  # a damaged chunk is flown again

    calls = []
    real = collect_mod._fly_chunk
    monkeypatch.setattr(collect_mod, "_fly_chunk", lambda task: calls.append(task[0]) or real(task))
    again, stats = collect(GOALS[:6], SPEC, env_kwargs=ENV_KW, seed=0, n_workers=1, chunk_size=2, resume_dir=resume,
                           progress=False)  # fmt: skip
    assert calls == [1] and stats.reused_chunks == 2
    _same(first, again)
    # any change of what determines the result gets its own key
    shorter = {**ENV_KW, "max_episode_steps": 300}
    changes = ({"goals": GOALS[1:7]}, {"seed": 1}, {"chunk_size": 3}, {"env_kwargs": shorter})
    for kw in changes:
        args = {"goals": GOALS[:6], "seed": 0, "chunk_size": 2, "env_kwargs": ENV_KW, **kw}
        calls.clear()
        _, stats = collect(args.pop("goals"), SPEC, n_workers=1, resume_dir=resume, progress=False, **args)
        assert stats.reused_chunks == 0 and len(calls) == stats.chunks, kw
    assert len([d for d in resume.iterdir() if d.is_dir()]) == 5


# ---------------------------------------------------------------------------- the stage
def _params(tmp_path: Path, **override) -> Path:
    section = {
        "seed": 0,
        "demonstrator": "classic",
        "goal_space": "easy",
        "reward_type": "NMR",
        "max_episode_steps": 400,
        "grid": {"v": [180, 220, 40], "mu": [-10, 10, 10], "chi": [10, 20, 10]},
        "mirror": True,
        "task_goals": 1000,
        "n_workers": 1,
        "chunk_size": 4,
    }
    for k, v in override.items():
        if k.startswith("grid."):
            section["grid"][k[5:]] = v
        else:
            section[k] = v
    p = tmp_path / "params.yaml"
    env = {"task": "vvc", "goal_space": "easy", "reward_type": "NMR", "delta": 0.058, "n_r": 10, "max_episode_steps": 400, "gamma": 0.995, "frame_stack": 1}
    compute = {"backend": "local", "address": None, "cpus_per_task": 1, "env_workers": 1}
    p.write_text(yaml.safe_dump({"env": env, "collect_demos": section, "compute": compute}))
    return p


def _argv(tmp_path: Path, params: Path) -> list[str]:
    return ["--params", str(params), "--out", str(tmp_path / "data/demos/d0"), "--metrics",
            str(tmp_path / "metrics/collect_demos.json"), "--plots", str(tmp_path / "plots/collect_demos"),
            "--cache", str(tmp_path / "data/.cache/collect_demos"), "--no-progress"]  # fmt: skip


def _stage():
    """The stage script's globals (its ``main``), read without running it as ``__main__``."""
    return SimpleNamespace(**runpy.run_path(str(STAGE)))


def test_stage_end_to_end_and_rerun(tmp_path, capsys):
    stage = _stage()
    argv = _argv(tmp_path, _params(tmp_path))
    assert stage.main(argv) == 0
    out = tmp_path / "data/demos/d0"
    demos = DemoSet.load(out)
    m = json.loads((tmp_path / "metrics/collect_demos.json").read_text())
    assert m["goals_tried"] == 12 and m["content_hash"] == demos.content_hash()
    assert m["n_trajectories"] == demos.n_trajectories == m["pid_successes"] + m["mirror_added"]
    assert 0 <= m["mirror_succeeded"] <= m["mirror_candidates"] == m["pid_successes"]
    for key in ("coverage_pct", "length_mean", "length_std", "smoothness_mean", "wall_s", "steps_per_s"):
        assert isinstance(m[key], float)
    plots = tmp_path / "plots/collect_demos"
    assert sorted(p.name for p in plots.iterdir()) == ["coverage.png", "lengths.csv", "lengths.png"]
    rows = (plots / "lengths.csv").read_text().splitlines()
    assert rows[0] == "length,count" and sum(int(r.split(",")[1]) for r in rows[1:]) == demos.n_trajectories
    assert list((tmp_path / "data/.cache/collect_demos").glob("*/chunk_*.npz"))  # outside the out
    first = (out / "demos.npz").read_bytes()
    # DVC deletes the out before a rerun: the chunks are reused and the bytes are the same
    import shutil

    shutil.rmtree(out)
    assert stage.main(argv) == 0
    m2 = json.loads((tmp_path / "metrics/collect_demos.json").read_text())
    assert m2["reused_chunks"] == 3 and (out / "demos.npz").read_bytes() == first


BAD = [
    ({"grid.v": []}, "collect_demos.grid.v", "[]"),
    ({"grid.mu": [-10, 10, 0]}, "collect_demos.grid.mu", "step 0"),
    ({"grid.chi": [-20, 20, -5]}, "collect_demos.grid.chi", "step -5"),
    ({"grid.v": [220, 180, 20]}, "collect_demos.grid.v", "min 220"),
    ({"grid.v": [100, 250, 50]}, "collect_demos.grid.v", "[100.0, 250.0, 50.0]"),
    ({"grid.v": [180, 220, 30]}, "collect_demos.grid.v", "not a whole number of steps"),
    ({"grid.chi": [-30, 60, 30]}, "collect_demos.grid.chi", "easy goal space"),
    ({"demonstrator": "fancy"}, "collect_demos.demonstrator", "'fancy'"),
    ({"chunk_size": 0}, "collect_demos.chunk_size", "0"),
    ({"n_workers": -1}, "collect_demos.n_workers", "-1"),
    ({"colour": "red"}, "collect_demos.colour", "not a known key"),
]


BAD_IDS = [f"{b[1].split('.', 1)[1]}={list(b[0].values())[0]}" for b in BAD]


@pytest.mark.parametrize("override,key,value", BAD, ids=BAD_IDS)
def test_stage_rejects_bad_params_with_one_line_and_writes_nothing(tmp_path, capsys, override, key, value):
    stage = _stage()
    params = _params(tmp_path, **override)
    assert stage.main(_argv(tmp_path, params)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert key in err[0] and value in err[0], err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_stage_cli_exit_status_on_bad_params(tmp_path):
    params = _params(tmp_path, **{"grid.v": [180, 220, 0]})
    r = subprocess.run([sys.executable, str(STAGE), *_argv(tmp_path, params)], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)  # fmt: skip
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip() == "error: collect_demos.grid.v = [180.0, 220.0, 0.0] has step 0.0; allowed: step > 0"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_policy_spec_acts_like_sb3_predict(tmp_path):
    import torch as th
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    from gcpo.envs.encoding import N_FEATURES, encode_observation
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW

    th.manual_seed(0)
    policy = ActorCriticPolicy(spaces.Box(-np.inf, np.inf, (N_FEATURES,), np.float32),
                               spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32), lr_schedule=lambda _: 1e-3,
                               net_arch=[16, 16])  # fmt: skip
    path = tmp_path / "policy.pt"
    policy.save(str(path))
    kw = {**ENV_KW, "max_episode_steps": 30}
    eps, _ = collect(GOALS[:3], ("policy", str(path)), env_kwargs=kw, seed=0, n_workers=1, keep_failures=True,
                     progress=False)  # fmt: skip
    for e in eps:
        obs = {k: getattr(e, k)[:-1] for k in ("observation", "achieved_goal", "desired_goal")}
        feats = encode_observation(obs)
        # one observation at a time, as the rollout does (a batched forward differs in the last bits)
        expected = np.stack([policy.predict(f, deterministic=True)[0] for f in feats])
        assert np.array_equal(e.actions, np.clip(expected, ACTION_LOW, ACTION_HIGH).astype(np.float32))
        assert np.allclose(e.actions, np.clip(policy.predict(feats, deterministic=True)[0], ACTION_LOW, ACTION_HIGH))
