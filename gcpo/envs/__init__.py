"""The goal-conditioned F-16 velocity-vector control environment on JSBSim."""

from gymnasium.envs.registration import register, registry

from gcpo.envs.encoding import (
    N_FEATURES,
    N_STATE_FEATURES,
    PolicyObservation,
    encode_observation,
    goal_free_features,
    n_features,
    stack_states,
)
from gcpo.envs.goals import (
    GOAL_SPACES,
    DistanceParams,
    GoalSpace,
    get_goal_space,
    goal_difficulty,
    goal_distance,
)
from gcpo.envs.sim import InitialCondition, JSBSimF16, Simulator
from gcpo.envs.vvc_env import RECENT_GOALS_KEY, REWARD_TYPES, TERMINATION_REASONS, VelocityVectorControlEnv

ENV_IDS: list[str] = []
"""the registered gymnasium ids, ``gcpo/VVC-{Easy,Medium,Hard}-{MR,NMR}-v1`` (the version history
is in :class:`VelocityVectorControlEnv`'s docstring; v0 is not registered: that env no longer exists)"""

for _space in ("easy", "medium", "hard"):
    for _reward in REWARD_TYPES:
        _id = f"gcpo/VVC-{_space.capitalize()}-{_reward}-v1"
        ENV_IDS.append(_id)
        if _id not in registry:
            register(
                id=_id,
                entry_point="gcpo.envs.vvc_env:VelocityVectorControlEnv",
                kwargs={"goal_space": _space, "reward_type": _reward},
            )

__all__ = [
    "ENV_IDS",
    "GOAL_SPACES",
    "N_FEATURES",
    "N_STATE_FEATURES",
    "RECENT_GOALS_KEY",
    "REWARD_TYPES",
    "TERMINATION_REASONS",
    "DistanceParams",
    "GoalSpace",
    "InitialCondition",
    "JSBSimF16",
    "PolicyObservation",
    "Simulator",
    "VelocityVectorControlEnv",
    "encode_observation",
    "get_goal_space",
    "goal_free_features",
    "goal_difficulty",
    "goal_distance",
    "n_features",
    "stack_states",
]
