"""The policy's view of a VVC observation: a flat, normalised feature vector.

The env's ``Dict`` observation is in physical units. Policies (BC, PPO) see instead the 19
features below, all O(1), with angles as sin/cos and the goal errors given explicitly. The
same function encodes stored demonstrations, so BC and PPO see identical inputs.

| index | feature |
|-------|---------|
| 0, 1 | sin phi, cos phi |
| 2 | theta / 90 |
| 3, 4 | sin psi, cos psi |
| 5 | (v - 200) / 100 |
| 6 | mu / 90 |
| 7, 8 | sin chi, cos chi |
| 9 | p / 300 |
| 10 | (h - 5000) / 5000 |
| 11 | (v_g - 200) / 100 |
| 12 | mu_g / 90 |
| 13, 14 | sin chi_g, cos chi_g |
| 15 | (v_g - v) / 100 |
| 16 | (mu_g - mu) / 90 |
| 17 | wrap(chi_g - chi) / 180 |
| 18 | |wrap(chi_g - chi)| / 180 |

With frame stacking (the env's ``frame_stack`` k > 1, its ``observation`` the last k states,
newest first), each earlier state adds its goal-free features 0-10: ``19 + 11 (k - 1)`` in all
(:func:`n_features`), the newest state's 19 first, then the state one step back, and so on.
"""

from __future__ import annotations

import math
from typing import Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

N_FEATURES = 19
"""length of the encoded observation (one state)"""
N_STATE_FEATURES = 11
"""the goal-free leading features (0-10): what each earlier stacked state adds"""
STATE_DIM = 8
"""length of one state in the env's ``observation``"""


def n_features(frame_stack: int = 1) -> int:
    """Length of the encoded observation of ``frame_stack`` stacked states."""
    return N_FEATURES + N_STATE_FEATURES * (int(frame_stack) - 1)


def stack_states(states: np.ndarray, frame_stack: int) -> np.ndarray:
    """One episode's states ``(T+1, 8)`` as the env's stacked ``observation`` ``(T+1, 8 k)``: row t
    holds states t, t-1, ..., t-k+1, the first state standing in for those before it (as the env
    does at its reset)."""
    states = np.asarray(states)
    k = int(frame_stack)
    if k == 1:
        return states
    idx = np.arange(len(states))[:, None] - np.arange(k)[None, :]
    return states[np.maximum(idx, 0)].reshape(len(states), k * states.shape[1])

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def _encode_one(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    """:func:`encode_observation` for one observation, in scalar math (the per-step hot path)."""
    phi, theta, psi, v, mu, chi, p, h = s.tolist()
    vg, mug, chig = g.tolist()
    r = math.pi / 180.0
    dchi = (chig - chi + 180.0) % 360.0 - 180.0
    return np.array(
        [
            math.sin(phi * r), math.cos(phi * r), theta / 90.0, math.sin(psi * r), math.cos(psi * r),
            (v - 200.0) / 100.0, mu / 90.0, math.sin(chi * r), math.cos(chi * r),
            min(max(p / 300.0, -3.0), 3.0), (h - 5000.0) / 5000.0, (vg - 200.0) / 100.0, mug / 90.0,
            math.sin(chig * r), math.cos(chig * r), (vg - v) / 100.0, (mug - mu) / 90.0, dchi / 180.0,
            abs(dchi) / 180.0,
        ],
        dtype=np.float32,
    )  # fmt: skip


def encode_observation(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """Encode a (batch of) dict observation(s) into float32 features ``(..., 19)``, or
    ``(..., n_features(k))`` when ``observation`` holds k stacked states ``(..., 8 k)``.

    One observation takes a scalar fast path; it gives the same float32 features as the batched
    numpy path (tested), so BC on stored batches and PPO stepping one env at a time agree.
    """
    s, g = obs["observation"], obs["desired_goal"]
    if np.shape(s)[-1] != STATE_DIM:
        return _encode_stacked(np.asarray(s, dtype=np.float64), np.asarray(g, dtype=np.float64))
    if (
        type(s) is np.ndarray and type(g) is np.ndarray and s.shape == (8,) and g.shape == (3,)
        and s.dtype in _FLOATS and g.dtype in _FLOATS
    ):  # fmt: skip
        return _encode_one(s, g)  # tolist() gives the float64 values exactly
    s = np.asarray(s, dtype=np.float64)
    g = np.asarray(g, dtype=np.float64)
    if s.shape == (8,) and g.shape == (3,):
        return _encode_one(s, g)
    phi, theta, psi, v, mu, chi, p, h = (s[..., i] for i in range(8))
    vg, mug, chig = g[..., 0], g[..., 1], g[..., 2]
    r = np.pi / 180.0
    dchi = (chig - chi + 180.0) % 360.0 - 180.0
    feats = np.stack(
        [
            np.sin(phi * r),
            np.cos(phi * r),
            theta / 90.0,
            np.sin(psi * r),
            np.cos(psi * r),
            (v - 200.0) / 100.0,
            mu / 90.0,
            np.sin(chi * r),
            np.cos(chi * r),
            np.clip(p / 300.0, -3.0, 3.0),
            (h - 5000.0) / 5000.0,
            (vg - 200.0) / 100.0,
            mug / 90.0,
            np.sin(chig * r),
            np.cos(chig * r),
            (vg - v) / 100.0,
            (mug - mu) / 90.0,
            dchi / 180.0,
            np.abs(dchi) / 180.0,
        ],
        axis=-1,
    )
    return feats.astype(np.float32)


def _encode_stacked(s: np.ndarray, g: np.ndarray) -> np.ndarray:
    width = s.shape[-1]
    if width % STATE_DIM:
        raise ValueError(f"observation has {width} values per row; allowed: a multiple of {STATE_DIM} (stacked states)")
    k = width // STATE_DIM
    parts = [encode_observation({"observation": s[..., :STATE_DIM], "desired_goal": g})]
    for j in range(1, k):
        prev = s[..., j * STATE_DIM:(j + 1) * STATE_DIM]
        parts.append(encode_observation({"observation": prev, "desired_goal": g})[..., :N_STATE_FEATURES])
    return np.concatenate(parts, axis=-1)


def goal_free_features(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """The goal-free features of a (batch of) observation(s): features 0-10 of each stacked state,
    newest first ``(..., 11 k)`` (what SAC + HER sees beside its goals)."""
    feats = encode_observation(obs)
    if feats.shape[-1] == N_FEATURES:
        return feats[..., :N_STATE_FEATURES]
    return np.concatenate([feats[..., :N_STATE_FEATURES], feats[..., N_FEATURES:]], axis=-1)


class PolicyObservation(gym.ObservationWrapper):
    """Replace the env's ``Dict`` observation by :func:`encode_observation`'s features (of as many
    stacked states as the env's ``observation`` holds), or, for an env that carries its own
    encoding (the tasks of :mod:`gcpo.tasks`: ``encode_observation`` and ``n_policy_features``),
    by that one's."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        own = getattr(env.unwrapped, "encode_observation", None)
        if own is not None:
            self._encode = own
            width = int(env.unwrapped.n_policy_features)
        else:
            self._encode = encode_observation
            width = n_features(env.observation_space["observation"].shape[0] // STATE_DIM)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(width,), dtype=np.float32)

    def observation(self, observation):
        return self._encode(observation)
