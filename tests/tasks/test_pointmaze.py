"""PointMaze (Gymnasium-Robotics' large maze on MuJoCo, 45 goal cells): the env under MR and NMR,
its path-judged reward for relabelled goals, and the shortest-path + PD demonstrator."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")

from gcpo.tasks.path import PATH_KEY  # noqa: E402
from gcpo.tasks.pointmaze import (  # noqa: E402
    GOAL_CELLS,
    MAZE_MAP,
    N_FEATURES,
    START_CELL,
    MazeDemonstrator,
    PointMazeGoalEnv,
    cell_xy,
    encode_observation,
    nmr_success,
    shortest_path,
    xy_cell,
)

SPREAD = GOAL_CELLS[::6]  # 8 cells over the whole maze, near and far from the start


@pytest.fixture(scope="module")
def envs():
    made = {rt: PointMazeGoalEnv(reward_type=rt) for rt in ("MR", "NMR")}
    yield made
    for env in made.values():
        env.close()


def test_the_maze_has_45_goal_cells():
    free = [(i, j) for i, row in enumerate(MAZE_MAP) for j, c in enumerate(row) if c != 1]
    assert len(free) == 46 and len(GOAL_CELLS) == 45 and START_CELL not in GOAL_CELLS
    for cell in GOAL_CELLS:
        assert xy_cell(cell_xy(cell)) == cell
        path = shortest_path(START_CELL, cell)
        assert path[0] == START_CELL and path[-1] == cell
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(path, path[1:]))


@pytest.mark.parametrize("reward_type", ["MR", "NMR"])
def test_demonstrator_reaches_goals_across_the_maze(envs, fly, reward_type):
    env = envs[reward_type]
    demo = MazeDemonstrator(env)
    for k, cell in enumerate(SPREAD):
        rows, rewards, infos, term, _ = fly(env, demo, k, {"goal_cell": cell})
        assert term and infos[-1]["is_success"] and rewards[-1] == 1.0, cell
        assert set(rewards[:-1]) <= {0.0}
        assert np.all(np.abs(rows[0]["desired_goal"] - cell_xy(cell)) <= 0.25 + 1e-9)  # the env's noise
        if reward_type == "NMR":
            assert infos[-1]["phase"] == 2


def test_staying_at_the_goal_fails_the_nmr(envs, fly):
    env = envs["NMR"]
    stay = MazeDemonstrator(env, leave_and_return=False)
    rows, rewards, infos, term, trunc = fly(env, stay, 0, {"goal_cell": (1, 3)})
    assert trunc and not term and set(rewards) == {0.0}
    assert infos[-1]["phase"] == 1 and infos[-1]["distance"] <= 0.45  # there, but never away and back
    ag = np.array([o["achieved_goal"] for o in rows[1:]])
    g = np.array([o["desired_goal"] for o in rows[1:]])
    assert (envs["MR"].compute_reward(ag, g, infos[1:]) == 1.0).any()


def test_compute_reward_matches_the_steps_and_relabels_by_the_path(envs, fly):
    env = envs["NMR"]
    rows, rewards, infos, _, _ = fly(env, MazeDemonstrator(env), 3, {"goal_cell": (3, 10)})
    ag = np.array([o["achieved_goal"] for o in rows[1:]])
    g = np.array([o["desired_goal"] for o in rows[1:]])
    np.testing.assert_array_equal(env.compute_reward(ag, g, infos[1:]), np.array(rewards))
    for t in range(1, len(rows), 7):
        path = infos[t][PATH_KEY].rows()
        assert len(path) == t + 1
        assert nmr_success(path, g[t - 1], env.away_distance) == (rewards[t - 1] == 1.0)
    # relabelled with a point the ball passed once on its way: never left and came back there
    passed = ag[len(ag) // 4].astype(np.float64)
    assert env.compute_reward(ag[-1], passed, infos[-1]) == 0.0
    # the pure rule: near, then away, then near again
    goal = np.zeros(2)
    near, away = np.array([0.1, 0.0]), np.array([1.2, 0.0])
    assert nmr_success(np.array([near, away, near]), goal, 1.0)
    assert not nmr_success(np.array([away, near, near]), goal, 1.0)
    assert not nmr_success(np.array([near, near, away]), goal, 1.0)


def test_same_seed_same_bytes(assert_same_bytes):
    actions = np.random.default_rng(0).uniform(-1, 1, size=(200, 2))
    assert_same_bytes(lambda: PointMazeGoalEnv(reward_type="NMR"), seeds=(4, 5), actions=actions)


def test_goal_source_pinned_goal_and_encoding(envs):
    env = envs["MR"]
    env.set_goal_source(lambda rng: np.array([1.5, -0.5]))
    try:
        obs, _ = env.reset(seed=0)
        np.testing.assert_array_equal(obs["desired_goal"], [1.5, -0.5])
    finally:
        env.set_goal_source(None)
    obs, _ = env.reset(seed=0, options={"goal": np.array([-2.5, 1.5])})
    np.testing.assert_array_equal(obs["desired_goal"], [-2.5, 1.5])
    f = encode_observation(obs)
    assert f.shape == (N_FEATURES,) and f.dtype == np.float32
    np.testing.assert_allclose(f[6:], (obs["desired_goal"] - obs["achieved_goal"]) / 5.0, rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"reward_type": "sparse"}, "reward_type='sparse'; allowed: one of"),
        ({"max_episode_steps": 2}, "max_episode_steps=2; allowed: an integer >= 3"),
        ({"away_distance": 0.3}, r"away_distance=0.3; allowed: a number in \(0.45, 4\]"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PointMazeGoalEnv(**kwargs)


def test_bad_use(envs, fly):
    env = envs["MR"]
    with pytest.raises(ValueError, match=r"goal_cell=\(0, 0\); allowed: one of the 45 goal cells"):
        env.reset(seed=0, options={"goal_cell": (0, 0)})
    with pytest.raises(ValueError, match=r"goal_cell=\(1, 1\)"):
        env.reset(seed=0, options={"goal_cell": START_CELL})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action=.*allowed: 2 finite numbers"):
        env.step(np.array([0.0, np.inf]))
    with pytest.raises(ValueError, match="has no 'achieved_path' entry"):
        envs["NMR"].compute_reward(np.zeros(2), np.zeros(2), {"is_success": False})
