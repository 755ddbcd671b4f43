"""The demonstration-set format: round trips, hashes, replays, views and helpers (real JSBSim)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcpo.config import GridParams, make_grid
from gcpo.demos import dataset as ds_mod
from gcpo.demos.collect import collect
from gcpo.demos.dataset import ARRAY_NAMES, DemoSet, control_smoothness, goal_key
from gcpo.demos.rollout import Episode, make_env, replay_actions
from gcpo.envs.encoding import N_FEATURES

ENV_KW = {"goal_space": "easy", "reward_type": "NMR", "max_episode_steps": 400}
GRID = GridParams(v=(180.0, 220.0, 40.0), mu=(-10.0, 10.0, 10.0), chi=(-20.0, 20.0, 40.0))  # 12 easy goals


def _collect(seed: int = 0, grid: GridParams = GRID) -> DemoSet:
    eps, _ = collect(make_grid(grid), ("pid", "classic"), env_kwargs=ENV_KW, seed=seed, n_workers=1, chunk_size=5,
                     progress=False)  # fmt: skip
    return DemoSet.from_episodes(eps, source="pid", iteration=0, meta={"test": True})


@pytest.fixture(scope="module")
def demos() -> DemoSet:
    return _collect()


# ---------------------------------------------------------------------------- smoothness
def test_control_smoothness_constant_is_zero_and_sinusoid_matches_formula():
    assert control_smoothness(np.full((50, 4), 0.3)) == pytest.approx(0.0, abs=1e-12)
    t, fs, f0 = 200, 10.0, 1.0
    x = np.sin(2 * np.pi * f0 * np.arange(t) / fs)
    n = t // 2 + 1  # rfft bins; the sinusoid (amplitude 1) sits on bin f0 * t / fs, at f0 (gcpo.quality)
    expected = 2.0 / (n * fs) * 1.0 * f0
    assert control_smoothness(x, fs) == pytest.approx(expected, rel=1e-6)
    # faster changes score higher; channels are averaged
    fast = np.sin(2 * np.pi * 3.0 * np.arange(t) / fs)
    assert control_smoothness(fast, fs) > control_smoothness(x, fs)
    both = np.stack([x, fast], axis=1)
    assert control_smoothness(both, fs) == pytest.approx((control_smoothness(x, fs) + control_smoothness(fast, fs)) / 2)
    assert control_smoothness(np.zeros((1, 4))) == 0.0


# ---------------------------------------------------------------------------- format
def test_collected_set_is_consistent(demos):
    s = demos.summary()
    assert s["goals_tried"] == 12 and demos.tried_goal.shape == (12, 3)
    assert s["successes"] == demos.n_trajectories >= 10  # the classic PID flies ~99 % of easy goals
    assert demos.success.all() and (demos.source == 0).all() and (demos.iteration == 0).all()
    assert demos.obs_observation.shape == (int(np.sum(demos.length + 1)), 8)
    assert demos.actions.shape == (int(np.sum(demos.length)), 4)
    assert s["coverage_pct"] == pytest.approx(100.0 * demos.n_trajectories / 12)
    assert s["length_mean"] == pytest.approx(demos.length.mean())
    assert s["smoothness_mean"] > 0.0
    with pytest.raises(ValueError):
        demos.actions[0, 0] = 1.0  # read-only


def test_save_load_round_trip_is_bit_identical(demos, tmp_path):
    p = demos.save(tmp_path / "d0")
    assert sorted(x.name for x in p.iterdir()) == ["demos.npz", "meta.json"]
    back = DemoSet.load(p)
    for name in ARRAY_NAMES:
        a, b = getattr(demos, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
    assert back.content_hash() == demos.content_hash()
    assert back.meta == {"test": True}
    meta = json.loads((p / "meta.json").read_text())
    assert meta["content_hash"] == demos.content_hash() and meta["format"] == "gcpo-demoset"
    # plain numpy reads it, without pickles
    with np.load(p / "demos.npz", allow_pickle=False) as z:
        assert list(z.files) == list(ARRAY_NAMES)
    # the same set always has the same bytes (no zip timestamps), so DVC sees no change
    q = back.save(tmp_path / "again")
    assert (p / "demos.npz").read_bytes() == (q / "demos.npz").read_bytes()
    assert (p / "meta.json").read_bytes() == (q / "meta.json").read_bytes()
    # overwriting an existing set
    demos.subset([0]).save(p)
    assert DemoSet.load(p).n_trajectories == 1


def test_hash_is_stable_across_collections_and_sensitive_to_content(demos):
    again = _collect(seed=0)
    assert again.content_hash() == demos.content_hash()
    other = _collect(grid=GridParams(v=(180.0, 220.0, 40.0), mu=(-10.0, 10.0, 10.0), chi=(-20.0, 20.0, 20.0)))
    assert other.content_hash() != demos.content_hash()
    assert demos.subset(range(demos.n_trajectories - 1)).content_hash() != demos.content_hash()
    assert demos.with_meta(note="x").content_hash() == demos.content_hash()  # meta is not content


def test_every_demonstration_replays_exactly_and_succeeds(demos):
    env = make_env(ENV_KW)
    for i in range(demos.n_trajectories):
        e = replay_actions(env, demos.goal[i], demos.acts(i), seed=12345 + i)
        assert e.success and e.length == demos.length[i], i
        o = demos.obs(i)
        assert np.array_equal(e.observation, o["observation"])
        assert np.array_equal(e.achieved_goal, o["achieved_goal"])
        assert np.array_equal(e.desired_goal, o["desired_goal"])
        assert np.allclose(o["desired_goal"], demos.goal[i], atol=1e-4)


def test_failed_save_leaves_nothing_that_looks_complete(demos, tmp_path, monkeypatch):
    target = tmp_path / "d0"

    def broken(path, arrays, **kw):
        with open(path, "wb") as fh:
            fh.write(b"PK half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(ds_mod, "write_npz", broken)
    with pytest.raises(OSError):
        demos.save(target)
    assert not target.exists() and list(tmp_path.iterdir()) == []
    # an existing set survives a failed overwrite
    monkeypatch.undo()
    demos.save(target)
    monkeypatch.setattr(ds_mod, "write_npz", broken)
    with pytest.raises(OSError):
        demos.subset([0]).save(target)
    assert DemoSet.load(target).content_hash() == demos.content_hash()
    assert [p.name for p in tmp_path.iterdir()] == ["d0"]


def test_load_refuses_incomplete_or_altered_sets(demos, tmp_path):
    p = demos.save(tmp_path / "d0")
    meta = json.loads((p / "meta.json").read_text())
    meta["content_hash"] = "0" * 64
    (p / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="content_hash"):
        DemoSet.load(p)
    (p / "meta.json").unlink()
    with pytest.raises(FileNotFoundError):
        DemoSet.load(p)


# ---------------------------------------------------------------------------- views and helpers
def test_imitation_views(demos):
    trajs = demos.to_trajectories()
    assert len(trajs) == demos.n_trajectories
    for i, t in enumerate(trajs):
        assert t.obs.shape == (demos.length[i] + 1, N_FEATURES) and t.obs.dtype == np.float32
        assert t.acts.shape == (demos.length[i], 4) and t.terminal
        assert np.array_equal(t.acts, demos.acts(i))
    tr = demos.to_transitions()
    assert len(tr) == int(demos.length.sum()) and tr.obs.shape[1] == N_FEATURES
    assert int(tr.dones.sum()) == demos.n_trajectories


def test_subset_and_fraction_are_reproducible(demos):
    sub = demos.subset([2, 0])
    assert sub.n_trajectories == 2 and np.array_equal(sub.acts(0), demos.acts(2))
    assert np.array_equal(sub.tried_goal, demos.tried_goal)  # the tried record is kept
    a = demos.fraction(0.5, 7)
    b = demos.fraction(0.5, np.random.default_rng(7))
    assert a.n_trajectories == round(0.5 * demos.n_trajectories)
    assert a.content_hash() == b.content_hash()
    assert demos.fraction(1.0, 0).content_hash() == demos.content_hash()
    assert demos.fraction(1e-6, 0).n_trajectories == 1
    with pytest.raises(ValueError):
        demos.fraction(0.0, 0)


def _shortened(demos: DemoSet, i: int, k: int) -> Episode:
    e = demos.episode(i)
    return Episode(index=0, seed=0, goal=e.goal, success=True, length=k, reason="success",
                   observation=e.observation[: k + 1], achieved_goal=e.achieved_goal[: k + 1],
                   desired_goal=e.desired_goal[: k + 1], actions=e.actions[:k])  # fmt: skip


def test_merge_replaces_longer_adds_missing_keeps_shorter(demos):
    order = np.argsort(-demos.length)
    long_i, other_i = int(order[0]), int(order[1])
    shorter = _shortened(demos, long_i, int(demos.length[long_i]) - 3)
    longer_goal = demos.episode(other_i)  # same length: not an improvement
    new_goal = Episode(**{**shorter.__dict__, "goal": np.array([150.0, 5.0, 25.0])})
    failed = Episode(**{**shorter.__dict__, "goal": np.array([250.0, 5.0, 25.0]), "success": False,
                        "reason": "timeout", "length": 400})  # fmt: skip
    other = DemoSet.from_episodes([shorter, longer_goal, new_goal, failed], source="policy", iteration=1)
    merged, counts = demos.merge(other)
    assert counts == {"added": 1, "replaced": 1, "kept": 1}
    assert merged.n_trajectories == demos.n_trajectories + 1
    where = merged.by_goal()
    j = where[goal_key(demos.goal[long_i])]
    assert merged.length[j] == demos.length[long_i] - 3 and merged.source[j] == 2 and merged.iteration[j] == 1
    assert merged.length[where[goal_key(demos.goal[other_i])]] == demos.length[other_i]
    assert goal_key([150.0, 5.0, 25.0]) in where and goal_key([250.0, 5.0, 25.0]) not in where
    # the tried record: every goal once, success = has a demonstration, with its length
    keys = [goal_key(g) for g in merged.tried_goal]
    assert len(keys) == len(set(keys)) == 12 + 2
    for k, s, ln in zip(keys, merged.tried_success, merged.tried_length):
        assert s == (k in where)
        if s:
            assert ln == merged.length[where[k]]
    assert merged.summary()["by_source"] == {"pid": demos.n_trajectories - 1, "mirror": 0, "policy": 2}


# ---------------------------------------------------------------------------- what BC uses
def test_bc_selection_filters_by_goal_then_fraction_then_count(demos):
    from gcpo.config import BCParams, GoalFilterParams
    from gcpo.pipeline.bc import select_demos

    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert select_demos(demos, BCParams(), rng).content_hash() == demos.content_hash()
    assert rng.bit_generator.state == state  # the defaults draw no random number (the old bytes)

    chi = BCParams(goals=GoalFilterParams(chi=(20.0, 20.0)))
    kept = select_demos(demos, chi, np.random.default_rng(0))
    assert 0 < kept.n_trajectories < demos.n_trajectories
    assert np.all(kept.goal[:, 2] == 20.0)
    assert kept.n_trajectories == int(np.sum(demos.goal[:, 2] == 20.0))
    box = BCParams(goals=GoalFilterParams(v=(190.0, 230.0), mu=(-10.0, 0.0)))
    kept = select_demos(demos, box, np.random.default_rng(0))
    assert np.all((kept.goal[:, 0] >= 190) & (kept.goal[:, 0] <= 230) & (kept.goal[:, 1] <= 0))

    n = demos.n_trajectories
    three = BCParams(count=3)
    a, b = (select_demos(demos, three, np.random.default_rng(s)) for s in (1, 1))
    assert a.n_trajectories == 3 and a.content_hash() == b.content_hash()  # reproducible from the seed
    keys = {tuple(g) for g in demos.goal.tolist()}
    assert {tuple(g) for g in a.goal.tolist()} <= keys
    # order of the steps: the fraction first, then the count among what it kept
    half = BCParams(fraction=0.5, count=2)
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    both = select_demos(demos, half, r1)
    frac = demos.fraction(0.5, r2)
    assert both.n_trajectories == 2
    assert {tuple(g) for g in both.goal.tolist()} <= {tuple(g) for g in frac.goal.tolist()}
    assert BCParams(count=n).count == n and select_demos(demos, BCParams(count=n), rng).n_trajectories == n
