"""Frame stacking (paper appendix F): the env's ``observation`` holds its last k states, the
encoding adds each earlier state's goal-free features, and stored demonstrations are stacked
exactly as the env stacks them (real JSBSim)."""

from __future__ import annotations

import numpy as np
import pytest

from gcpo.config import GridParams, make_grid
from gcpo.demos.collect import collect
from gcpo.demos.dataset import DemoSet
from gcpo.envs import (
    N_FEATURES,
    N_STATE_FEATURES,
    PolicyObservation,
    VelocityVectorControlEnv,
    encode_observation,
    goal_free_features,
    n_features,
    stack_states,
)

KW = {"goal_space": "easy", "reward_type": "NMR", "max_episode_steps": 60}


def _fly(env, seed: int, steps: int, goal=(210.0, 5.0, 10.0)):
    """The observations of one episode under a fixed action sequence (its first ``steps`` steps)."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed, options={"goal": np.array(goal)})
    rows = [obs]
    for _ in range(steps):
        a = env.trim_action + rng.normal(0.0, 0.05, 4).astype(np.float32)
        obs, _, term, trunc, _ = env.step(a)
        rows.append(obs)
        if term or trunc:
            break
    return rows


@pytest.mark.parametrize("k", [2, 4])
def test_stacked_observations_are_the_last_k_states_newest_first(k):
    plain = _fly(VelocityVectorControlEnv(**KW), seed=3, steps=25)
    env = VelocityVectorControlEnv(**KW, frame_stack=k)
    assert env.observation_space["observation"].shape == (8 * k,)
    for _ in range(2):  # a second episode starts its history afresh
        stacked = _fly(env, seed=3, steps=25)
        states = np.stack([o["observation"] for o in plain])
        assert np.array_equal(np.stack([o["observation"] for o in stacked]), stack_states(states, k))
        for o, p in zip(stacked, plain):
            assert env.observation_space.contains(o)
            assert np.array_equal(o["achieved_goal"], p["achieved_goal"]) and np.array_equal(o["observation"][:8], p["observation"])
    assert np.array_equal(stacked[0]["observation"], np.tile(plain[0]["observation"], k))


def test_stack_states_pads_with_the_first_state():
    s = np.arange(12, dtype=np.float32).reshape(3, 4)
    assert np.array_equal(stack_states(s, 1), s)
    assert stack_states(s, 3).tolist() == [
        [0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3],
        [4, 5, 6, 7, 0, 1, 2, 3, 0, 1, 2, 3],
        [8, 9, 10, 11, 4, 5, 6, 7, 0, 1, 2, 3],
    ]


def test_encoding_of_stacked_states_adds_each_earlier_states_goal_free_features():
    env = VelocityVectorControlEnv(**KW, frame_stack=3)
    rows = _fly(env, seed=1, steps=10)
    o = rows[-1]
    feats = encode_observation(o)
    assert feats.shape == (n_features(3),) == (N_FEATURES + 2 * N_STATE_FEATURES,) and feats.dtype == np.float32
    g = o["desired_goal"]
    one = [encode_observation({"observation": o["observation"][8 * j:8 * (j + 1)], "desired_goal": g}) for j in range(3)]
    assert np.array_equal(feats, np.concatenate([one[0], one[1][:N_STATE_FEATURES], one[2][:N_STATE_FEATURES]]))
    batch = {key: np.stack([r[key] for r in rows]) for key in ("observation", "desired_goal")}
    assert np.array_equal(encode_observation(batch), np.stack([encode_observation(r) for r in rows]))
    free = goal_free_features(o)
    assert np.array_equal(free, np.concatenate([x[:N_STATE_FEATURES] for x in one]))
    assert PolicyObservation(env).observation_space.shape == (n_features(3),)
    # one state: the features and the goal-free part are what they always were
    plain = VelocityVectorControlEnv(**KW)
    p = _fly(plain, seed=1, steps=3)[-1]
    assert np.array_equal(goal_free_features(p), encode_observation(p)[:N_STATE_FEATURES])
    assert PolicyObservation(plain).observation_space.shape == (N_FEATURES,) and n_features(1) == N_FEATURES
    with pytest.raises(ValueError, match="a multiple of 8"):
        encode_observation({"observation": np.zeros(12), "desired_goal": g})


@pytest.mark.parametrize("bad, error, says", [
    (0, ValueError, "frame_stack=0 is out of range; allowed: an integer >= 1"),
    (2.0, TypeError, "frame_stack=2.0 is not an integer"),
    ("3", TypeError, "frame_stack='3' is not an integer"),
])  # fmt: skip
def test_env_refuses_a_bad_frame_stack(bad, error, says):
    with pytest.raises(error, match=None) as e:
        VelocityVectorControlEnv(**KW, frame_stack=bad)
    assert says in str(e.value)


def test_demonstrations_are_stacked_as_the_env_stacks_them_within_each_trajectory():
    grid = GridParams(v=(190.0, 210.0, 20.0), mu=(0.0, 0.0, 10.0), chi=(-10.0, 10.0, 20.0))
    eps, _ = collect(make_grid(grid), ("pid", "classic"), env_kwargs=KW, seed=0, n_workers=1, chunk_size=4,
                     progress=False)  # fmt: skip
    demos = DemoSet.from_episodes(eps, source="pid", iteration=0)
    assert demos.n_trajectories >= 2
    k = 3
    trajs = demos.to_trajectories(frame_stack=k)
    plain = demos.to_trajectories()
    for i, (t, p) in enumerate(zip(trajs, plain)):
        obs = demos.obs(i)
        stacked = stack_states(obs["observation"], k)
        want = encode_observation({"observation": stacked, "desired_goal": obs["desired_goal"]})
        assert t.obs.shape == (len(p.obs), n_features(k)) and np.array_equal(t.obs, want)
        assert np.array_equal(t.obs[:, :N_FEATURES], p.obs) and np.array_equal(t.acts, p.acts)
        # the first step of every trajectory sees its own first state before it, not another's
        assert np.array_equal(t.obs[0, N_FEATURES:], np.tile(p.obs[0, :N_STATE_FEATURES], k - 1))
    # the env, flying the first demonstration's actions from its goal, sees the same features
    env = VelocityVectorControlEnv(**KW, frame_stack=k)
    o, _ = env.reset(seed=0, options={"goal": demos.goal[0]})  # JSBSim resets exactly: the seed plays no part
    seen = [encode_observation(o)]
    for a in demos.acts(0):
        o, *_ = env.step(a)
        seen.append(encode_observation(o))
    assert np.array_equal(np.stack(seen), trajs[0].obs)
