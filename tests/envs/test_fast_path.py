"""The env's per-step float path (JSBSimF16.step_values) gives what the Simulator protocol's
arrays give, bit for bit: observations, rewards, infos and the commands JSBSim receives."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from gcpo.envs import VelocityVectorControlEnv
from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
from gcpo.envs.sim import JSBSimF16


class ProtocolOnly:
    """A JSBSimF16 seen only through the Simulator protocol (``reset``, ``step``, ``trim_action``),
    with ``step`` as it was before the float path: the clipped float64 array written to the
    command nodes, the state read back as a float64 array."""

    def __init__(self) -> None:
        self.sim = JSBSimF16()
        self.commands: list[tuple[float, ...]] = []

    @property
    def trim_action(self) -> np.ndarray:
        return self.sim.trim_action

    def reset(self) -> np.ndarray:
        return self.sim.reset()

    def step(self, action: np.ndarray) -> np.ndarray:
        assert action.dtype == np.float64 and action.shape == (4,)
        self.commands.append(tuple(action.tolist()))
        for node, value in zip(self.sim._action_nodes, action):
            node.set_double_value(float(value))
        for _ in range(self.sim.substeps):
            self.sim.fdm.run()
        return self.sim.state()


def _actions(rng: np.random.Generator, t: int):
    a = rng.uniform(-1.4, 1.4, 4)
    kind = t % 5
    if kind == 0:
        return a.astype(np.float32)
    if kind == 1:
        return a  # float64
    if kind == 2:
        return a.tolist()
    if kind == 3:  # signed zeros and exact bounds
        return np.array([-0.0, 1.0, -1.0, -0.0], dtype=np.float32 if t % 2 else np.float64)
    return np.int64([1, -2, 0, 3])  # another dtype: the checked path


def _fly(env: VelocityVectorControlEnv, seed: int, steps: int) -> list:
    rng = np.random.default_rng(seed)
    out = [env.reset(seed=seed)]
    for t in range(steps):
        r = env.step(_actions(rng, t))
        out.append(r)
        if r[2] or r[3]:
            out.append(env.reset())
    return out


@pytest.mark.parametrize("reward_type", ["NMR", "MR"])
def test_float_path_equals_protocol_path(reward_type):
    fast = VelocityVectorControlEnv("hard", reward_type, max_episode_steps=150)
    assert fast._step_values is not None  # the float path is the one under test
    slow_sim = ProtocolOnly()
    slow = VelocityVectorControlEnv("hard", reward_type, max_episode_steps=150, simulator=slow_sim)
    assert slow._step_values is None
    a, b = _fly(fast, 4, 700), _fly(slow, 4, 700)
    assert pickle.dumps(a) == pickle.dumps(b)  # every array, float and info entry, bit for bit


def test_commands_are_clipped_as_numpy_clips():
    """The float path clips as np.minimum(np.maximum(a, low), high) on float64 does, signed zeros included."""
    sim = ProtocolOnly()
    env = VelocityVectorControlEnv("hard", "MR", simulator=sim)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for t in range(200):
        a = _actions(rng, t)
        want = np.minimum(np.maximum(np.asarray(a).astype(np.float64), ACTION_LOW.astype(np.float64)),
                          ACTION_HIGH.astype(np.float64))  # fmt: skip
        _, _, term, trunc, _ = env.step(a)
        got = np.array(sim.commands[-1])
        assert got.tobytes() == want.tobytes(), (a, got, want)  # signed zeros included
        if term or trunc:
            env.reset()


def test_step_values_equal_step():
    a, b = JSBSimF16(), JSBSimF16()
    a.reset()
    assert b.reset_values() == a.state().tolist()
    rng = np.random.default_rng(2)
    for _ in range(100):
        act = rng.uniform([-1, -1, -1, 0], [1, 1, 1, 1])
        assert b.step_values(*act.tolist()) == a.step(act).tolist()


def _distance_as_before(v, mu, chi, vg, mug, chig, params):
    """The env's per-step distance as it was computed before ``distance_to`` (the oracle)."""
    import math

    r = math.pi / 180.0
    cm, sm = math.cos(mu * r), math.sin(mu * r)
    cg, sg = math.cos(mug * r), math.sin(mug * r)
    u = (cm * math.cos(chi * r), cm * math.sin(chi * r), sm)
    w = (cg * math.cos(chig * r), cg * math.sin(chig * r), sg)
    cx = u[1] * w[2] - u[2] * w[1]
    cy = u[2] * w[0] - u[0] * w[2]
    cz = u[0] * w[1] - u[1] * w[0]
    dot = u[0] * w[0] + u[1] * w[1] + u[2] * w[2]
    angle = math.degrees(math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot))
    return params.w_v * abs(v - vg) / params.sigma_v + params.w_d * angle / params.sigma_d


def test_distance_to_equals_the_previous_per_step_distance():
    from gcpo.envs.goals import DistanceParams, distance_to, goal_distance_scalar

    rng = np.random.default_rng(3)
    for params in (DistanceParams(), DistanceParams(w_v=0.2, w_d=0.8, sigma_v=50.0, sigma_d=90.0)):
        for _ in range(200):
            goal = rng.uniform([100, -85, -180], [300, 85, 180]).tolist()
            d = distance_to(*goal, params)
            for x in rng.uniform([0, -90, -180], [400, 90, 180], size=(5, 3)).tolist():
                want = _distance_as_before(*x, *goal, params)
                assert d(*x) == want
                assert goal_distance_scalar(*x, *goal, params) == want
