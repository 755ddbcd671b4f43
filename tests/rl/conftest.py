"""Shared fixtures for tests/rl: demonstrations flown by a simple controller in the real env, and
a behaviour-cloned policy trained on them."""

from __future__ import annotations

import numpy as np
import pytest
from imitation.data.types import Transitions

from gcpo.envs import PolicyObservation, VelocityVectorControlEnv, encode_observation

# a narrow goal box around the start condition, where the controller below succeeds quickly
SPACE = ((170.0, -3.0, -5.0), (230.0, 3.0, 5.0))
ENV_KWARGS = {"goal_space": SPACE, "reward_type": "NMR"}


def fly_controller(env: VelocityVectorControlEnv, goal: np.ndarray) -> tuple[list, list, list, list, dict]:
    """Hold the trim, with a proportional throttle on the speed error and a proportional
    elevator on the flight-path-angle error. The commands are *not* clipped (the env clips)."""
    obs, _ = env.reset(options={"goal": goal})
    o, a, n, d = [], [], [], []
    while True:
        s = obs["observation"]
        act = env.trim_action.astype(np.float64)
        act[3] += 0.05 * (goal[0] - s[3])
        act[1] = -0.1 * (goal[1] - s[4])
        nobs, _, term, trunc, info = env.step(act)
        o.append(encode_observation(obs))
        a.append(act.astype(np.float32))
        n.append(encode_observation(nobs))
        d.append(term or trunc)
        obs = nobs
        if term or trunc:
            return o, a, n, d, info


def make_demos(goals: np.ndarray) -> Transitions:
    env = VelocityVectorControlEnv(**ENV_KWARGS)
    O, A, N, D = [], [], [], []
    for g in goals:
        o, a, n, d, info = fly_controller(env, g)
        assert info["termination_reason"] == "success", (g, info)
        O += o
        A += a
        N += n
        D += d
    return Transitions(
        obs=np.asarray(O), acts=np.asarray(A), infos=np.array([{}] * len(O)), next_obs=np.asarray(N), dones=np.asarray(D)
    )


@pytest.fixture(scope="session")
def env_kwargs() -> dict:
    return dict(ENV_KWARGS)


@pytest.fixture(scope="session")
def spaces():
    env = PolicyObservation(VelocityVectorControlEnv(**ENV_KWARGS))
    return env.observation_space, env.action_space


@pytest.fixture(scope="session")
def demos() -> tuple[Transitions, Transitions]:
    goals = np.random.default_rng(1).uniform(SPACE[0], SPACE[1], size=(14, 3))
    return make_demos(goals[:11]), make_demos(goals[11:])


@pytest.fixture(scope="session")
def bc_result(demos, spaces):
    from gcpo.rl.bc import train_bc

    train, val = demos
    obs_space, act_space = spaces
    return train_bc(
        transitions=train,
        val_transitions=val,
        observation_space=obs_space,
        action_space=act_space,
        rng=np.random.default_rng(0),
        batch_size=64,
        epochs=25,
        ent_weight=1e-2,
        l2_weight=0.0,
        lr=3e-3,
        seed=0,
    )


@pytest.fixture(scope="session")
def bc_policy(bc_result):
    return bc_result[0]
