"""The learners on the tasks beside the F-16: BC (imitation's) from each task's demonstrator,
KL-PPO (SB3's, subclassed) starting from it on the task's vec env, and the task evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

pytest.importorskip("panda_gym")
pytest.importorskip("gymnasium_robotics")

from imitation.data import types  # noqa: E402

from gcpo.envs import PolicyObservation  # noqa: E402
from gcpo.rl.bc import make_bc_policy, train_bc  # noqa: E402
from gcpo.curriculum import Curriculum, make_sampler  # noqa: E402
from gcpo.rl.curriculum_callback import TaskCurriculumCallback  # noqa: E402
from gcpo.rl.kl_ppo import KLRegularizedPPO  # noqa: E402
from gcpo.rl.policies import make_policy_kwargs, make_vec_env, vvc_envs  # noqa: E402
from gcpo.rl.task_evaluation import evaluate_task_goals  # noqa: E402
from gcpo.tasks import make_goal_env  # noqa: E402
from gcpo.tasks.pointmaze import MazeDemonstrator, PointMazeGoalEnv  # noqa: E402
from gcpo.tasks.reach import ReachDemonstrator, ReachGoalEnv  # noqa: E402

CASES = {  # env kwargs, demonstrator, demonstrations, BC epochs
    "reach": ({"task": "reach", "reward_type": "MR", "max_episode_steps": 50}, ReachDemonstrator, 60, 30),
    "pointmaze": ({"task": "pointmaze", "reward_type": "MR", "max_episode_steps": 500}, MazeDemonstrator, 40, 20),
}


def _demonstrations(env, demo, n):
    obs_rows, acts = [], []
    for i in range(n):
        obs, _ = env.reset(seed=1000 + i)
        demo.reset()
        while True:
            a = demo(obs)
            obs_rows.append(env.encode_observation(obs))
            acts.append(a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    return types.TransitionsMinimal(obs=np.array(obs_rows), acts=np.array(acts), infos=np.array([{}] * len(acts)))


def test_make_goal_env_dispatches_on_the_task_key():
    assert type(make_goal_env({"task": "reach"})) is ReachGoalEnv
    assert type(make_goal_env({"task": "pointmaze", "reward_type": "NMR"})) is PointMazeGoalEnv
    from gcpo.envs import VelocityVectorControlEnv

    assert type(make_goal_env({"goal_space": "easy"})) is VelocityVectorControlEnv
    with pytest.raises(ValueError, match="task='maze'; allowed: one of"):
        make_goal_env({"task": "maze"})
    with pytest.raises(ValueError, match="allowed: 'reach' or 'pointmaze'"):
        evaluate_task_goals(None, np.zeros((1, 3)), env_kwargs={"goal_space": "easy"})


@pytest.mark.slow
@pytest.mark.parametrize("task", sorted(CASES))
def test_bc_then_kl_ppo_on_the_task(task):
    th.set_num_threads(1)
    kw, demo_cls, n_demos, epochs = CASES[task]
    env = make_goal_env(kw)
    transitions = _demonstrations(env, demo_cls(env), n_demos)
    space = PolicyObservation(env).observation_space
    assert space.shape == (env.n_policy_features,)
    bc, history = train_bc(transitions=transitions, val_transitions=None, observation_space=space,
                           action_space=env.action_space, rng=np.random.default_rng(0), batch_size=512,
                           epochs=epochs, ent_weight=0.01, l2_weight=0.0, lr=1e-3, seed=0)
    assert history[-1]["train_neglogp"] < history[0]["train_neglogp"]
    goals = []
    for i in range(20):  # held-out goals from the task's own desired-goal draw
        obs, _ = env.reset(seed=5000 + i)
        goals.append(obs["desired_goal"])
    goals = np.array(goals)
    env.close()
    untrained = make_bc_policy(observation_space=space, action_space=env.action_space, seed=0)
    r_bc = evaluate_task_goals(bc, goals, env_kwargs=kw)
    r_0 = evaluate_task_goals(untrained, goals, env_kwargs=kw)
    r_demo = evaluate_task_goals(demo_cls(make_goal_env(kw)), goals, env_kwargs=kw)
    assert r_demo.success.all()
    assert r_bc.success.mean() >= 0.2 and r_bc.success.mean() >= r_0.success.mean() + 0.15, (r_bc.summary(), r_0.summary())
    assert r_bc.goals.shape == goals.shape and np.all(r_bc.length >= 1)

    venv = make_vec_env(env_kwargs=kw, n_envs=4, seed=0)
    assert all(isinstance(e, type(make_goal_env(kw))) for e in vvc_envs(venv))
    model = KLRegularizedPPO("MlpPolicy", venv, kl_coef=0.01, n_steps=256, batch_size=512, seed=0,
                             policy_kwargs=make_policy_kwargs(log_std_init=-1.6), device="cpu")
    model.load_pretrained(bc, log_std=-1.6)  # strict: the same architecture on the task's features
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(1024)
    after = model.policy.state_dict()
    assert any(not th.equal(before[k], after[k]) for k in before)  # PPO updated the policy
    for k, v in model.reference_policy.state_dict().items():  # the KL reference stays the BC policy
        assert th.equal(v, before[k])
    summary = evaluate_task_goals(model, goals, env_kwargs=kw).summary()
    assert summary["n_goals"] == 20 and 0.0 <= summary["success_pct"] <= 100.0
    venv.close()


@pytest.mark.slow
def test_gcpo_self_curriculum_on_pointmaze():
    """KL-PPO with MEGA behavioural goals on the maze: each round evaluates on the task's desired
    goals, records the achieved goals of its successes, and deals 2-D goals to the training envs."""
    th.set_num_threads(1)
    kw = {"task": "pointmaze", "reward_type": "MR", "max_episode_steps": 300}
    env = make_goal_env(kw)
    transitions = _demonstrations(env, MazeDemonstrator(env), 30)
    space = PolicyObservation(env).observation_space
    bc, _ = train_bc(transitions=transitions, val_transitions=None, observation_space=space,
                     action_space=env.action_space, rng=np.random.default_rng(0), batch_size=512,
                     epochs=15, ent_weight=0.01, l2_weight=0.0, lr=1e-3, seed=0)
    venv = make_vec_env(env_kwargs=kw, n_envs=4, seed=0)
    model = KLRegularizedPPO("MlpPolicy", venv, kl_coef=0.01, n_steps=256, batch_size=512, seed=0,
                             policy_kwargs=make_policy_kwargs(log_std_init=-1.6), device="cpu")
    model.load_pretrained(bc, log_std=-1.6)
    sampler = make_sampler("mega", low=env.goal_low, high=env.goal_high, rng=np.random.default_rng(0),
                           n_components=2, min_goals=2, n_candidates=20, reg_covar=1e-3)
    cb = TaskCurriculumCallback(curriculum=Curriculum(sampler=sampler, kappa=0.9), env_kwargs=kw,
                                eval_freq=1024, n_eval_goals=12, seed=0, goal_batch=64)
    model.learn(3072, callback=cb)
    assert len(cb.history) == 3
    first = cb.history[0]
    assert 0.0 < first["eval_success_rate"] <= 1.0 and first["n_recorded"] == round(12 * first["eval_success_rate"])
    assert first["eval_success_rate_mr"] == first["eval_success_rate_nmr"] == first["eval_success_rate"]
    goals = np.array(cb.history[-1]["behaviour_goals"])
    assert goals.shape[1] == 2 and np.all(goals >= env.goal_low - 1e-9) and np.all(goals <= env.goal_high + 1e-9)
    assert 0.0 <= cb.history[-1]["behaviour_goal_difficulty"] <= 1.0
    # the training envs' resets took their goals from the curriculum's queue
    assert cb.queue.dealt > 0 and sum(h["goals_dealt"] for h in cb.history) > 0
    cb.evaluate_and_update()  # after learn, as train_gcpo's final evaluation
    assert len(cb.history) == 4
    cb.close()
    venv.close()
    env.close()
