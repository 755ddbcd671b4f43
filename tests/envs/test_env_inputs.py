"""The VVC env refuses bad input with a clear error, passes SB3's check_env on every registered id,
and its ``compute_reward`` equals the step reward (MR and NMR, single and batched, relabelled goals,
failure penalties)."""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import gcpo  # noqa: F401  (registers the ids)
from gcpo.envs import ENV_IDS, InitialCondition, JSBSimF16, VelocityVectorControlEnv
from gcpo.envs.goals import DistanceParams, goal_distance, goal_distance_scalar
from gcpo.envs.vvc_env import RECENT_GOALS_KEY

FAR_GOAL = [300.0, 80.0, 170.0]  # never reached by the flights below: no early success


def _assert_raises(exc, names, fn):
    """``fn()`` raises ``exc`` with a message naming each of ``names``."""
    with pytest.raises(exc) as info:
        fn()
    assert type(info.value) is exc, f"{type(info.value).__name__}: {info.value}"
    msg = str(info.value)
    for name in names:
        assert name in msg, msg
    assert "\n" not in msg
    return msg


class _NoSim:
    """Stands in for JSBSim where the test never steps (construction checks only)."""

    trim_action = np.array([0.0, 0.0, 0.0, 0.4])

    def reset(self):
        return np.array([0, 0, 0, 200.0, 0, 0, 0, 5000.0])

    def step(self, action):
        return self.reset()


# ---------------------------------------------------------------- constructor
BAD_KWARGS = [
    ({"goal_space": "extreme"}, ValueError, "goal_space"),
    ({"goal_space": "Hard"}, ValueError, "goal_space"),
    ({"goal_space": 5}, TypeError, "goal_space"),
    ({"goal_space": None}, TypeError, "goal_space"),
    ({"goal_space": ((100, 0, 0), (50, 1, 1))}, ValueError, "goal_space"),  # low > high
    ({"goal_space": ((0, 0, 0), (200, 1, 1))}, ValueError, "goal_space"),  # v_min 0
    ({"goal_space": ((100, 0), (200, 1, 1))}, ValueError, "goal_space"),
    ({"goal_space": (("100", 0, 0), (200, 1, 1))}, TypeError, "goal_space"),
    ({"goal_space": ((100, True, 0), (200, 1, 1))}, TypeError, "goal_space"),
    ({"goal_space": ((100, math.nan, 0), (200, 1, 1))}, ValueError, "goal_space"),
    ({"goal_space": {"low": [100, 0, 0]}}, ValueError, "goal_space"),
    ({"reward_type": "XR"}, ValueError, "reward_type"),
    ({"reward_type": "mr"}, ValueError, "reward_type"),
    ({"reward_type": None}, TypeError, "reward_type"),
    ({"delta": 0.0}, ValueError, "delta"),
    ({"delta": -1.0}, ValueError, "delta"),
    ({"delta": math.nan}, ValueError, "delta"),
    ({"delta": math.inf}, ValueError, "delta"),
    ({"delta": True}, TypeError, "delta"),
    ({"delta": "0.058"}, TypeError, "delta"),
    ({"delta": None}, TypeError, "delta"),
    ({"n_r": 0}, ValueError, "n_r"),
    ({"n_r": -3}, ValueError, "n_r"),
    ({"n_r": 2.5}, TypeError, "n_r"),
    ({"n_r": 10.0}, TypeError, "n_r"),
    ({"n_r": True}, TypeError, "n_r"),
    ({"n_r": "10"}, TypeError, "n_r"),
    ({"max_episode_steps": 0}, ValueError, "max_episode_steps"),
    ({"max_episode_steps": True}, TypeError, "max_episode_steps"),  # was T_max 1
    ({"max_episode_steps": 400.0}, TypeError, "max_episode_steps"),
    ({"max_episode_steps": None}, TypeError, "max_episode_steps"),
    ({"n_r": 20, "max_episode_steps": 10}, ValueError, "n_r"),  # NMR success impossible
    ({"gamma": 0.0}, ValueError, "gamma"),
    ({"gamma": 1.0}, ValueError, "gamma"),
    ({"gamma": -0.5}, ValueError, "gamma"),
    ({"gamma": math.nan}, ValueError, "gamma"),
    ({"gamma": True}, TypeError, "gamma"),
    ({"gamma": "0.99"}, TypeError, "gamma"),
    ({"distance": (0.5, 0.5, 100.0, 180.0)}, TypeError, "distance"),
    ({"distance": DistanceParams(sigma_v=0.0)}, ValueError, "distance.sigma_v"),
    ({"distance": DistanceParams(sigma_d=-1.0)}, ValueError, "distance.sigma_d"),
    ({"distance": DistanceParams(w_v=-0.5)}, ValueError, "distance.w_v"),
    ({"distance": DistanceParams(w_d=math.inf)}, ValueError, "distance.w_d"),
    ({"distance": DistanceParams(w_v=0.0, w_d=0.0)}, ValueError, "distance"),
    ({"distance": DistanceParams(sigma_v="100")}, TypeError, "distance.sigma_v"),
    ({"simulator": object()}, TypeError, "simulator"),
    ({"simulator": "jsbsim"}, TypeError, "simulator"),
]



