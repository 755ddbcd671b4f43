"""Training envs in worker processes: the same observations, rewards, infos, goals and trained
models as the in-process vec env, for any number of workers."""

from __future__ import annotations

import io
import os
import signal
from dataclasses import replace

import numpy as np
import pytest
import torch as th

from gcpo.envs import get_goal_space
from gcpo.rl.curriculum_callback import GoalQueue
from gcpo.rl.policies import InfoCopyDummyVecEnv, base_vec_env, make_vec_env, set_goal_sources
from gcpo.rl.workers import WorkerVecEnv, blocks

SHORT = {"goal_space": "hard", "reward_type": "NMR", "max_episode_steps": 40}
"""episodes of 40 steps: many resets (and goals dealt) in a short run"""


class _UniformCurriculum:
    """A curriculum stand-in for the goal queue: uniform goals from its own generator."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def sample_goals(self, n: int) -> np.ndarray:
        return get_goal_space("hard").sample(self.rng, n)

    def record_evaluation(self, achieved_goals: np.ndarray) -> None:
        pass


def _clean(info: dict) -> dict:
    """An info without Monitor's wall-clock times, arrays as lists (comparable with ==)."""
    out = {}
    for k, v in info.items():
        if k == "episode":
            v = {kk: vv for kk, vv in v.items() if kk != "t"}
        out[k] = v.tolist() if isinstance(v, np.ndarray) else v
    return out


def _roll(n_workers: int, steps: int = 300) -> tuple[list, int, list]:
    venv = make_vec_env(env_kwargs=SHORT, n_envs=5, seed=3, reward_scale=0.01, n_workers=n_workers)
    try:
        queue = GoalQueue(curriculum=_UniformCurriculum(5), batch_size=7)
        rng = np.random.default_rng(0)
        out = [venv.reset().copy()]
        for t in range(steps):
            if t == 50:
                set_goal_sources(venv, queue)  # one shared queue: goals dealt in env order
            if t == 200:
                set_goal_sources(venv, [None, queue, None, queue, queue])  # some envs back to uniform goals
            obs, rew, done, infos = venv.step(rng.uniform(-1, 1, (5, 4)).astype(np.float32))
            out.append((obs.copy(), rew.copy(), done.copy(), [_clean(i) for i in infos]))
        return out, queue.dealt, [_clean(i) for i in base_vec_env(venv).reset_infos]
    finally:
        venv.close()


def _same(a: list, b: list) -> bool:
    if not np.array_equal(a[0], b[0]):
        return False
    return all(
        np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) and np.array_equal(x[2], y[2]) and x[3] == y[3]
        for x, y in zip(a[1:], b[1:])
    )


def test_blocks_are_consecutive_and_balanced():
    assert blocks(16, 2) == [list(range(8)), list(range(8, 16))]
    assert blocks(5, 3) == [[0, 1], [2, 3], [4]]
    assert blocks(2, 8) == [[0], [1]]  # never an empty worker
    with pytest.raises(ValueError):
        blocks(4, 0)


def test_one_worker_is_the_in_process_vec_env():
    venv = make_vec_env(env_kwargs=SHORT, n_envs=2, seed=0, n_workers=1)
    assert isinstance(venv, InfoCopyDummyVecEnv)
    venv.close()
    with pytest.raises(ValueError, match="n_workers"):
        make_vec_env(env_kwargs=SHORT, n_envs=2, seed=0, n_workers=0)


@pytest.mark.slow
def test_workers_step_exactly_like_the_in_process_vec_env():
    ref, dealt, reset_infos = _roll(1)
    assert dealt > 20 and sum(int(x[2].sum()) for x in ref[1:]) > 30  # goals dealt, episodes ended
    for n in (2, 3):
        got, got_dealt, got_reset_infos = _roll(n)
        assert got_dealt == dealt
        assert _same(ref, got), f"{n} workers differ from the in-process vec env"
        assert got_reset_infos == reset_infos


@pytest.mark.slow
def test_attributes_methods_and_a_dead_worker():
    venv = make_vec_env(env_kwargs=SHORT, n_envs=4, seed=1, n_workers=2)
    base = base_vec_env(venv)
    assert isinstance(base, WorkerVecEnv) and base.n_workers == 2
    try:
        assert venv.env_method("get_wrapper_attr", "max_episode_steps") == [40] * 4
        venv.set_attr("tag", "a")
        venv.set_attr("tag", "b", indices=[1, 3])
        assert venv.get_attr("tag") == ["a", "b", "a", "b"]
        assert venv.get_attr("tag", indices=[3, 0]) == ["b", "a"]
        venv.reset()
        goals = venv.env_method("get_wrapper_attr", "goal", indices=[0, 2])
        assert len(goals) == 2 and all(g.shape == (3,) for g in goals)
        from stable_baselines3.common.monitor import Monitor

        assert venv.env_is_wrapped(Monitor) == [True] * 4
        with pytest.raises(ValueError, match="goal sources"):
            set_goal_sources(venv, [None, None])
        os.kill(base._procs[1].pid, signal.SIGKILL)
        base._procs[1].join(timeout=10)
        with pytest.raises(RuntimeError, match="env worker 1"):
            venv.step(np.zeros((4, 4), dtype=np.float32))
    finally:
        venv.close()
    assert not base._procs[1].is_alive()


