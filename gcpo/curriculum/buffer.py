"""Weighted buffer of achieved goals for the GCPO self-curriculum.

GCPO (Algorithm 1) evaluates the current policy periodically on goals drawn
uniformly from the desired goal space.  Each goal the policy *achieves* is
stored here with weight ``1.0``; before every evaluation round the weights of
all previously stored goals are multiplied by a forgetting factor
``kappa in (0, 1]``.  A goal added in round ``r`` therefore has weight
``kappa ** (t - r)`` in round ``t``, so the achieved-goal distribution
``p_ag`` that the curriculum fits is an exponentially time-discounted
mixture of what the policy could achieve in the past: recent competence
dominates, old successes fade out but are never weighted negatively.

The buffer is deliberately dumb: it stores arrays, decays and prunes.  Density fitting lives in :mod:`gcpo.curriculum.gmm` and the
goal transforms in :mod:`gcpo.curriculum.samplers`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["GoalBuffer", "validate_kappa"]


def validate_kappa(kappa: float) -> float:
    """Return ``kappa`` as a float after checking ``0 < kappa <= 1``.

    ``kappa == 1`` means "never forget" (all achieved goals weigh the same);
    ``kappa -> 0`` means only the most recent round matters.  ``kappa == 0``
    is rejected because it would zero every stored weight (and make the
    weighted fit undefined); values above 1 would *grow* old weights.

    Raises:
        ValueError: if ``kappa`` is not a finite real number in ``(0, 1]``;
            the message names the offending value.
    """
    try:
        value = float(kappa)
    except (TypeError, ValueError):
        raise ValueError(f"kappa must be a real number in (0, 1], got {kappa!r}") from None
    if not math.isfinite(value) or not (0.0 < value <= 1.0):
        raise ValueError(f"kappa must be in (0, 1], got {kappa!r}")
    return value


class GoalBuffer:
    """FIFO store of ``(goal, weight)`` pairs.

    Args:
        capacity: maximum number of goals kept; when exceeded the *oldest*
            goals are dropped first.  Because weights only ever decay, the
            oldest goals are also the lowest-weight ones, so FIFO eviction
            removes the least influential samples.  ``None`` = unbounded.
        goal_dim: dimensionality of a goal (3 for ``(v, mu, chi)``).

    Goals are stored oldest first.  The :attr:`goals` and :attr:`weights`
    properties return copies, so callers cannot corrupt the buffer.
    """

    def __init__(self, *, capacity: int | None = None, goal_dim: int = 3) -> None:
        if capacity is not None:
            if isinstance(capacity, bool) or int(capacity) != capacity or capacity < 1:
                raise ValueError(f"capacity must be a positive integer or None, got {capacity!r}")
            capacity = int(capacity)
        if isinstance(goal_dim, bool) or int(goal_dim) != goal_dim or goal_dim < 1:
            raise ValueError(f"goal_dim must be a positive integer, got {goal_dim!r}")
        self.capacity: int | None = capacity
        self.goal_dim: int = int(goal_dim)
        self._goals: np.ndarray = np.empty((0, self.goal_dim), dtype=np.float64)
        self._weights: np.ndarray = np.empty((0,), dtype=np.float64)

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return int(self._weights.shape[0])

    def __repr__(self) -> str:
        return (
            f"GoalBuffer(size={len(self)}, capacity={self.capacity}, "
            f"goal_dim={self.goal_dim}, total_weight={self.total_weight:.4g})"
        )

    @property
    def goals(self) -> np.ndarray:
        """Copy of the stored goals, shape ``(n, goal_dim)``, oldest first."""
        return self._goals.copy()

    @property
    def weights(self) -> np.ndarray:
        """Copy of the stored weights, shape ``(n,)``, aligned with :attr:`goals`."""
        return self._weights.copy()

    @property
    def total_weight(self) -> float:
        """Sum of all weights (the effective sample mass of ``p_ag``)."""
        return float(self._weights.sum())

    # --------------------------------------------------------------- mutation
    def _as_goals(self, goals: np.ndarray) -> np.ndarray:
        arr = np.asarray(goals, dtype=np.float64)
        if arr.ndim == 1 and arr.shape[0] == self.goal_dim:
            arr = arr[None, :]
        if arr.ndim == 1 and arr.size == 0:
            arr = arr.reshape(0, self.goal_dim)
        if arr.ndim != 2 or arr.shape[1] != self.goal_dim:
            raise ValueError(
                f"goals must have shape (n, {self.goal_dim}), got {np.shape(goals)}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError("goals must be finite (found NaN or inf)")
        return arr

    def add(self, goals: np.ndarray, weight: float = 1.0) -> int:
        """Append goals with a common initial weight (1.0 in GCPO).

        Args:
            goals: array of shape ``(n, goal_dim)`` (a single goal of shape
                ``(goal_dim,)`` is accepted too; ``n == 0`` is a no-op).
            weight: initial weight, must be finite and ``> 0``.

        Returns:
            The number of goals added.
        """
        arr = self._as_goals(goals)
        weight = float(weight)
        if not math.isfinite(weight) or weight <= 0.0:
            raise ValueError(f"weight must be a finite positive number, got {weight!r}")
        if arr.shape[0] == 0:
            return 0
        self._goals = np.concatenate([self._goals, arr], axis=0)
        self._weights = np.concatenate([self._weights, np.full(arr.shape[0], weight)])
        if self.capacity is not None and len(self) > self.capacity:
            self._goals = self._goals[-self.capacity :].copy()
            self._weights = self._weights[-self.capacity :].copy()
        return int(arr.shape[0])

    def decay(self, kappa: float) -> None:
        """Multiply every stored weight by ``kappa`` (``w_i <- kappa * w_i``).

        Raises:
            ValueError: if ``kappa`` is not in ``(0, 1]``.
        """
        kappa = validate_kappa(kappa)
        if kappa != 1.0:
            self._weights *= kappa

    def prune(self, min_weight: float) -> int:
        """Drop every goal whose weight is strictly below ``min_weight``.

        With decay factor ``kappa < 1`` a goal's weight after ``k`` rounds is
        ``kappa**k``; pruning at ``min_weight`` bounds the buffer's age at
        ``ceil(log(min_weight) / log(kappa))`` rounds.

        Returns:
            The number of goals removed.
        """
        min_weight = float(min_weight)
        if math.isnan(min_weight):
            raise ValueError("min_weight must not be NaN")
        keep = self._weights >= min_weight
        removed = int(len(self) - keep.sum())
        if removed:
            self._goals = self._goals[keep]
            self._weights = self._weights[keep]
        return removed
