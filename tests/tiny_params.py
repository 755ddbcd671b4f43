"""A tiny override of params.yaml: the whole pipeline in a few minutes on the easy goal space."""

from __future__ import annotations

import copy
from typing import Any

TINY: dict[str, Any] = {
    "seeds": [0],
    "env": {"goal_space": "easy"},
    "collect_demos": {
        "goal_space": "easy",
        "demonstrator": "classic",
        "grid": {"v": [150, 250, 50], "mu": [-10, 10, 10], "chi": [-30, 30, 30]},
        "max_episode_steps": 400,
        "n_workers": 1,
        "chunk_size": 16,
    },
    "refine_demos": {
        "iterations": 1,
        "bc": {"epochs": 2},
        "warmup": {"max_steps": 2048, "n_envs": 4, "n_steps": 256, "batch_size": 512},
        "n_workers": 1,
        "chunk_size": 16,
        "ppo": {"total_steps": 1024, "n_envs": 4, "n_steps": 256, "batch_size": 512},
    },
    "pretrain_bc": {"epochs": 3, "eval_goals": 8},
    "warmup_value": {"max_steps": 2048, "n_envs": 4, "n_steps": 256, "batch_size": 512},
    "train_gcpo": {
        "ppo": {"total_steps": 2048, "n_envs": 4, "n_steps": 256, "batch_size": 512},
        "curriculum": {"n_eval_goals": 8, "eval_freq": 1024},
    },
    "train_sac_her_mega": {"total_steps": 1000, "n_envs": 2, "learning_starts": 100, "batch_size": 64},
    "evaluate": {"n_goals": 8, "n_envs": 8},
}


def merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def tiny_params(base: dict[str, Any]) -> dict[str, Any]:
    return merge(base, TINY)
