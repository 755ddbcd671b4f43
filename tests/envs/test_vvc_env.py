"""The VVC environment on the real JSBSim F-16."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gcpo  # noqa: F401  (registers the ids)
from gcpo.envs import ENV_IDS, GOAL_SPACES, PolicyObservation, VelocityVectorControlEnv, encode_observation
from gcpo.envs.goals import goal_difficulty, goal_distance, goal_distance_scalar


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_every_registered_id(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_registered_ids_configure_space_and_reward():
    env = gym.make("gcpo/VVC-Easy-MR-v1").unwrapped
    assert env.goal_space == GOAL_SPACES["easy"] and env.reward_type == "MR"
    env = gym.make("gcpo/VVC-Hard-NMR-v1").unwrapped
    assert env.goal_space == GOAL_SPACES["hard"] and env.reward_type == "NMR" and env.n_r == 10


def test_only_the_current_version_is_registered():
    # v0 (per-reset trim, horizon-only failure penalty, no NMR relabelling) no longer exists
    spaces, rewards = ("Easy", "Medium", "Hard"), ("MR", "NMR")
    assert ENV_IDS == [f"gcpo/VVC-{s}-{r}-v1" for s in spaces for r in rewards]
    registered = {i for i in gym.registry if i.startswith("gcpo/")}
    assert registered == set(ENV_IDS)
    assert "Version history" in VelocityVectorControlEnv.__doc__


def test_goal_spaces_match_paper_table5():
    assert GOAL_SPACES["easy"].low == (150, -10, -30) and GOAL_SPACES["easy"].high == (250, 10, 30)
    assert GOAL_SPACES["hard"].low == (100, -85, -170) and GOAL_SPACES["hard"].high == (300, 85, 170)
    assert GOAL_SPACES["medium"].low == (150, -30, -60) and GOAL_SPACES["medium"].high == (250, 30, 60)


def _rollout(env, seed, n=200):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    traj = [obs["observation"].copy()]
    rewards = []
    for _ in range(n):
        a = rng.uniform(env.action_space.low, env.action_space.high)
        obs, r, term, trunc, _ = env.step(a)
        traj.append(obs["observation"].copy())
        rewards.append(r)
        if term or trunc:
            obs, _ = env.reset()
            traj.append(obs["observation"].copy())
    return np.array(traj), np.array(rewards), env.goal


def test_two_envs_same_seed_identical_trajectories():
    a = VelocityVectorControlEnv("hard", "NMR")
    b = VelocityVectorControlEnv("hard", "NMR")
    ta, ra, ga = _rollout(a, 7)
    tb, rb, gb = _rollout(b, 7)
    assert np.array_equal(ta, tb) and np.array_equal(ra, rb) and np.array_equal(ga, gb)
    # the same env reset again replays it too (exact reset, no drift)
    tc, rc, _ = _rollout(a, 7)
    assert np.array_equal(ta, tc) and np.array_equal(ra, rc)


def test_reset_twice_same_start_state():
    env = VelocityVectorControlEnv("hard", "NMR")
    o1, _ = env.reset(seed=0)
    for _ in range(50):
        env.step(env.action_space.sample())
    o2, _ = env.reset(seed=0)
    assert np.array_equal(o1["observation"], o2["observation"])
    s = o1["observation"]
    assert abs(s[3] - 200) < 1e-3 and abs(s[7] - 5000) < 1e-3 and abs(s[4]) < 1e-3 and abs(s[5]) < 1e-3


def test_trimmed_start_holds_level_flight_for_40s():
    env = VelocityVectorControlEnv("hard", "NMR", max_episode_steps=400)
    # a goal far away so that the episode cannot end early by success
    obs, _ = env.reset(seed=0, options={"goal": [300.0, 80.0, 170.0]})
    trim = env.trim_action
    h0, v0 = obs["observation"][7], obs["observation"][3]
    hs, vs = [], []
    for _ in range(400):
        obs, r, term, trunc, info = env.step(trim)
        hs.append(obs["observation"][7])
        vs.append(obs["observation"][3])
        assert not term
    assert trunc and info["termination_reason"] == "timeout"
    assert np.max(np.abs(np.array(hs) - h0)) < 50.0
    assert np.max(np.abs(np.array(vs) - v0)) < 5.0


def test_distance_matches_definition():
    a = np.array([210.0, 0.0, 0.0])
    b = np.array([200.0, 0.0, 3.0])
    # 10 m/s and 3 deg: 0.5*10/100 + 0.5*3/180
    assert goal_distance(a, b) == pytest.approx(0.05 + 0.5 * 3 / 180, rel=1e-9)
    rng = np.random.default_rng(0)
    lo, hi = GOAL_SPACES["hard"].low_array, GOAL_SPACES["hard"].high_array
    x, y = rng.uniform(lo, hi, (200, 3)), rng.uniform(lo, hi, (200, 3))
    vec = goal_distance(x, y)
    assert np.allclose(vec, [goal_distance_scalar(*p, *q) for p, q in zip(x, y)], atol=1e-12)
    # the direction angle is symmetric and wraps in chi
    assert goal_distance([200, 0, 179], [200, 0, -179]) == pytest.approx(0.5 * 2 / 180, rel=1e-6)


def test_goal_difficulty_is_eq_6_7():
    space = GOAL_SPACES["hard"]
    g = np.array([[200.0, 0.0, 0.0], [300.0, 85.0, 170.0]])
    d = goal_difficulty(g, space, alpha=(0.1, 0.1, 0.1))
    assert d[0] == pytest.approx(0.1**3)
    expect = (0.1 + 0.9 * 100 / 200) * (0.1 + 0.9 * 85 / 170) * (0.1 + 0.9 * 170 / 340)
    assert d[1] == pytest.approx(expect)


class ScriptedSim:
    """A simulator whose achieved (v, mu, chi) follows a hand-built sequence (rewards without JSBSim)."""

    def __init__(self, achieved, h=None):
        self.achieved = [np.asarray(a, float) for a in achieved]
        self.h = h
        self.i = 0

    @property
    def trim_action(self):
        return np.array([0.0, 0.0, 0.0, 0.37])

    def _state(self):
        v, mu, chi = self.achieved[min(self.i, len(self.achieved) - 1)]
        h = 5000.0 if self.h is None else self.h[min(self.i, len(self.h) - 1)]
        return np.array([0, 0, 0, v, mu, chi, 0, h], dtype=float)

    def reset(self):
        self.i = 0
        return self._state()

    def step(self, action):
        self.i += 1
        return self._state()


GOAL = [200.0, 0.0, 0.0]
NEAR = [200.0, 0.0, 0.5]  # d ~ 0.0014 < delta
FAR = [250.0, 0.0, 0.0]  # d = 0.25 > delta


def _run(reward_type, seq, **kw):
    env = VelocityVectorControlEnv("hard", reward_type, simulator=ScriptedSim([FAR] + seq), **kw)
    env.reset(seed=0, options={"goal": GOAL})
    out = []
    for _ in seq:
        _, r, term, trunc, info = env.step(env.trim_action)
        out.append((r, term, trunc, info))
        if term or trunc:
            break
    return out


def test_mr_succeeds_on_first_step_under_delta():
    out = _run("MR", [FAR, FAR, NEAR, FAR])
    assert [o[0] for o in out] == [-1.0, -1.0, 0.0]
    assert out[-1][1] and out[-1][3]["termination_reason"] == "success" and out[-1][3]["is_success"]


def test_nmr_needs_n_r_consecutive_steps_under_delta():
    # a single step under delta gives -1 and no termination
    out = _run("NMR", [FAR, NEAR, FAR, FAR], n_r=3)
    assert [o[0] for o in out] == [-1.0] * 4 and not any(o[1] for o in out)
    # two under, one out, then three under: success exactly on the third consecutive
    out = _run("NMR", [NEAR, NEAR, FAR, NEAR, NEAR, NEAR, FAR], n_r=3)
    assert [o[0] for o in out] == [-1, -1, -1, -1, -1, 0]
    assert out[-1][1] and out[-1][3]["termination_reason"] == "success"
    assert [o[3]["steps_under_delta"] for o in out] == [1, 2, 0, 1, 2, 3]


def test_timeout_is_truncation():
    out = _run("NMR", [FAR] * 5, max_episode_steps=5, n_r=3)  # n_r <= max_episode_steps
    assert out[-1][2] and not out[-1][1] and out[-1][3]["termination_reason"] == "timeout"


def test_crash_terminates_with_infinite_horizon_penalty():
    T, gamma = 20, 0.9
    env = VelocityVectorControlEnv(
        "hard", "MR", simulator=ScriptedSim([FAR] * 10, h=[5000, 3000, 100, -1]), max_episode_steps=T, gamma=gamma
    )
    env.reset(seed=0, options={"goal": GOAL})
    rs = []
    for _ in range(3):
        _, r, term, trunc, info = env.step(env.trim_action)
        rs.append(r)
    assert term and info["termination_reason"] == "crash"
    # -1 at every step for ever, discounted, whatever the step of the crash
    assert rs[-1] == pytest.approx(-1 / (1 - gamma))
    # never cheaper than flying on to the timeout with -1 per step, plus any bootstrapped value
    # V(s_T) >= -1 / (1 - gamma) that a learner adds to the truncated episode
    assert rs[-1] <= -sum(gamma**k for k in range(T - 3)) + gamma ** (T - 3) * (-1 / (1 - gamma)) + 1e-9


def test_extreme_state_terminates():
    out = _run("MR", [[450.0, 0.0, 0.0]])
    assert out[0][1] and out[0][3]["termination_reason"] == "extreme_state"


def test_compute_reward_equals_step_reward_for_mr():
    env = VelocityVectorControlEnv("easy", "MR")
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    ags, dgs, infos, rewards = [], [], [], []
    for _ in range(300):
        obs, r, term, trunc, info = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        ags.append(obs["achieved_goal"])
        dgs.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(r)
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(r)
        if term or trunc:
            obs, _ = env.reset()
    batch = env.compute_reward(np.array(ags), np.array(dgs), np.array(infos))
    assert np.allclose(batch, rewards)
    # the scripted sim gives successes too
    env = VelocityVectorControlEnv("hard", "MR", simulator=ScriptedSim([FAR, FAR, NEAR]))
    env.reset(seed=0, options={"goal": GOAL})
    for _ in range(2):
        obs, r, term, _, info = env.step(env.trim_action)
    assert term and r == 0.0 and env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == 0.0


def test_compute_reward_nmr_needs_the_step_info():
    # the NMR reward is judged on the achieved goals of the last n_r steps, which a step's info carries
    env = VelocityVectorControlEnv("easy", "NMR")
    with pytest.raises(ValueError, match="recent_achieved_goals"):
        env.compute_reward(np.zeros(3), np.zeros(3), {})


def test_pinned_goal_and_info():
    env = VelocityVectorControlEnv("easy", "NMR")
    obs, info = env.reset(seed=0, options={"goal": [160.0, 5.0, -20.0]})
    assert np.allclose(obs["desired_goal"], [160.0, 5.0, -20.0])
    assert info["distance"] == pytest.approx(goal_distance(obs["achieved_goal"], obs["desired_goal"]), rel=1e-5)
    _, _, _, _, info = env.step(env.trim_action)
    assert set(info) >= {"distance", "is_success", "termination_reason"}
    assert info["termination_reason"] is None


def test_goal_source_sets_goals():
    env = VelocityVectorControlEnv("easy", "NMR")
    env.set_goal_source(lambda rng: np.array([170.0, 1.0, 2.0]))
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs["desired_goal"], [170.0, 1.0, 2.0])


def test_policy_observation_encoding():
    env = PolicyObservation(VelocityVectorControlEnv("hard", "NMR"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert np.all(np.abs(obs) <= 3.0)
    raw = env.unwrapped._obs()
    assert np.array_equal(encode_observation(raw), obs)
    batch = {k: np.stack([v, v]) for k, v in raw.items()}
    assert encode_observation(batch).shape == (2, obs.shape[0])


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0.5], [0, np.inf, 0, 0.5], [0, 0, -np.inf, 0.5]])
def test_nan_or_inf_action_raises(bad):
    env = VelocityVectorControlEnv("easy", "MR")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array(bad))


def test_action_outside_box_is_clipped():
    a = VelocityVectorControlEnv("easy", "MR")
    b = VelocityVectorControlEnv("easy", "MR")
    a.reset(seed=0)
    b.reset(seed=0)
    oa = a.step(np.array([5.0, -3.0, 2.0, 7.0]))[0]
    ob = b.step(np.array([1.0, -1.0, 1.0, 1.0]))[0]
    assert np.array_equal(oa["observation"], ob["observation"])


def test_goal_outside_space_raises():
    env = VelocityVectorControlEnv("easy", "MR")
    with pytest.raises(ValueError, match=r"outside the easy goal space"):
        env.reset(seed=0, options={"goal": [300.0, 0.0, 0.0]})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"goal_space": "extreme"}, "unknown goal space 'extreme'"),
        ({"reward_type": "XR"}, "reward_type='XR'"),
        ({"delta": 0.0}, "delta=0.0"),
        ({"delta": -1.0}, "delta=-1.0"),
        ({"n_r": 0}, "n_r=0"),
        ({"goal_space": ((100, 0, 0), (50, 1, 1))}, "low must be <= high"),
    ],
)
def test_bad_construction_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VelocityVectorControlEnv(**kwargs)


def test_sim_diverged_ends_episode_not_process():
    env = VelocityVectorControlEnv("easy", "MR")
    obs0, _ = env.reset(seed=0)
    env.sim.set("fcs/pitch-trim-cmd-norm", math.nan)  # poisons JSBSim's state within one step
    obs, r, term, trunc, info = env.step(env.trim_action)
    for _ in range(5):
        if term:
            break
        obs, r, term, trunc, info = env.step(env.trim_action)
    assert term and info["termination_reason"] == "sim_diverged"
    assert np.all(np.isfinite(obs["observation"]))
    assert r < -1.0
    # the env recovers on reset
    obs1, _ = env.reset(seed=0)
    assert np.array_equal(obs0["observation"], obs1["observation"])


def test_single_observation_fast_path_equals_the_batched_encoding():
    from gcpo.envs.encoding import encode_observation

    rng = np.random.default_rng(0)
    n = 5000
    lo = np.array([-180, -90, -180, 30, -90, -180, -1000, 0], dtype=np.float64)
    hi = np.array([180, 90, 180, 400, 90, 180, 1000, 20000], dtype=np.float64)
    obs = {
        "observation": rng.uniform(lo, hi, size=(n, 8)).astype(np.float32),
        "desired_goal": rng.uniform([100, -85, -170], [300, 85, 170], size=(n, 3)).astype(np.float32),
    }
    batched = encode_observation(obs)
    single = np.stack([encode_observation({k: v[i] for k, v in obs.items()}) for i in range(n)])
    assert batched.dtype == single.dtype == np.float32
    assert np.array_equal(batched, single)
