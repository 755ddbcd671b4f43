import json

import numpy as np
import pytest

from gcpo.envs import VelocityVectorControlEnv, encode_observation
from gcpo.rl.evaluation import control_smoothness, evaluate_policy_on_goals, summarize

from .conftest import SPACE


@pytest.fixture(scope="module")
def goals():
    return np.random.default_rng(5).uniform(SPACE[0], SPACE[1], size=(10, 3))


def test_control_smoothness_constant_is_zero_and_grows_with_frequency():
    t = np.arange(200) / 10.0
    assert control_smoothness(np.full((200, 4), 0.37)) == 0.0
    slow = np.sin(2 * np.pi * 0.5 * t)
    fast = np.sin(2 * np.pi * 4.0 * t)
    s_slow, s_fast = control_smoothness(slow), control_smoothness(fast)
    assert 0 < s_slow < s_fast
    # a sine of amplitude A on a bin f: I_s = 2 / (n fs) * A * f, n = T // 2 + 1 bins
    n = 200 // 2 + 1
    assert s_fast == pytest.approx(2 / (n * 10.0) * 1.0 * 4.0, rel=1e-9)
    assert control_smoothness(2 * fast) == pytest.approx(2 * s_fast)
    # alternating +-1 (the Nyquist frequency) is the roughest: 1 / n
    assert control_smoothness(np.resize([1.0, -1.0], 200)) == pytest.approx(1 / n)
    # channels are averaged
    both = np.stack([slow, fast], axis=1)
    assert control_smoothness(both) == pytest.approx((s_slow + s_fast) / 2)


def test_evaluation_pins_goals_and_is_deterministic(bc_policy, env_kwargs, goals):
    r1 = evaluate_policy_on_goals(bc_policy, goals, env_kwargs=env_kwargs, n_envs=3, record_actions=True)
    r2 = evaluate_policy_on_goals(bc_policy, goals, env_kwargs=env_kwargs, n_envs=3, record_actions=True)
    r3 = evaluate_policy_on_goals(bc_policy, goals, env_kwargs=env_kwargs, n_envs=4)
    np.testing.assert_array_equal(r1.goals, goals)
    for f in ("success_nmr", "success_mr", "length_nmr", "length_mr", "achieved_nmr", "final_distance_nmr"):
        np.testing.assert_array_equal(getattr(r1, f), getattr(r2, f))
    for a, b in zip(r1.actions, r2.actions):
        np.testing.assert_array_equal(a, b)
    # another batch layout: the same outcomes, up to float round-off of the batched forward
    for f in ("success_nmr", "success_mr", "length_nmr", "length_mr"):
        np.testing.assert_array_equal(getattr(r1, f), getattr(r3, f))
    np.testing.assert_allclose(r1.achieved_nmr, r3.achieved_nmr, atol=1e-3)
    assert r1.success.mean() >= 0.8  # BC of a controller that flies all of these
    # MR succeeds no later than NMR
    assert np.all(r1.success_mr >= r1.success_nmr)
    assert np.all(r1.length_mr[r1.success_nmr] <= r1.length_nmr[r1.success_nmr] - (r1.n_r - 1))
    assert [len(a) for a in r1.actions] == r1.length.tolist()
    assert np.all(r1.actions_nmr[0] <= bc_policy.action_space.high)
    # successful NMR episodes end within delta of the desired goal
    from gcpo.envs import goal_distance

    ok = r1.success_nmr
    assert np.all(goal_distance(r1.achieved_nmr[ok], goals[ok]) < r1.delta)


def test_evaluation_matches_a_manual_rollout_in_both_reward_types(bc_policy, env_kwargs, goals):
    mr_kwargs = {**env_kwargs, "reward_type": "MR"}
    res = evaluate_policy_on_goals(bc_policy, goals[:3], env_kwargs=mr_kwargs, n_envs=2)
    assert res.reward_type == "MR"
    np.testing.assert_array_equal(res.success, res.success_mr)
    for kw, length, reason in ((mr_kwargs, res.length_mr, res.reason_mr), (env_kwargs, res.length_nmr, res.reason_nmr)):
        env = VelocityVectorControlEnv(**kw)
        for i, g in enumerate(goals[:3]):
            obs, _ = env.reset(options={"goal": g})
            while True:
                act, _ = bc_policy.predict(encode_observation(obs), deterministic=True)
                obs, _, term, trunc, info = env.step(act)
                if term or trunc:
                    break
            assert info["steps"] == length[i] and info["termination_reason"] == reason[i]