@pytest.mark.slow
def test_kl_ppo_with_the_curriculum_trains_the_same_model_with_two_workers():
    """The training stage's model and curriculum callback: the same weights, bit for bit, with
    the envs in this process or in two workers, the update on one thread or two and the rollout
    forward in the workers' blocks (the curriculum installs its goal queue at each evaluation)."""
    from gcpo.config import EnvParams, PPOParams, CurriculumParams
    from gcpo.pipeline.models import build_kl_ppo
    from gcpo.pipeline.train import make_curriculum
    from gcpo.rl import CurriculumCallback

    th.set_num_threads(1)
    env = replace(EnvParams(), goal_space="hard", reward_type="NMR", max_episode_steps=60)
    ppo = PPOParams(total_steps=3072, n_envs=8, n_steps=128, batch_size=512, n_epochs=2, use_sde=True)
    cur = CurriculumParams(n_eval_goals=6, eval_freq=1024, min_goals=2)

    def train(workers: int) -> bytes:
        model = build_kl_ppo(env=env, ppo=ppo, seed=11, env_workers=workers)
        assert model.update_threads == workers  # the update on the workers' cores too
        cb = CurriculumCallback(curriculum=make_curriculum(cur, env, 12, None), env_kwargs=env.env_kwargs(),
                                eval_freq=cur.eval_freq, n_eval_goals=cur.n_eval_goals, seed=13)
        try:
            model.learn(total_timesteps=ppo.total_steps, callback=[cb])
        finally:
            model.env.close()
        assert cb.queue is not None and cb.queue.dealt > 0  # behavioural goals reached the envs
        if workers > 1:  # the last rollout's forward ran in the blocks (of 4 envs) but for its first step
            assert model.last_rollout_forward.block_steps == ppo.n_steps - 1
        buf = io.BytesIO()
        th.save(model.policy.state_dict(), buf)
        return buf.getvalue()

    assert train(2) == train(1)


def _vec_env_job(n_workers: int) -> list:
    """A job that steps a vec env with its own env workers (what a training job does)."""
    venv = make_vec_env(env_kwargs=SHORT, n_envs=4, seed=2, n_workers=n_workers)
    try:
        venv.reset()
        obs = [venv.step(np.full((4, 4), 0.1, dtype=np.float32))[0] for _ in range(30)]
        return [o.tolist() for o in obs]
    finally:
        venv.close()


@pytest.mark.slow
def test_local_jobs_may_start_env_workers():
    """The local backend runs each seed's job in a process that is not a daemon, so the job's
    training can start its env workers (a daemon may not have children)."""
    from gcpo.compute import run_jobs

    one, two = run_jobs(_vec_env_job, [{"n_workers": 1}, {"n_workers": 2}], n_workers=2)
    assert one == two


@pytest.mark.slow
def test_the_workers_fly_an_evaluation_in_parts_with_the_same_results():
    """The curriculum's evaluation split over the training's env workers (each flies a part of
    the goals on its own evaluation envs) gives the evaluator's results bit for bit: every field,
    in goal order, for 2 and 3 workers and fewer goals than workers."""
    from gymnasium import spaces

    from gcpo.envs import N_FEATURES
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
    from gcpo.rl.evaluation import GoalEvaluator
    from gcpo.rl.policies import make_policy_kwargs
    from stable_baselines3.common.policies import ActorCriticPolicy

    th.manual_seed(0)
    policy = ActorCriticPolicy(spaces.Box(-np.inf, np.inf, (N_FEATURES,), np.float32),
                               spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32), lambda _: 1e-3,
                               **make_policy_kwargs())  # fmt: skip
    with th.no_grad():
        for p in policy.parameters():
            p.mul_(3.0)  # actions far from zero: rounding differences would show
    kw = {"goal_space": "hard", "reward_type": "NMR", "max_episode_steps": 60}
    goals = get_goal_space("hard").sample(np.random.default_rng(4), 11)
    ref = GoalEvaluator(env_kwargs=kw, n_envs=8).evaluate(policy, goals, deterministic=True)
    fields = ("goals", "success_nmr", "success_mr", "length_nmr", "length_mr", "achieved_nmr", "achieved_mr",
              "final_distance_nmr", "reason_nmr", "reason_mr")  # fmt: skip
    for workers in (2, 3):
        venv = make_vec_env(env_kwargs=SHORT, n_envs=4, seed=1, n_workers=workers)
        try:
            base = base_vec_env(venv)
            for g in (goals, goals[:2]):
                got = base.evaluate_goals(policy, g, env_kwargs=kw, n_envs=3)
                want = ref if len(g) == len(goals) else GoalEvaluator(env_kwargs=kw, n_envs=8).evaluate(
                    policy, g, deterministic=True)
                for f in fields:
                    assert np.array_equal(np.asarray(getattr(got, f)), np.asarray(getattr(want, f))), (workers, f)
        finally:
            venv.close()
    assert ref.success_nmr.dtype == bool and len(ref.reason_nmr) == len(goals)


