"""Helpers of the tasks' tests: fly one episode, and step two envs side by side."""

from __future__ import annotations

import numpy as np
import pytest


def _fly(env, policy, seed, options=None):
    """One episode: the observations, rewards, infos and the last step's flags."""
    obs, info = env.reset(seed=seed, options=options)
    policy.reset()
    rows, rewards, infos = [obs], [], [info]
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        rows.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            return rows, rewards, infos, term, trunc


def _assert_same_bytes(a, b, seeds, actions):
    """Two envs reset with the same seeds and stepped with the same actions give the same bytes."""
    for seed in seeds:
        oa, _ = a.reset(seed=seed)
        ob, _ = b.reset(seed=seed)
        assert oa["desired_goal"].tobytes() == ob["desired_goal"].tobytes()
        for act in actions:
            oa, ra, ta, tra, _ = a.step(act)
            ob, rb, tb, trb, _ = b.step(act)
            for k in oa:
                assert oa[k].tobytes() == ob[k].tobytes()
            assert (ra, ta, tra) == (rb, tb, trb)
            if ta or tra:
                break


@pytest.fixture
def fly():
    return _fly


@pytest.fixture
def assert_same_bytes():
    def check(make, seeds, actions):
        a, b = make(), make()
        try:
            _assert_same_bytes(a, b, seeds, np.asarray(actions, dtype=np.float32))
        finally:
            a.close()
            b.close()

    return check
