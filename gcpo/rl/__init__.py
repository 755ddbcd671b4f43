"""On-policy RL for GCPO: BC pre-training, value warm-up, KL-regularised PPO, evaluation and the
curriculum callback.

Typical pipeline (paper Algorithm 1)::

    policy, hist = train_bc(transitions=..., val_transitions=..., observation_space=...,
                            action_space=..., rng=..., batch_size=4096, epochs=300,
                            ent_weight=1e-2, l2_weight=0.0, lr=1e-3, seed=0)
    env = make_vec_env(env_kwargs=ek, n_envs=16, seed=0, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, kl_coef=1e-3, policy_kwargs=make_policy_kwargs(), ...)
    model.load_pretrained(policy, log_std=-1.6)         # strict load + frozen reference
    warmup_value(model, max_steps=100_000, lr=1e-3, patience=3, min_delta=0.01)
    model.learn(total, callback=CurriculumCallback(curriculum=..., env_kwargs=ek, ...))
    summarize(evaluate_policy_on_goals(model, goals, env_kwargs=ek, record_actions=True))
"""

from gcpo.rl.bc import make_bc_policy, train_bc
from gcpo.rl.curriculum_callback import CurriculumCallback, GoalQueue
from gcpo.rl.evaluation import (
    Controllers,
    EvalResult,
    GoalEvaluator,
    control_smoothness,
    evaluate_policy_on_goals,
    summarize,
)
from gcpo.rl.kl_ppo import KLRegularizedPPO, gaussian_kl
from gcpo.rl.policies import (
    POLICY_NET_ARCH,
    ScaleReward,
    base_vec_env,
    make_policy_kwargs,
    make_vec_env,
    set_goal_sources,
    set_log_std,
    vvc_envs,
)
from gcpo.rl.warmup import value_parameters, warmup_value

__all__ = [
    "POLICY_NET_ARCH",
    "Controllers",
    "CurriculumCallback",
    "EvalResult",
    "GoalEvaluator",
    "GoalQueue",
    "KLRegularizedPPO",
    "ScaleReward",
    "base_vec_env",
    "control_smoothness",
    "evaluate_policy_on_goals",
    "gaussian_kl",
    "make_bc_policy",
    "make_policy_kwargs",
    "make_vec_env",
    "set_goal_sources",
    "set_log_std",
    "summarize",
    "train_bc",
    "value_parameters",
    "vvc_envs",
    "warmup_value",
]