def test_summarize_is_json_able(bc_policy, env_kwargs, goals):
    res = evaluate_policy_on_goals(bc_policy, goals[:4], env_kwargs=env_kwargs, record_actions=True)
    s = summarize(res)
    json.dumps(s, allow_nan=False)
    assert s["n_goals"] == 4 and s["success_rate_nmr"] == float(res.success_nmr.mean())
    assert s["success_rate_mr"] >= s["success_rate_nmr"]
    assert s["smoothness_mean"] is not None and s["smoothness_mean"] > 0
    assert sum(s["termination_reasons"].values()) == 4
    assert summarize(evaluate_policy_on_goals(bc_policy, goals[:2], env_kwargs=env_kwargs))["smoothness_mean"] is None


def test_stochastic_evaluation_is_seeded(bc_policy, env_kwargs, goals):
    kw = dict(env_kwargs=env_kwargs, deterministic=False, record_actions=True)
    a = evaluate_policy_on_goals(bc_policy, goals[:3], seed=1, **kw)
    b = evaluate_policy_on_goals(bc_policy, goals[:3], seed=1, **kw)
    c = evaluate_policy_on_goals(bc_policy, goals[:3], seed=2, **kw)
    np.testing.assert_array_equal(a.actions[0], b.actions[0])
    assert not np.array_equal(a.actions[0][:5], c.actions[0][:5])


def test_goal_outside_the_space_is_rejected(bc_policy, env_kwargs):
    with pytest.raises(ValueError, match="outside"):
        evaluate_policy_on_goals(bc_policy, np.array([[300.0, 0.0, 0.0]]), env_kwargs=env_kwargs)


@pytest.mark.parametrize("name", ["classic", "energy"])
def test_a_demonstrator_flies_each_goal_as_its_demonstration_rollout(name):
    """Controllers: one PID per evaluation env, reset at each of its episodes; every goal's
    episode (outcome, length and the applied actions, bit for bit) is the one
    gcpo.demos.rollout.run_episode flies, whatever the number of envs."""
    from functools import partial

    from gcpo.demos.rollout import make_controller, make_env, run_episode
    from gcpo.envs import get_goal_space
    from gcpo.rl.evaluation import Controllers

    goals = get_goal_space("hard").sample(np.random.default_rng(3), 10)
    kw = {"goal_space": "hard", "max_episode_steps": 400, "reward_type": "NMR"}
    actor = Controllers(make=partial(make_controller, ("pid", name)))
    res = evaluate_policy_on_goals(actor, goals, env_kwargs=kw, n_envs=3, record_actions=True)
    env = make_env(kw)
    episodes = [run_episode(env, make_controller(("pid", name)), g, seed=0) for g in goals]
    assert [e.success for e in episodes] == res.success_nmr.tolist()
    assert [e.length for e in episodes] == res.length_nmr.tolist()
    for e, a in zip(episodes, res.actions_nmr):
        assert np.array_equal(e.actions, a)
    assert res.success_nmr.any()  # some goals succeed (the energy PID nearly all), so lengths were compared on both
    alone = evaluate_policy_on_goals(actor, goals, env_kwargs=kw, n_envs=1)
    assert np.array_equal(alone.length_nmr, res.length_nmr) and np.array_equal(alone.success_nmr, res.success_nmr)


def test_results_of_parts_join_in_order_and_refuse_mixed_evaluations(bc_policy, env_kwargs, goals):
    from gcpo.rl.evaluation import concat_results

    whole = evaluate_policy_on_goals(bc_policy, goals, env_kwargs=env_kwargs, n_envs=3, record_actions=True)
    parts = [evaluate_policy_on_goals(bc_policy, g, env_kwargs=env_kwargs, n_envs=3, record_actions=True)
             for g in (goals[:2], goals[2:])]  # fmt: skip
    joined = concat_results(parts)
    for f in ("goals", "success_nmr", "length_mr", "achieved_mr", "final_distance_nmr", "reason_nmr"):
        assert np.array_equal(np.asarray(getattr(joined, f)), np.asarray(getattr(whole, f))), f
    assert all(np.array_equal(a, b) for a, b in zip(joined.actions_nmr, whole.actions_nmr))
    mr = evaluate_policy_on_goals(bc_policy, goals[:1], env_kwargs={**env_kwargs, "reward_type": "MR"}, n_envs=1)
    with pytest.raises(ValueError, match="different reward types"):
        concat_results([parts[0], mr])
    with pytest.raises(ValueError, match="no evaluation results"):
        concat_results([])
