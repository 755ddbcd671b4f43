"""GCPO self-curriculum: weighted achieved-goal buffer, weighted GMM, goal transforms.

Typical use inside the training loop (Algorithm 1)::

    sampler = make_sampler("mega", low=low, high=high, rng=np.random.default_rng(seed),
                           n_components=3, min_goals=10, n_candidates=100, reg_covar=1e-6)
    curriculum = Curriculum(sampler=sampler, kappa=0.9)
    ...
    eval_goals = curriculum.evaluation_goals(N)       # uniform on the desired space
    curriculum.record_evaluation(achieved)            # decay -> add -> refit
    behaviour_goals = curriculum.sample_goals(n_envs) # g ~ f(p_ag)
"""

from __future__ import annotations

from .buffer import GoalBuffer, validate_kappa
from .gmm import WeightedGaussianMixture
from .samplers import (
    SAMPLER_NAMES,
    BoxScaler,
    Curriculum,
    DensitySampler,
    DiscernSampler,
    ExpertSampler,
    GoalSampler,
    MegaSampler,
    RigSampler,
    UniformSampler,
    make_sampler,
)

__all__ = [
    "SAMPLER_NAMES",
    "BoxScaler",
    "Curriculum",
    "DensitySampler",
    "DiscernSampler",
    "ExpertSampler",
    "GoalBuffer",
    "GoalSampler",
    "MegaSampler",
    "RigSampler",
    "UniformSampler",
    "WeightedGaussianMixture",
    "make_sampler",
    "validate_kappa",
]
