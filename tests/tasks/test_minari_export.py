"""A task's demonstration set exported as a Minari dataset: every demonstration replayed in its
task env (the stored observations given back), with the rewards, terminations and truncations
the set does not keep, and read back by Minari itself."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")
pytest.importorskip("panda_gym")
minari = pytest.importorskip("minari")

from gcpo.demos.dataset import DemoSet  # noqa: E402
from gcpo.demos.minari_export import export_minari, main  # noqa: E402
from gcpo.demos.tasks import collect_task_demos  # noqa: E402
from gcpo.tasks import sample_task_goals  # noqa: E402


@pytest.fixture(scope="module")
def maze_set(tmp_path_factory):
    kw = {"task": "pointmaze", "reward_type": "NMR", "max_episode_steps": 800}
    goals = sample_task_goals(kw, np.random.default_rng(3), 4)
    d = tmp_path_factory.mktemp("maze") / "d0"
    collect_task_demos(kw, goals, seed=7).save(d)
    return d


def test_the_export_reads_back_in_minari(maze_set, tmp_path, monkeypatch):
    path = export_minari(maze_set, tmp_path / "minari")
    assert path == (tmp_path / "minari" / "gcpo" / "pointmaze-nmr-v0").resolve() and path.is_dir()
    demos = DemoSet.load(maze_set)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    ds = minari.load_dataset("gcpo/pointmaze-nmr-v0")
    assert ds.total_episodes == demos.n_trajectories and ds.total_steps == int(np.sum(demos.length))
    for j, ep in enumerate(ds.iterate_episodes()):
        stored = demos.obs(j)
        for k in ("observation", "achieved_goal", "desired_goal"):
            assert np.array_equal(ep.observations[k].astype(np.float32), stored[k])
        assert np.array_equal(ep.actions, demos.acts(j))
        # the maze's NMR: no reward until the return to the goal, which ends the episode
        assert ep.rewards[-1] == 1.0 and not ep.rewards[:-1].any()
        assert ep.terminations[-1] and not ep.terminations[:-1].any() and not ep.truncations.any()
    # the same set again replaces the dataset
    export_minari(maze_set, tmp_path / "minari")
    assert minari.load_dataset("gcpo/pointmaze-nmr-v0").total_episodes == demos.n_trajectories


def test_a_set_that_does_not_replay_or_is_no_task_set_is_one_line(maze_set, tmp_path, capsys):
    demos = DemoSet.load(maze_set)
    bad = tmp_path / "bad"
    arrays = {k: np.array(getattr(demos, k)) for k in ("goal", "length", "success", "source", "iteration", "offsets",
                                                       "obs_observation", "obs_achieved_goal", "obs_desired_goal",
                                                       "actions", "tried_goal", "tried_success", "tried_length",
                                                       "tried_reason")}  # fmt: skip
    arrays["actions"][3] *= -1.0  # demonstration 0 flown otherwise: its replay leaves the stored path
    DemoSet(**arrays, meta=demos.meta).save(bad)
    assert main([str(bad), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "demonstration 0 does not replay" in err, err
    # a set whose meta names no task (as the F-16's sets)
    DemoSet(**{k: np.array(getattr(demos, k)) for k in arrays}, meta={"stage": "collect_demos"}).save(tmp_path / "f16")
    assert main([str(tmp_path / "f16"), "--out", str(tmp_path / "m")]) == 2
    assert "is no demonstration set of a task of gcpo.tasks" in capsys.readouterr().err
    assert json.loads((maze_set / "meta.json").read_text())  # the set itself untouched
