"""The PID demonstrators (gcpo.demos.pid) on the real JSBSim F-16."""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest

from gcpo.demos import pid
from gcpo.demos.pid import (
    DEMONSTRATORS,
    ClassicGains,
    Demonstrator,
    EnergyGains,
    elevator_for_pitch_rate,
    make_demonstrator,
    throttle_for_thrust_ratio,
    thrust_ratio,
)
from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
from gcpo.envs.vvc_env import VelocityVectorControlEnv

MAX_STEPS = 1200  # the demonstrations' episode cap

CLASSIC_EASY_GOALS = [
    (150.0, -10.0, -30.0),
    (250.0, 10.0, 30.0),
    (150.0, 10.0, 30.0),
    (250.0, -10.0, -30.0),
    (200.0, 0.0, 0.0),
    (180.0, 5.0, -15.0),
    (230.0, -5.0, 20.0),
    (160.0, -8.0, 25.0),
]

ENERGY_HARD_GOALS = [
    (150.0, 70.0, 0.0),  # steep climb
    (200.0, 70.0, 90.0),  # steep climbing turn
    (250.0, -70.0, 0.0),  # steep dive
    (120.0, -70.0, -90.0),  # slow steep dive: bleed first
    (200.0, 0.0, 170.0),  # reversal
    (150.0, 0.0, -170.0),  # slow reversal the other way
    (300.0, 30.0, 60.0),  # fast climb: zoom first
    (280.0, -70.0, 170.0),  # fast dive behind
    (110.0, 85.0, -170.0),  # near-vertical climb, reversed
]


@pytest.fixture(scope="module")
def envs():
    return {space: VelocityVectorControlEnv(space, "NMR", max_episode_steps=MAX_STEPS) for space in ("easy", "hard")}


def fly(env, demo, goal):
    """One episode towards a pinned goal: (termination reason, steps, actions)."""
    goal = np.asarray(goal, dtype=np.float64)
    obs, _ = env.reset(seed=0, options={"goal": goal})
    demo.reset(goal)
    actions = []
    while True:
        a = demo.act(obs)
        actions.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            return info["termination_reason"], info["steps"], np.array(actions)


def assert_valid_actions(actions):
    assert actions.dtype == np.float32 and actions.shape[1:] == (4,)
    assert np.isfinite(actions).all()
    assert (actions >= ACTION_LOW).all() and (actions <= ACTION_HIGH).all()


@pytest.mark.parametrize("goal", CLASSIC_EASY_GOALS)
def test_classic_reaches_easy_goals(envs, goal):
    env = envs["easy"]
    demo = make_demonstrator("classic", trim_throttle=float(env.trim_action[3]))
    reason, steps, actions = fly(env, demo, goal)
    assert reason == "success", (goal, reason, steps)
    assert_valid_actions(actions)


@pytest.mark.parametrize("goal", ENERGY_HARD_GOALS)
def test_energy_reaches_hard_goals(envs, goal):
    env = envs["hard"]
    demo = make_demonstrator("energy", trim_throttle=float(env.trim_action[3]))
    reason, steps, actions = fly(env, demo, goal)
    assert reason == "success", (goal, reason, steps)
    assert steps <= 400, (goal, steps)  # decisive: within the training episode cap
    assert_valid_actions(actions)


def test_energy_zooms_and_bleeds(envs):
    """A fast climb starts with a zoom, a slow steep dive with a bleed."""
    env = envs["hard"]
    for goal, mode in [((300.0, 70.0, 0.0), "zoom"), ((110.0, -70.0, 0.0), "bleed")]:
        demo = make_demonstrator("energy")
        obs, _ = env.reset(seed=0, options={"goal": goal})
        demo.reset(np.asarray(goal))
        seen = set()
        for _ in range(50):
            obs, *_ = env.step(demo.act(obs))
            seen.add(demo.mode)
        assert mode in seen, (goal, seen)


@pytest.mark.parametrize("name", DEMONSTRATORS)
def test_deterministic_same_goal_twice(envs, name):
    env = envs["hard"]
    goal = (180.0, -40.0, 120.0)
    demo = make_demonstrator(name)
    _, _, a1 = fly(env, demo, goal)
    _, _, a2 = fly(env, demo, goal)  # the same instance, reset
    _, _, a3 = fly(env, make_demonstrator(name), goal)  # a fresh instance
    assert np.array_equal(a1, a2) and np.array_equal(a1, a3)


@pytest.mark.parametrize("name", DEMONSTRATORS)
def test_act_finite_and_in_box_on_random_observations(envs, name):
    """Any observation the env's space allows (attitudes, speeds, goals) gives a valid action."""
    space = envs["hard"].observation_space
    space.seed(123)
    demo = make_demonstrator(name)
    actions = []
    for i in range(500):
        obs = space.sample()
        if i % 50 == 0:
            demo.reset(obs["desired_goal"])
        actions.append(demo.act(obs))
    assert_valid_actions(np.array(actions))


def test_act_without_reset_uses_the_observed_goal(envs):
    env = envs["easy"]
    obs, _ = env.reset(seed=0, options={"goal": (220.0, 5.0, 10.0)})
    for name in DEMONSTRATORS:
        fresh = make_demonstrator(name)
        reset = make_demonstrator(name)
        reset.reset(obs["desired_goal"])
        assert np.array_equal(fresh.act(obs), reset.act(obs))


def test_make_demonstrator_unknown_name():
    with pytest.raises(ValueError, match="nonsense") as err:
        make_demonstrator("nonsense")
    assert "classic" in str(err.value) and "energy" in str(err.value)


def test_make_demonstrator_gains_and_protocol():
    demo = make_demonstrator("classic", dt=0.1, trim_throttle=0.4, kp_v=0.05)
    assert isinstance(demo, Demonstrator)
    assert demo.gains.kp_v == 0.05 and demo.trim_throttle == 0.4
    assert isinstance(make_demonstrator("energy", mu_zoom=-20.0), Demonstrator)
    with pytest.raises(ValueError, match="not_a_gain"):
        make_demonstrator("energy", not_a_gain=1.0)
    with pytest.raises(ValueError, match="dt"):
        make_demonstrator("classic", dt=0.0)


@pytest.mark.parametrize("cls", [ClassicGains, EnergyGains])
def test_every_gain_has_a_one_line_docstring(cls):
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    names = []
    for i, node in enumerate(body):
        if isinstance(node, ast.AnnAssign):
            names.append(node.target.id)
            doc = body[i + 1] if i + 1 < len(body) else None
            assert isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant), node.target.id
            assert isinstance(doc.value.value, str) and "\n" not in doc.value.value.strip(), node.target.id
    assert names == [f.name for f in __import__("dataclasses").fields(cls)]


def test_fcs_maps():
    assert elevator_for_pitch_rate(0.0) == 0.0
    assert elevator_for_pitch_rate(10.0) == pytest.approx(-0.92)  # clipped at the FCS limit
    assert elevator_for_pitch_rate(-30.0) == pytest.approx(pid.ELEVATOR_MAX)
    assert elevator_for_pitch_rate(1.78) == pytest.approx(-0.1, abs=0.01)
    assert throttle_for_thrust_ratio(thrust_ratio(0.37)) == pytest.approx(0.37)
    assert throttle_for_thrust_ratio(5.0) == 1.0 and throttle_for_thrust_ratio(-5.0) == 0.0