def _id(kwargs: dict) -> str:
    """the case's kwargs as its test id, the same in every process (pytest-xdist workers collect
    the same ids): an object's repr holds its address, so that case is named by its type"""
    return repr({k: v if type(v) is not object else "object()" for k, v in kwargs.items()})


@pytest.mark.parametrize("kwargs, exc, name", BAD_KWARGS, ids=[_id(k) for k, _, _ in BAD_KWARGS])
def test_bad_constructor_argument_raises(kwargs, exc, name):
    msg = _assert_raises(exc, [name, "allowed"], lambda: VelocityVectorControlEnv(**kwargs))
    (key, value), *others = kwargs.items()
    if not others and not isinstance(value, DistanceParams):
        assert f"{key}={value!r}" in msg, msg  # the value is shown


def test_valid_constructor_arguments_still_accepted():
    sim = _NoSim()
    for kwargs in (
        {"goal_space": "easy", "reward_type": "MR"},
        {"goal_space": ((150, -10, -30), (250, 10, 30))},
        {"goal_space": np.array([[150, -10, -30], [250, 10, 30]])},
        {"goal_space": {"low": [150, -10, -30], "high": [250, 10, 30], "name": "mine"}},
        {"delta": 1, "n_r": np.int64(3), "max_episode_steps": np.int32(3), "gamma": np.float32(0.9)},
        {"reward_type": "MR", "n_r": 20, "max_episode_steps": 10},  # MR ignores n_r
        {"distance": DistanceParams(w_v=1.0, w_d=0.0)},
    ):
        env = VelocityVectorControlEnv(simulator=sim, **kwargs)
        env.reset(seed=0)


# ---------------------------------------------------------------- step
@pytest.fixture(scope="module")
def stepping_env():
    env = VelocityVectorControlEnv("easy", "NMR", max_episode_steps=400)
    env.reset(seed=0, options={"goal": [250.0, 10.0, 30.0]})
    return env


BAD_ACTIONS = [
    (np.zeros((2, 2)), ValueError),
    (np.zeros((1, 4)), ValueError),
    (np.zeros((4, 1)), ValueError),
    (np.zeros(3), ValueError),
    (np.zeros(5), ValueError),
    ([0.0, 0.0, 0.0], ValueError),
    ([[0.0, 0.0, 0.0, 0.5]], ValueError),
    ([], ValueError),
    (0.5, ValueError),
    ([[0.0, 0.0], [0.0], 0.0, 0.5], ValueError),  # ragged
    ([0.0, np.nan, 0.0, 0.5], ValueError),
    (np.array([0.0, 0.0, np.inf, 0.5], dtype=np.float32), ValueError),
    ([0.0, 0.0, 0.0, -np.inf], ValueError),
    (["0", "0", "0", "0.5"], TypeError),
    (np.array(["0", "0", "0", "0.5"]), TypeError),
    ("0.5", TypeError),
    ([b"0", b"0", b"0", b"0"], TypeError),
    ([1j, 0.0, 0.0, 0.5], TypeError),
    (np.array([0, 0, 0, 0.5 + 0.1j]), TypeError),
    ([True, False, False, True], TypeError),
    (np.ones(4, dtype=bool), TypeError),
    ([True, 0.0, 0.0, 0.5], TypeError),
    ((0.0, np.False_, 0.0, 0.5), TypeError),
    ([0.0, None, 0.0, 0.5], TypeError),
    (None, TypeError),
    ({"aileron": 0.0}, TypeError),
    (np.array([0, 0, 0, "x"], dtype=object), TypeError),
]


