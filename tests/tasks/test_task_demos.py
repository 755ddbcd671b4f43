"""Demonstration sets of the tasks beside the F-16: the task's demonstrator on pinned goals, stored
in the F-16 sets' format with the task's widths, reproducible, and ready for BC."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("panda_gym")
pytest.importorskip("gymnasium_robotics")

from gcpo.demos.dataset import DemoSet  # noqa: E402
from gcpo.demos.tasks import collect_task_demos  # noqa: E402
from gcpo.tasks import make_demonstrator, make_goal_env  # noqa: E402

WIDTHS = {"reach": (6, 3, 3, 12), "pointmaze": (4, 2, 2, 8)}  # observation, goal, action, policy features


@pytest.mark.parametrize("task", sorted(WIDTHS))
def test_task_demonstrations_round_trip(task, tmp_path):
    kw = {"task": task, "reward_type": "NMR"}
    env = make_goal_env(kw)
    goals = env.sample_desired_goals(np.random.default_rng(0), 5)
    ds = collect_task_demos(kw, goals, seed=0)
    s, g, a, f = WIDTHS[task]
    assert ds.n_trajectories == 5 and ds.tried_success.all()  # NMR demonstrations: every goal flown
    assert ds.obs_observation.shape[1] == s and ds.goal.shape[1] == g and ds.actions.shape[1] == a
    np.testing.assert_array_equal(ds.goal, goals)
    assert ds.meta["task"] == task and ds.meta["seed"] == 0
    ds.save(tmp_path / "set")
    back = DemoSet.load(tmp_path / "set")
    assert back.content_hash() == ds.content_hash()
    again = collect_task_demos(kw, goals, seed=0)
    assert again.content_hash() == ds.content_hash()  # same goals and seed: the same set
    tr = back.to_transitions(encode=env.encode_observation)
    assert tr.obs.shape == (int(ds.length.sum()), f) and tr.acts.shape == (int(ds.length.sum()), a)
    with pytest.raises(ValueError, match="frame_stack=2 with a task's own encoding; allowed: 1"):
        back.to_trajectories(2, encode=env.encode_observation)
    env.close()


def test_goal_widths_must_agree():
    ds = collect_task_demos({"task": "pointmaze"}, np.array([[-3.5, 3.0]]), seed=0)
    arrays = ds.arrays()
    arrays["tried_goal"] = np.zeros((1, 3))
    with pytest.raises(ValueError, match="the goal arrays differ in width"):
        DemoSet(**arrays)


def test_a_goal_inside_a_wall_is_flown_not_refused():
    """The maze demonstrator heads straight for a goal in a wall's cell (no path leads there)."""
    ds = collect_task_demos({"task": "pointmaze", "max_episode_steps": 50}, np.array([[1.5, 0.5]]), seed=0)
    assert not ds.tried_success[0] and ds.tried_length[0] == 50 and ds.n_trajectories == 0


def test_bad_inputs():
    with pytest.raises(ValueError, match="allowed: 'reach' or 'pointmaze'"):
        collect_task_demos({"goal_space": "easy"}, np.zeros((1, 3)), seed=0)
    from gcpo.envs import VelocityVectorControlEnv

    with pytest.raises(TypeError, match="no env of gcpo.tasks"):
        make_demonstrator(VelocityVectorControlEnv())
