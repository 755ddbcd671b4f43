"""Reach (panda-gym's PandaReach-v3 on PyBullet, 0.01 m success radius): the env under MR and NMR,
its path-judged reward for relabelled goals, and the proportional-control demonstrator."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("panda_gym")

from gcpo.tasks.path import PATH_KEY  # noqa: E402
from gcpo.tasks.reach import (  # noqa: E402
    GOAL_HIGH,
    GOAL_LOW,
    N_FEATURES,
    ReachDemonstrator,
    ReachGoalEnv,
    encode_observation,
    nmr_success,
    waypoint,
)


@pytest.fixture(scope="module")
def envs():
    made = {rt: ReachGoalEnv(reward_type=rt) for rt in ("MR", "NMR")}
    yield made
    for env in made.values():
        env.close()


@pytest.mark.parametrize("reward_type", ["MR", "NMR"])
def test_demonstrator_succeeds_on_every_goal(envs, fly, reward_type):
    env = envs[reward_type]
    demo = ReachDemonstrator(env)
    lengths = []
    for seed in range(8):
        rows, rewards, infos, term, _ = fly(env, demo, seed)
        assert term and infos[-1]["is_success"] and rewards[-1] == 0.0
        assert all(r == -1.0 for r in rewards[:-1])
        assert np.all(rows[0]["desired_goal"] >= GOAL_LOW - 1e-6) and np.all(rows[0]["desired_goal"] <= GOAL_HIGH + 1e-6)
        assert infos[-1]["distance"] < 0.01
        lengths.append(len(rewards))
    # the NMR path goes through the waypoint 0.1 m above the goal: longer than the straight one
    assert 3 <= min(lengths) and max(lengths) <= env.max_episode_steps


def test_straight_flight_fails_the_nmr(envs, fly):
    """The MR demonstrator (straight to the goal) reaches the goal without its waypoint: under NMR
    that is no success, so the episode runs to its cap; judged by MR, the same path succeeds."""
    env = envs["NMR"]
    straight = ReachDemonstrator(env, via_waypoint=False)
    rows, rewards, infos, term, trunc = fly(env, straight, seed=3)
    assert trunc and not term and not any(i["is_success"] for i in infos)
    assert len(rewards) == env.max_episode_steps and set(rewards) == {-1.0}
    assert min(i["distance"] for i in infos) < 0.01  # it was at the goal
    mr = envs["MR"]
    ag = np.array([o["achieved_goal"] for o in rows[1:]])
    g = np.array([o["desired_goal"] for o in rows[1:]])
    assert (mr.compute_reward(ag, g, infos[1:]) == 0.0).any()
    # relabelled with where it ended, the path still lacks that goal's waypoint
    final = ag[-1].astype(np.float64)
    assert env.compute_reward(final, final, infos[-1]) == -1.0
    assert mr.compute_reward(final, final, infos[-1]) == 0.0


def test_compute_reward_matches_the_steps_and_relabels_by_the_path(envs, fly):
    env = envs["NMR"]
    rows, rewards, infos, _, _ = fly(env, ReachDemonstrator(env), seed=5)
    ag = np.array([o["achieved_goal"] for o in rows[1:]])
    g = np.array([o["desired_goal"] for o in rows[1:]])
    np.testing.assert_array_equal(env.compute_reward(ag, g, infos[1:]), np.array(rewards))
    for t in range(1, len(rows)):  # one row at a time, and the pure function on the path so far
        assert env.compute_reward(ag[t - 1], g[t - 1], infos[t]) == rewards[t - 1]
        path = infos[t][PATH_KEY].rows()
        assert len(path) == t + 1
        np.testing.assert_allclose(path[-1], rows[t]["achieved_goal"], rtol=0, atol=1e-6)
        ok = nmr_success(path, g[t - 1], env.distance_threshold, env.waypoint_offset, env.waypoint_tolerance)
        assert ok == (rewards[t - 1] == 0.0)
    # relabelled with the last achieved goal: its waypoint is next to the goal's, which the arm came
    # down through, so the relabelled step succeeds too; 5 cm aside is too far from the end
    final = ag[-1].astype(np.float64)
    assert env.compute_reward(final, final, infos[-1]) == 0.0
    assert env.compute_reward(final, final + np.array([0.05, 0.0, 0.0]), infos[-1]) == -1.0
    w = waypoint(g[0], env.waypoint_offset)
    assert nmr_success(np.array([w, g[0]]), g[0], 0.01, env.waypoint_offset, env.waypoint_tolerance)
    assert not nmr_success(np.array([g[0], g[0]]), g[0], 0.01, env.waypoint_offset, env.waypoint_tolerance)


def test_path_views_never_see_later_steps(envs, fly):
    env = envs["MR"]
    _, _, infos, _, _ = fly(env, ReachDemonstrator(env), seed=1)
    lengths = [len(i[PATH_KEY].rows()) for i in infos]
    assert lengths == list(range(1, len(infos) + 1))
    assert infos[0][PATH_KEY].record is infos[-1][PATH_KEY].record  # one array per episode


def test_same_seed_same_bytes(assert_same_bytes):
    actions = np.random.default_rng(0).uniform(-1, 1, size=(30, 3))
    assert_same_bytes(lambda: ReachGoalEnv(reward_type="NMR"), seeds=(11, 12), actions=actions)


def test_goal_source_and_pinned_goal(envs):
    env = envs["MR"]
    env.set_goal_source(lambda rng: np.array([0.1, -0.05, 0.2]))
    try:
        obs, _ = env.reset(seed=0)
        np.testing.assert_allclose(obs["desired_goal"], [0.1, -0.05, 0.2], rtol=1e-6)
        obs, _ = env.reset(seed=0, options={"goal": np.array([0.0, 0.0, 0.1])})
        np.testing.assert_allclose(obs["desired_goal"], [0.0, 0.0, 0.1], rtol=1e-6)
    finally:
        env.set_goal_source(None)


def test_encoding():
    env_obs = {"observation": np.array([0.03, 0.0, 0.2, 0.1, 0.0, -0.1], np.float32),
               "desired_goal": np.array([0.15, -0.15, 0.3], np.float32)}
    f = encode_observation(env_obs)
    assert f.shape == (N_FEATURES,) and f.dtype == np.float32
    np.testing.assert_allclose(f[9:], (env_obs["desired_goal"] - env_obs["observation"][:3]) / 0.3, rtol=1e-5)
    batch = {k: np.stack([v, v]) for k, v in env_obs.items()}
    np.testing.assert_array_equal(encode_observation(batch), np.stack([f, f]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"reward_type": "dense"}, "reward_type='dense'; allowed: one of"),
        ({"distance_threshold": 0.0}, "distance_threshold=0.0; allowed: a number > 0"),
        ({"distance_threshold": "0.01"}, "not a number"),
        ({"max_episode_steps": 1}, "max_episode_steps=1; allowed: an integer >= 2"),
        ({"waypoint_offset": (0.0, 0.1)}, "waypoint_offset=.*allowed: 3 finite numbers"),
        ({"waypoint_tolerance": float("nan")}, "waypoint_tolerance=nan"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        ReachGoalEnv(**kwargs)


def test_bad_use(envs, fly):
    env = envs["MR"]
    with pytest.raises(ValueError, match="goal=.*allowed: 3 finite numbers"):
        env.reset(seed=0, options={"goal": np.array([0.0, 0.1])})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action=.*allowed: 3 finite numbers"):
        env.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="has no 'achieved_path' entry"):
        envs["NMR"].compute_reward(np.zeros(3), np.zeros(3), {})
    demo = ReachDemonstrator(env)
    fly(env, demo, seed=2)
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step(np.zeros(3, np.float32))