@pytest.mark.parametrize("action, exc", BAD_ACTIONS, ids=[f"{i}-{a!r}"[:60] for i, (a, _) in enumerate(BAD_ACTIONS)])
def test_bad_action_raises_and_leaves_the_env_usable(stepping_env, action, exc):
    env = stepping_env
    _, _, _, _, before = env.step(env.trim_action)
    _assert_raises(exc, ["action", "allowed"], lambda: env.step(action))
    obs, _, term, trunc, after = env.step(env.trim_action)
    assert after["steps"] == before["steps"] + 1  # the refused action did not step the sim
    if term or trunc:
        env.reset()


def test_valid_action_forms_are_equivalent():
    """float32, float64, int, float16, big-endian arrays, lists and tuples of the same numbers fly
    the same step; values outside the box are clipped."""
    env = VelocityVectorControlEnv("easy", "MR")
    values = [0.25, -0.5, 0.0, 0.5]
    forms = [
        np.array(values, np.float64),
        np.array(values, np.float32),
        np.array(values, np.float16),
        np.array(values, ">f8"),
        list(values),
        tuple(values),
        [np.float32(x) for x in values],
        np.array(values, dtype=object),
    ]
    ref = None
    for a in forms:
        env.reset(seed=0)
        obs = env.step(a)[0]
        got = {k: v.tobytes() for k, v in obs.items()}
        ref = ref or got
        assert got == ref, a
    clipped = []
    for a in ([5, -3, 2, 7], np.array([5.0, -3.0, 2.0, 7.0], np.float32), [1.0, -1.0, 1.0, 1.0], [10**30, -1, 1, 1]):
        env.reset(seed=0)
        clipped.append(env.step(a)[0]["observation"].tobytes())
    assert len(set(clipped)) == 1


def test_step_before_reset_after_end_and_after_close():
    env = VelocityVectorControlEnv("easy", "NMR", n_r=1, max_episode_steps=1)
    _assert_raises(RuntimeError, ["reset()"], lambda: env.step(env.trim_action))
    env.reset(seed=0, options={"goal": [250.0, 10.0, 30.0]})
    _, _, term, trunc, _ = env.step(env.trim_action)
    assert trunc and not term
    _assert_raises(RuntimeError, ["finished", "reset()"], lambda: env.step(env.trim_action))
    env.reset()
    env.step(env.trim_action)
    env.reset()
    env.close()
    env.close()  # idempotent
    _assert_raises(RuntimeError, ["closed"], lambda: env.step(env.trim_action))
    _assert_raises(RuntimeError, ["closed"], lambda: env.reset(seed=0))


# ---------------------------------------------------------------- reset
BAD_GOALS = [
    (np.array([[200.0], [0.0], [0.0]]), ValueError),  # (3, 1)
    ([[200.0], [0.0], [0.0]], ValueError),
    (np.array([[200.0, 0.0, 0.0]]), ValueError),  # (1, 3)
    ([200.0, 0.0], ValueError),
    ([200.0, 0.0, 0.0, 0.0], ValueError),
    ([], ValueError),
    (200.0, ValueError),
    ([[200.0, 0.0], [0.0]], ValueError),  # ragged
    ([np.nan, 0.0, 0.0], ValueError),
    ([200.0, np.inf, 0.0], ValueError),
    ([300.0, 0.0, 0.0], ValueError),  # outside the easy space
    ([200.0, 0.0, -31.0], ValueError),
    (["200", "0", "0"], TypeError),
    ("abc", TypeError),
    ([200.0 + 0j, 0.0, 0.0], TypeError),
    ([True, 0.0, 0.0], TypeError),
    (np.array([1, 0, 0], dtype=bool), TypeError),
    ([200.0, None, 0.0], TypeError),
    ({"v": 200.0}, TypeError),
]


@pytest.fixture(scope="module")
def easy_env():
    return VelocityVectorControlEnv("easy", "MR")


@pytest.mark.parametrize("goal, exc", BAD_GOALS, ids=[f"{i}-{g!r}"[:60] for i, (g, _) in enumerate(BAD_GOALS)])
def test_bad_goal_raises(easy_env, goal, exc):
    _assert_raises(exc, ["options['goal']", "allowed"], lambda: easy_env.reset(seed=0, options={"goal": goal}))
    easy_env.reset(seed=0, options={"goal": [200.0, 0.0, 0.0]})  # still usable