def _sde_policy_and_envs(n_envs: int, workers: int):
    """A gSDE policy (weights scaled up: rounding differences would show), its noise drawn for
    ``n_envs`` envs, the worker vec env and an in-process one of the same envs and seed."""
    from gymnasium import spaces

    from gcpo.envs import N_FEATURES
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
    from gcpo.rl.policies import make_policy_kwargs
    from stable_baselines3.common.policies import ActorCriticPolicy

    th.manual_seed(1)
    policy = ActorCriticPolicy(spaces.Box(-np.inf, np.inf, (N_FEATURES,), np.float32),
                               spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32), lambda _: 1e-3,
                               **make_policy_kwargs(log_std_init=-1.0), use_sde=True)  # fmt: skip
    with th.no_grad():
        for p in policy.parameters():
            p.mul_(3.0)
    policy.reset_noise(n_envs)
    venv = make_vec_env(env_kwargs=SHORT, n_envs=n_envs, seed=4, n_workers=workers)
    here = make_vec_env(env_kwargs=SHORT, n_envs=n_envs, seed=4, n_workers=1)
    return policy, venv, here


@pytest.mark.parametrize("n_envs,workers", [(16, 2), (8, 3)])
def test_the_workers_run_the_rollout_forward_of_their_blocks_with_the_same_bytes(n_envs, workers):
    """With gSDE, each worker runs the forward pass of its own block and steps its envs with
    those actions clipped, as SB3's collect_rollouts uses a forward: once the step returns, the
    actions, values and log-probabilities are the whole batch's pass bit for bit, the envs
    stepped as in this process, and the workers really ran them (16 envs in 2 blocks of 8, the
    training's default; 8 in blocks of 3, 3 and 2, padded; the first call checks the blocks and
    sends the weights, and again after new noise)."""
    from gcpo.rl.policies import rollout_forward
    from gcpo.rl.workers import BlockForward

    policy, venv, here = _sde_policy_and_envs(n_envs, workers)
    try:
        base = base_vec_env(venv)
        fast = rollout_forward(policy)
        forward = base.rollout_forward(policy, fast)
        assert isinstance(forward, BlockForward)
        obs, obs_here = venv.reset(), here.reset()
        assert np.array_equal(obs, obs_here)
        low, high = policy.action_space.low, policy.action_space.high
        with th.no_grad():
            for t in range(44):
                if t == 40:
                    policy.reset_noise(n_envs)  # new noise: checked and sent again before the blocks run it
                got = forward(th.as_tensor(obs))
                want = fast(th.as_tensor(obs_here))
                act = np.clip(got[0].numpy(), low, high)  # what collect_rollouts does (workers' rows: not final yet)
                obs, rew, done, infos = venv.step(act)
                assert all(th.equal(a, b) for a, b in zip(got, want)), t
                assert forward.exact, "the blocks' forward differs from the whole batch's here"
                obs_here, rew_here, done_here, infos_here = here.step(np.clip(want[0].numpy(), low, high))
                assert np.array_equal(obs, obs_here) and np.array_equal(rew, rew_here) and np.array_equal(done, done_here)
                assert [_clean(i) for i in infos] == [_clean(i) for i in infos_here]
            assert forward.block_steps == 42  # every call but the two checks
    finally:
        venv.close()
        here.close()


def test_a_block_forward_that_would_differ_is_not_used(monkeypatch):
    """Unpadded blocks of one env would use gSDE's single noise matrix (SB3 does for one row),
    not the env's own: the check finds the blocks differ, and every call is the whole batch's
    pass here."""
    from gcpo.rl import workers
    from gcpo.rl.policies import rollout_forward

    monkeypatch.setattr(workers, "PAD_ROWS", 1)  # this process's check; the workers are never sent the policy
    policy, venv, here = _sde_policy_and_envs(2, 2)
    here.close()
    try:
        fast = rollout_forward(policy)
        forward = base_vec_env(venv).rollout_forward(policy, fast)
        obs = venv.reset()
        with th.no_grad():
            for _ in range(3):
                got = forward(th.as_tensor(obs))
                assert all(th.equal(a, b) for a, b in zip(got, fast(th.as_tensor(obs))))
                obs = venv.step(np.clip(got[0].numpy(), policy.action_space.low, policy.action_space.high))[0]
        assert not forward.exact and forward.block_steps == 0
    finally:
        venv.close()
