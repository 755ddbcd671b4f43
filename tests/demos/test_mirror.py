"""chi-mirror augmentation: only mirrors that still succeed when replayed are kept."""

from __future__ import annotations

import numpy as np
import pytest

from gcpo.config import GridParams, make_grid
from gcpo.demos.collect import collect
from gcpo.demos.dataset import SOURCE_CODE, DemoSet, goal_key
from gcpo.demos.mirror import mirror_actions, mirror_demos, mirror_goal, replay_mirrored
from gcpo.demos.rollout import make_env, replay_actions

ENV_KW = {"goal_space": "easy", "reward_type": "NMR", "max_episode_steps": 400}


def _demos(chi: tuple[float, float, float]) -> DemoSet:
    goals = make_grid(GridParams(v=(180.0, 220.0, 40.0), mu=(-10.0, 10.0, 10.0), chi=chi))
    eps, _ = collect(goals, ("pid", "classic"), env_kwargs=ENV_KW, seed=0, n_workers=1, chunk_size=6, progress=False)
    return DemoSet.from_episodes(eps)


@pytest.fixture(scope="module")
def right_turns() -> DemoSet:
    return _demos((10.0, 20.0, 10.0))  # 12 goals, all with chi > 0: no mirrored goal is on the grid


def test_mirror_goal_and_actions():
    assert mirror_goal(np.array([200.0, 5.0, 20.0])).tolist() == [200.0, 5.0, -20.0]
    assert np.signbit(mirror_goal(np.array([200.0, 5.0, 0.0]))[2]) == np.False_
    a = np.array([[0.1, -0.2, 0.3, 0.4]], np.float32)
    assert mirror_actions(a).tolist() == np.array([[-0.1, -0.2, -0.3, 0.4]], np.float32).tolist()
    assert np.array_equal(mirror_actions(mirror_actions(a)), a)


def test_mirror_keeps_only_replays_that_still_succeed(right_turns):
    d = right_turns
    merged, stats = mirror_demos(d, env_kwargs=ENV_KW, seed=0, n_workers=1)
    print(f"\nchi-mirror: {stats.succeeded}/{stats.candidates} mirrored demonstrations still succeed "
          f"({100 * stats.success_fraction:.0f} %); failures: {stats.failure_reasons}")  # fmt: skip
    assert stats.candidates == d.n_trajectories
    assert 0.0 < stats.success_fraction <= 1.0
    assert stats.success_fraction == pytest.approx(stats.succeeded / stats.candidates)
    assert sum(stats.failure_reasons.values()) == stats.candidates - stats.succeeded
    # every mirrored goal was missing, so every successful replay is added, and nothing else
    assert stats.added == stats.succeeded and stats.replaced == 0
    mirrored = np.flatnonzero(merged.source == SOURCE_CODE["mirror"])
    assert len(mirrored) == stats.succeeded and merged.n_trajectories == d.n_trajectories + stats.succeeded
    # the pid demonstrations are untouched
    assert DemoSet.from_episodes([merged.episode(i) for i in range(d.n_trajectories)]).content_hash() == \
        DemoSet.from_episodes([d.episode(i) for i in range(d.n_trajectories)]).content_hash()
    # each kept mirror: the stored observations are its replay at the mirrored goal, which succeeds
    env = make_env(ENV_KW)
    sources = {goal_key(mirror_goal(g)): i for i, g in enumerate(d.goal)}
    for j in mirrored:
        assert merged.goal[j][2] < 0
        src = sources[goal_key(merged.goal[j])]
        assert np.array_equal(merged.acts(j), mirror_actions(d.acts(src))[: merged.length[j]])
        e = replay_actions(env, merged.goal[j], merged.acts(j), seed=99)
        assert e.success and e.length == merged.length[j]
        assert np.array_equal(e.observation, merged.obs(j)["observation"])
        assert np.array_equal(e.desired_goal, merged.obs(j)["desired_goal"])
    # a failed mirror leaves its goal without a demonstration (and out of the tried record)
    have = merged.by_goal()
    failed = [i for i in range(d.n_trajectories) if goal_key(mirror_goal(d.goal[i])) not in have]
    assert len(failed) == stats.candidates - stats.succeeded
    assert len(merged.tried_goal) == len(d.tried_goal) + stats.succeeded and merged.tried_success.all()


def test_mirror_replaces_only_longer_demonstrations_and_is_worker_independent():
    d = _demos((-20.0, 20.0, 40.0))  # both signs: mirrors compete with the PID's own demonstrations
    merged, stats = mirror_demos(d, env_kwargs=ENV_KW, seed=0, n_workers=1)
    assert stats.added + stats.replaced + stats.not_needed == stats.succeeded
    before, after = d.by_goal(), merged.by_goal()
    assert set(before) <= set(after)
    n_shorter = 0
    for k, i in before.items():
        j = after[k]
        assert merged.length[j] <= d.length[i]
        if merged.source[j] == SOURCE_CODE["mirror"]:
            assert merged.length[j] < d.length[i]
            n_shorter += 1
    assert n_shorter == stats.replaced
    two, stats2 = mirror_demos(d, env_kwargs=ENV_KW, seed=0, n_workers=2)
    assert two.content_hash() == merged.content_hash() and stats2 == stats
    eps = replay_mirrored(d, [0, 1], env_kwargs=ENV_KW, seed=0, n_workers=1)
    assert [e.index for e in eps] == [0, 1]