def test_goal_outside_the_space_names_the_space(easy_env):
    msg = _assert_raises(ValueError, ["options['goal']", "outside the easy goal space", "300"],
                         lambda: easy_env.reset(options={"goal": [300.0, 0.0, 0.0]}))  # fmt: skip
    assert "low=[150.0, -10.0, -30.0]" in msg


BAD_RESETS = [
    ({"seed": -1}, ValueError, "seed"),
    ({"seed": 1.5}, TypeError, "seed"),
    ({"seed": True}, TypeError, "seed"),
    ({"seed": "0"}, TypeError, "seed"),
    ({"options": [("goal", [200.0, 0.0, 0.0])]}, TypeError, "options"),
    ({"options": "goal"}, TypeError, "options"),
    ({"options": {"goal": [200.0, 0.0, 0.0], "speed": 1}}, ValueError, "options"),
]


@pytest.mark.parametrize("kwargs, exc, name", BAD_RESETS, ids=[repr(k) for k, _, _ in BAD_RESETS])
def test_bad_reset_argument_raises(easy_env, kwargs, exc, name):
    _assert_raises(exc, [name, "allowed"], lambda: easy_env.reset(**kwargs))


def test_bad_goal_source_raises(easy_env):
    _assert_raises(TypeError, ["source", "allowed"], lambda: easy_env.set_goal_source([200.0, 0.0, 0.0]))
    easy_env.set_goal_source(lambda rng: np.array([[200.0, 0.0, 0.0]]))
    try:
        _assert_raises(ValueError, ["goal source", "(1, 3)", "allowed"], lambda: easy_env.reset(seed=0))
    finally:
        easy_env.set_goal_source(None)
    easy_env.reset(seed=np.int64(3))  # numpy integers are seeds too


# ---------------------------------------------------------------- trajectories for compute_reward
def _low_flight(reward_type: str):
    """Three episodes from 300 m: a goal reached (success), random commands, a nose-down dive with a
    far goal (crash: failure penalty). Returns the env and every step's record."""
    env = VelocityVectorControlEnv(
        "hard", reward_type, max_episode_steps=150, simulator=JSBSimF16(initial=InitialCondition(altitude_m=300.0))
    )
    rng = np.random.default_rng(0)
    trim = env.trim_action
    steps = []
    for ep, goal in enumerate(([212.0, 1.0, 3.0], None, FAR_GOAL)):
        obs, _ = env.reset(seed=0 if ep == 0 else None, options=None if goal is None else {"goal": goal})
        for _ in range(150):
            if ep == 0:
                a = trim + np.array([0, 0, 0, 0.4]) + rng.normal(0, 0.02, 4)
            elif ep == 1:
                a = rng.uniform(env.action_space.low, env.action_space.high)
            else:
                a = trim + np.array([0, 1.0, 0, 0])
            obs, r, term, trunc, info = env.step(a.astype(np.float32))
            steps.append((obs, r, term, trunc, info))
            if term or trunc:
                break
    return env, steps


@pytest.fixture(scope="module", params=["MR", "NMR"])
def low_flight(request):
    return _low_flight(request.param)


def test_the_flights_cover_success_plain_steps_and_a_crash(low_flight):
    _, steps = low_flight
    reasons = [s[4]["termination_reason"] for s in steps if s[2] or s[3]]
    assert reasons[0] == "success" and reasons[-1] == "crash"
    rewards = {s[1] for s in steps}
    assert 0.0 in rewards and -1.0 in rewards and min(rewards) < -100


def test_compute_reward_equals_step_reward(low_flight):
    env, steps = low_flight
    ags = np.array([s[0]["achieved_goal"] for s in steps])
    dgs = np.array([s[0]["desired_goal"] for s in steps])
    infos = [s[4] for s in steps]
    rewards = np.array([s[1] for s in steps])
    for (obs, r, _, _, info) in steps:
        got = env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert type(got) is float and got == r
    # batched, the way SB3's HerReplayBuffer and check_env pass it (an object array of dicts) and as a list
    for batch in (np.array(infos), infos, tuple(infos)):
        got = env.compute_reward(ags, dgs, batch)
        assert got.shape == rewards.shape and got.dtype == np.float64
        assert np.array_equal(got, rewards)
    # a (n, 1) batch keeps its shape; one info for a batch of goals applies to each
    assert np.array_equal(env.compute_reward(ags[:, None], dgs[:, None], np.array(infos)[:, None]), rewards[:, None])
    last = steps[-1]
    assert np.array_equal(env.compute_reward(ags[-5:], dgs[-5:], last[4]), np.full(5, last[1]))


def test_failure_penalty_is_kept_for_relabelled_goals(low_flight):
    env, steps = low_flight
    obs, r, term, _, info = steps[-1]
    assert term and info["termination_reason"] == "crash" and info["failure_penalty"] < -100
    assert r == -1.0 + info["failure_penalty"]
    # the crash step's own achieved goal as the goal: met (the last n_r steps of the dive are within
    # delta of it), and the step's failure penalty still applies (see the class doc)
    ag = obs["achieved_goal"]
    assert env.compute_reward(ag, ag, info) == info["failure_penalty"]


def test_nmr_info_carries_the_last_n_r_achieved_goals():
    env, steps = _low_flight("NMR")
    prev = None
    for obs, _, _, _, info in steps:
        rows = env.recent_achieved_goals(info)
        assert rows.shape == (env.n_r, 3) and not rows.flags.writeable
        assert np.array_equal(rows[-1].astype(np.float32), obs["achieved_goal"])  # in bounds here
        if prev is not None and info["steps"] > 1:
            assert np.array_equal(rows[:-1], prev[1:], equal_nan=True)  # the window moves by one step
        k = min(info["steps"], env.n_r)
        assert np.isnan(rows[: env.n_r - k]).all() and np.isfinite(rows[env.n_r - k :]).all()
        prev = rows
    info = steps[-1][4]
    # immutable bytes: shared by deepcopy (SB3's DummyVecEnv, HerReplayBuffer), tiny to pickle
    assert type(info[RECENT_GOALS_KEY]) is bytes and copy.deepcopy(info)[RECENT_GOALS_KEY] is info[RECENT_GOALS_KEY]
    assert len(pickle.dumps(info[RECENT_GOALS_KEY])) < 24 * env.n_r + 16


@pytest.mark.parametrize("reward_type", ["MR", "NMR"])
def test_compute_reward_relabels_exactly(reward_type):
    """Relabelling with a goal g' gives the reward the env pays when it flies the same actions with g'
    pinned (the flight does not depend on the goal), step by step until that episode ends."""
    env = VelocityVectorControlEnv("hard", reward_type, max_episode_steps=200)
    rng = np.random.default_rng(5)
    trim = env.trim_action.astype(np.float64)
    bias = np.array([0.1, -0.05, 0.0, 0.1])
    actions = [(trim + bias + rng.normal(0, 0.03, 4)).astype(np.float32) for _ in range(200)]
    env.reset(seed=1, options={"goal": FAR_GOAL})
    flown = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        assert r == -1.0 and not term
        flown.append((obs["achieved_goal"], info))
    relabel = flown[120][0].astype(np.float64)  # HER's "future" goal for the steps before 120
    assert env.goal_space.contains(relabel)
    env.reset(seed=1, options={"goal": relabel})
    replayed = []
    for a in actions:
        _, r, term, trunc, _ = env.step(a)
        replayed.append(r)
        if term or trunc:
            break
    assert term and replayed[-1] == 0.0 and replayed.count(-1.0) > 50
    n = len(replayed)
    for (ag, info), r in zip(flown, replayed):
        assert env.compute_reward(ag, relabel, info) == r
        assert env.compute_reward(ag, relabel.astype(np.float32), info) == r  # as HER passes it
    got = env.compute_reward(np.array([f[0] for f in flown[:n]]), relabel, np.array([f[1] for f in flown[:n]]))
    assert np.array_equal(got, replayed)
    if reward_type == "NMR":  # steps under delta before the success: the look-back mattered
        under = [goal_distance(ag, relabel) < env.delta for ag, _ in flown[: n - 1]]
        assert sum(under) >= env.n_r - 1


def test_nmr_compute_reward_on_a_diverged_step():
    env = VelocityVectorControlEnv("easy", "NMR")
    env.reset(seed=0)
    ag_before = None
    for _ in range(3):
        obs, *_ = env.step(env.trim_action)
        ag_before = obs["achieved_goal"]
    env.sim.set("fcs/pitch-trim-cmd-norm", math.nan)  # poisons JSBSim's state within a step
    for _ in range(5):
        obs, r, term, trunc, info = env.step(env.trim_action)
        if term:
            break
    assert info["termination_reason"] == "sim_diverged"
    assert np.isnan(env.recent_achieved_goals(info)[-1]).all()  # this step is not judged
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == r
    # not even a goal on the last finite state can make a diverged step a success
    assert env.compute_reward(ag_before, obs["achieved_goal"], info) == r


def test_her_replay_buffer_relabels_nmr():
    from stable_baselines3.common.vec_env import DummyVecEnv
    from stable_baselines3.her import HerReplayBuffer

    venv = DummyVecEnv([lambda: VelocityVectorControlEnv("hard", "NMR", n_r=3, max_episode_steps=40)])
    env = venv.envs[0]
    venv.seed(0)
    obs = venv.reset()
    buffers = {
        copy_info: HerReplayBuffer(
            200, env.observation_space, env.action_space, env=venv, copy_info_dict=copy_info, n_sampled_goal=4
        )
        for copy_info in (True, False)
    }
    trim = env.trim_action
    for _ in range(90):
        action = trim[None] + np.float32(0.02) * np.ones((1, 4), np.float32)
        next_obs, reward, done, infos = venv.step(action)
        for buf in buffers.values():
            buf.add(obs, next_obs, action, reward, done, infos)
        obs = next_obs
    samples = buffers[True].sample(64)
    rewards = samples.rewards.numpy().ravel()
    assert set(np.unique(rewards)) <= {0.0, -1.0} and (rewards == 0.0).any()
    # SB3's default passes empty infos: the NMR reward cannot be judged without the step infos
    _assert_raises(ValueError, ["recent_achieved_goals", "copy_info_dict=True"], lambda: buffers[False].sample(64))


# ---------------------------------------------------------------- compute_reward: bad input
@pytest.fixture(scope="module", params=["MR", "NMR"])
def few_steps(request):
    env = VelocityVectorControlEnv("easy", request.param, n_r=3)
    env.reset(seed=0)
    out = [env.step(env.trim_action) for _ in range(5)]
    ags = np.array([o[0]["achieved_goal"] for o in out])
    dgs = np.array([o[0]["desired_goal"] for o in out])
    return env, ags, dgs, [o[4] for o in out]


def _bad_compute_reward_cases(env, ags, dgs, infos):
    other_nmr = dict(infos[0], **{RECENT_GOALS_KEY: b"\0" * 24 * 7})
    cases = [
        ("shorter info batch", lambda: env.compute_reward(ags, dgs, infos[:4]), ValueError, ["info", "4", "5"]),
        ("longer info batch", lambda: env.compute_reward(ags, dgs, infos + infos[:1]), ValueError, ["info", "6", "5"]),
        ("array info batch", lambda: env.compute_reward(ags, dgs, np.array(infos[:3])), ValueError, ["info", "3"]),
        ("infos for one goal", lambda: env.compute_reward(ags[0], dgs[0], infos[:2]), ValueError, ["info", "2"]),
        ("non-dict infos", lambda: env.compute_reward(ags, dgs, [1, 2, 3, 4, 5]), TypeError, ["info", "int"]),
        ("info a string", lambda: env.compute_reward(ags[0], dgs[0], "info"), TypeError, ["info", "str"]),
        ("bad penalty", lambda: env.compute_reward(ags[0], dgs[0], dict(infos[0], failure_penalty="-1")),
         TypeError, ["failure_penalty"]),  # fmt: skip
        ("achieved shape", lambda: env.compute_reward(ags[:, :2], dgs, infos), ValueError, ["achieved_goal", "(5, 2)"]),
        ("achieved scalar", lambda: env.compute_reward(1.0, dgs[0], infos[0]), ValueError, ["achieved_goal"]),
        ("desired strings", lambda: env.compute_reward(ags[0], ["a", "b", "c"], infos[0]), TypeError, ["desired_goal"]),
        ("desired complex", lambda: env.compute_reward(ags[0], dgs[0] + 1j, infos[0]), TypeError, ["desired_goal"]),
        ("desired nan", lambda: env.compute_reward(ags[0], [np.nan, 0, 0], infos[0]), ValueError, ["desired_goal"]),
        ("no broadcast", lambda: env.compute_reward(ags, dgs[:4], infos), ValueError,
         ["achieved_goal", "desired_goal"]),  # fmt: skip
    ]
    if env.reward_type == "NMR":
        cases += [
            ("nmr info None", lambda: env.compute_reward(ags[0], dgs[0], None), TypeError, ["info", "allowed"]),
            ("nmr reset info", lambda: env.compute_reward(ags[0], dgs[0], {"distance": 0.1}), ValueError,
             ["info", RECENT_GOALS_KEY]),  # fmt: skip
            ("nmr other n_r", lambda: env.compute_reward(ags[0], dgs[0], other_nmr), ValueError,
             [RECENT_GOALS_KEY, "n_r=3"]),  # fmt: skip
            ("nmr one bad in batch", lambda: env.compute_reward(ags[:2], dgs[:2], [infos[0], {}]), ValueError,
             ["info[1]", RECENT_GOALS_KEY]),  # fmt: skip
        ]
    return cases


_CASE_NAMES = [
    "shorter info batch", "longer info batch", "array info batch", "infos for one goal", "non-dict infos",
    "info a string", "bad penalty", "achieved shape", "achieved scalar", "desired strings", "desired complex",
    "desired nan", "no broadcast", "nmr info None", "nmr reset info", "nmr other n_r", "nmr one bad in batch",
]  # fmt: skip


@pytest.mark.parametrize("case", _CASE_NAMES)
def test_bad_compute_reward_input_raises(few_steps, case):
    env, ags, dgs, infos = few_steps
    cases = {c[0]: c[1:] for c in _bad_compute_reward_cases(env, ags, dgs, infos)}
    if case not in cases:
        pytest.skip(f"{case}: NMR only")
    fn, exc, names = cases[case]
    _assert_raises(exc, names, fn)


def test_mr_compute_reward_accepts_no_info(few_steps):
    env, ags, dgs, infos = few_steps
    if env.reward_type != "MR":
        pytest.skip("MR only")
    assert np.array_equal(env.compute_reward(ags, dgs, None), env.compute_reward(ags, dgs, infos))


# ---------------------------------------------------------------- SB3's check_env
@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("wrapped", [False, True], ids=["unwrapped", "gym.make"])
def test_sb3_check_env_passes(env_id, wrapped):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # by design: the throttle command lies in [0, 1] (see the class doc), not [-1, 1]
        warnings.filterwarnings("ignore", message="We recommend you to use a symmetric and normalized Box action space")
        if wrapped:  # gymnasium 0.29's notice on SB3 reading env.compute_reward through the wrappers
            warnings.filterwarnings("ignore", message=r".*env\.compute_reward to get variables from other wrappers")
        sb3_check_env(env if wrapped else env.unwrapped, warn=True)
    env.close()


# ---------------------------------------------------------------- valid input: unchanged streams
def test_action_forms_give_identical_streams_and_consistent_rewards():
    """float32 arrays (SB3), float64 arrays and lists of the same values fly byte-identical episodes,
    and every step's reward, flags and info agree with the distance to the goal."""
    kinds = ("float32", "float64", "list")
    envs = {k: VelocityVectorControlEnv("easy", "NMR", n_r=3, max_episode_steps=60) for k in kinds}
    rng = np.random.default_rng(11)
    for k, env in envs.items():
        env.reset(seed=4)
    ended = 0
    for t in range(600):
        a32 = (envs["float32"].trim_action + rng.normal(0, 0.15, 4)).astype(np.float32)
        outs = {
            "float32": envs["float32"].step(a32),
            "float64": envs["float64"].step(a32.astype(np.float64)),
            "list": envs["list"].step(a32.tolist()),
        }
        obs, r, term, trunc, info = outs["float32"]
        for k in kinds[1:]:
            o2, r2, term2, trunc2, info2 = outs[k]
            assert all(o2[key].tobytes() == obs[key].tobytes() for key in obs)
            assert (r2, term2, trunc2) == (r, term, trunc) and info2 == info
        env = envs["float32"]
        g = env.goal
        rows = env.recent_achieved_goals(info)
        d = goal_distance_scalar(*rows[-1].tolist(), *g.tolist())
        assert info["distance"] == d
        assert info["is_success"] == (info["steps_under_delta"] >= env.n_r) == (info["termination_reason"] == "success")
        assert r == (0.0 if info["is_success"] else -1.0) + info["failure_penalty"]
        assert trunc == (info["termination_reason"] == "timeout") and (trunc or term) == (info["steps"] == 60 or term)
        if term or trunc:
            ended += 1
            for k, e in envs.items():
                e.reset()
    assert ended >= 5
