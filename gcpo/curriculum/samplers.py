r"""Behavioural-goal samplers and the GCPO self-curriculum.

GCPO (Algorithm 1) periodically evaluates the policy on goals drawn uniformly
from the *desired* goal space :math:`\mathcal G_d = [\text{low}, \text{high}]`
(a box over ``(v, mu, chi)``), stores the achieved goals in a decaying
weighted :class:`~gcpo.curriculum.buffer.GoalBuffer`, fits the achieved-goal
density :math:`p_{ag}` and draws the *behavioural* goals for the next
training rollouts as :math:`g \sim f(p_{ag})` for a transform ``f``:

===========  ================================================================
name         transform ``f``
===========  ================================================================
``mega``     generate-and-test: draw ``M`` candidates from :math:`p_{ag}`
             (restricted to :math:`\mathcal G_d`) and keep the one with the
             lowest :math:`p_{ag}` density (frontier of competence).
``rig``      :math:`g \sim p_{ag}` (the fitted mixture itself).
``discern``  uniform on the support of :math:`p_{ag}`, here defined as the
             axis-aligned bounding box of the buffered goals whose weight is at
             least ``support_threshold`` (intersected with
             :math:`\mathcal G_d`).
``none``     uniform on :math:`\mathcal G_d` (no curriculum; alias
             ``uniform``).
``expert``   uniform over a fixed array of goals the demonstrator achieved,
             optionally with Gaussian jitter.
===========  ================================================================

Because the axes have very different scales (m/s vs degrees) the mixture is
fitted in the normalised space :math:`u = (g-\text{low})/(\text{high}-\text{low})
\in [0,1]^3` (:class:`BoxScaler`); samples are mapped back and clipped into
the desired box (samples of the mixture that fall outside it are redrawn, so the
mixture is truncated to the box rather than piled onto its faces).  Densities used by MEGA are compared in the normalised
space, which only shifts every log density by the same constant.

Until the buffer holds at least ``max(min_goals, n_components)`` goals,
every density-based sampler (and ``discern``) falls back to uniform on the
desired space.  Every sampler owns an explicit :class:`numpy.random.Generator`
given at construction; no global random state is touched.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from .buffer import GoalBuffer, validate_kappa
from .gmm import WeightedGaussianMixture

__all__ = [
    "BoxScaler",
    "GoalSampler",
    "UniformSampler",
    "ExpertSampler",
    "DensitySampler",
    "RigSampler",
    "MegaSampler",
    "DiscernSampler",
    "SAMPLER_NAMES",
    "make_sampler",
    "Curriculum",
]

#: Canonical sampler names accepted by :func:`make_sampler`.
SAMPLER_NAMES: tuple[str, ...] = ("mega", "rig", "discern", "none", "expert")
_ALIASES: dict[str, str] = {"uniform": "none"}


def _as_rng(rng: np.random.Generator | int) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise TypeError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng).__name__}")


class BoxScaler:
    """Affine map between the desired goal box and the unit cube.

    ``transform(g) = (g - low) / (high - low)`` and its inverse.  ``low`` and
    ``high`` must be finite with ``low < high`` on every axis.
    """

    def __init__(self, *, low: np.ndarray, high: np.ndarray) -> None:
        lo = np.asarray(low, dtype=np.float64).reshape(-1)
        hi = np.asarray(high, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape or lo.size == 0:
            raise ValueError(f"low and high must be non-empty 1-D with equal shape, got {lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("low and high must be finite")
        if np.any(hi <= lo):
            raise ValueError(f"need low < high on every axis, got low={lo.tolist()} high={hi.tolist()}")
        self.low: np.ndarray = lo
        self.high: np.ndarray = hi
        self.scale: np.ndarray = hi - lo

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    def transform(self, goals: np.ndarray) -> np.ndarray:
        return (np.asarray(goals, dtype=np.float64) - self.low) / self.scale

    def inverse_transform(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=np.float64) * self.scale + self.low

    def clip(self, goals: np.ndarray) -> np.ndarray:
        return np.clip(goals, self.low, self.high)


def _check_n(n: int) -> int:
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return int(n)


class GoalSampler:
    """Base class: draws behavioural goals inside the desired box.

    Subclasses override :meth:`_sample` (and :meth:`update` when they model
    the buffer).  :meth:`sample` validates ``n``, falls back to uniform when
    the sampler is not :attr:`ready`, and clips the result into the box.

    Args:
        low, high: corners of the desired goal space, shape ``(d,)``.
        rng: the sampler's random generator (or an int seed).
    """

    name: str = "base"

    def __init__(self, *, low: np.ndarray, high: np.ndarray, rng: np.random.Generator | int) -> None:
        self.scaler = BoxScaler(low=low, high=high)
        self.rng: np.random.Generator = _as_rng(rng)

    @property
    def low(self) -> np.ndarray:
        return self.scaler.low

    @property
    def high(self) -> np.ndarray:
        return self.scaler.high

    @property
    def goal_dim(self) -> int:
        return self.scaler.dim

    @property
    def ready(self) -> bool:
        """True when the sampler uses its own transform (not the uniform fallback)."""
        return True

    def update(self, buffer: GoalBuffer) -> None:
        """Refit to the achieved-goal buffer (no-op for buffer-independent samplers)."""
        del buffer

    def uniform(self, n: int) -> np.ndarray:
        """``n`` goals uniform on the desired box."""
        return self.rng.uniform(self.low, self.high, size=(_check_n(n), self.goal_dim))

    def _sample(self, n: int) -> np.ndarray:
        raise NotImplementedError

    def sample(self, n: int) -> np.ndarray:
        """Draw ``n`` behavioural goals, shape ``(n, d)``, inside the desired box."""
        n = _check_n(n)
        if n == 0:
            return np.empty((0, self.goal_dim))
        goals = self._sample(n) if self.ready else self.uniform(n)
        return self.scaler.clip(goals)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(low={self.low.tolist()}, high={self.high.tolist()}, ready={self.ready})"


class UniformSampler(GoalSampler):
    """``f = None``: goals uniform on the desired goal space (no curriculum)."""

    name = "none"

    def _sample(self, n: int) -> np.ndarray:
        return self.uniform(n)


class ExpertSampler(GoalSampler):
    """Goals achieved by the demonstrator, sampled uniformly with replacement.

    Args:
        expert_goals: array ``(m, d)`` of goals (clipped into the box).
        jitter: std of optional Gaussian noise added in the *normalised*
            space, i.e. as a fraction of each axis' width (0 = exact copies).
    """

    name = "expert"

    def __init__(
        self,
        *,
        low: np.ndarray,
        high: np.ndarray,
        rng: np.random.Generator | int,
        expert_goals: np.ndarray,
        jitter: float = 0.0,
    ) -> None:
        super().__init__(low=low, high=high, rng=rng)
        goals = np.asarray(expert_goals, dtype=np.float64)
        if goals.ndim != 2 or goals.shape[1] != self.goal_dim or goals.shape[0] == 0:
            raise ValueError(
                f"expert_goals must have shape (m, {self.goal_dim}) with m >= 1, got {goals.shape}"
            )
        if not np.all(np.isfinite(goals)):
            raise ValueError("expert_goals must be finite")
        if not (math.isfinite(jitter) and jitter >= 0.0):
            raise ValueError(f"jitter must be a finite non-negative number, got {jitter!r}")
        self.expert_goals: np.ndarray = self.scaler.clip(goals)
        self.jitter = float(jitter)

    def _sample(self, n: int) -> np.ndarray:
        idx = self.rng.integers(0, self.expert_goals.shape[0], size=n)
        goals = self.expert_goals[idx]
        if self.jitter > 0.0:
            goals = goals + self.jitter * self.scaler.scale * self.rng.standard_normal(goals.shape)
        return goals


class DensitySampler(GoalSampler):
    """Common machinery for samplers that model the achieved-goal buffer.

    :meth:`update` fits a :class:`WeightedGaussianMixture` to the buffer's
    goals (normalised to the unit cube) with the buffer's weights, once the
    buffer holds at least ``max(min_goals, n_components)`` goals.  Before
    that, or if a fit fails numerically (a warning is issued), the sampler is
    not :attr:`ready` and :meth:`sample` returns uniform goals.

    Args:
        n_components: mixture components.
        min_goals: minimum buffer size before the density is used.
        reg_covar: covariance ridge, in normalised (unit-cube) units.
        max_iter, tol, n_init: EM settings (see :class:`WeightedGaussianMixture`).
    """

    def __init__(
        self,
        *,
        low: np.ndarray,
        high: np.ndarray,
        rng: np.random.Generator | int,
        n_components: int = 3,
        min_goals: int = 10,
        reg_covar: float = 1e-6,
        max_iter: int = 100,
        tol: float = 1e-3,
        n_init: int = 1,
    ) -> None:
        super().__init__(low=low, high=high, rng=rng)
        if isinstance(min_goals, bool) or int(min_goals) != min_goals or min_goals < 0:
            raise ValueError(f"min_goals must be a non-negative integer, got {min_goals!r}")
        self.min_goals = int(min_goals)
        self.gmm = WeightedGaussianMixture(
            n_components,
            reg_covar=reg_covar,
            max_iter=max_iter,
            tol=tol,
            n_init=n_init,
            rng=self.rng,
        )
        self._fitted = False

    @property
    def n_components(self) -> int:
        return self.gmm.n_components

    @property
    def required_goals(self) -> int:
        """Buffer size needed before the transform replaces the uniform fallback."""
        return max(self.min_goals, self.n_components)

    @property
    def ready(self) -> bool:
        return self._fitted

    def _enough(self, buffer: GoalBuffer) -> bool:
        return len(buffer) >= self.required_goals and bool(np.count_nonzero(buffer.weights > 0) >= self.n_components)

    def update(self, buffer: GoalBuffer) -> None:
        if buffer.goal_dim != self.goal_dim:
            raise ValueError(f"buffer goal_dim {buffer.goal_dim} != sampler goal_dim {self.goal_dim}")
        if not self._enough(buffer):
            self._fitted = False
            return
        u = self.scaler.transform(buffer.goals)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # non-convergence is harmless here
                self.gmm.fit(u, buffer.weights)
        except (ValueError, np.linalg.LinAlgError) as exc:
            warnings.warn(
                f"{type(self).__name__}: GMM fit failed ({exc}); falling back to uniform goals",
                RuntimeWarning,
                stacklevel=2,
            )
            self._fitted = False
            return
        self._fitted = True

    def log_density(self, goals: np.ndarray) -> np.ndarray:
        """Fitted ``log p_ag`` of goals, evaluated in the normalised space."""
        if not self._fitted:
            raise RuntimeError(f"{type(self).__name__} has no fitted density yet")
        return self.gmm.score_samples(self.scaler.transform(np.atleast_2d(goals)))

    MAX_REDRAWS = 20
    """rounds of redrawing the samples that fell outside the box before the rest are clipped"""

    def _sample_density(self, n: int) -> np.ndarray:
        """``n`` goals from the fitted GMM restricted to the box (samples outside are redrawn).

        Clipping every out-of-box sample would put a point mass on the box's faces (MEGA's
        lowest-density candidates tend to lie outside the achieved goals, so many would land
        exactly on a face). They are redrawn instead, which samples the mixture truncated to the
        desired space; after ``MAX_REDRAWS`` rounds the few still outside (a mixture almost
        entirely outside the box) are clipped.
        """
        u = self.gmm.sample(n, self.rng)
        for _ in range(self.MAX_REDRAWS):
            out = np.flatnonzero(np.any((u < 0.0) | (u > 1.0), axis=1))
            if out.size == 0:
                break
            u[out] = self.gmm.sample(out.size, self.rng)
        return self.scaler.clip(self.scaler.inverse_transform(u))


class RigSampler(DensitySampler):
    """RIG: behavioural goals sampled from the fitted achieved-goal mixture."""

    name = "rig"

    def _sample(self, n: int) -> np.ndarray:
        return self._sample_density(n)


class MegaSampler(DensitySampler):
    r"""MEGA: for each goal draw ``M`` candidates and return the one of lowest fitted achieved-goal
    density, :math:`\arg\min_j p_{ag}(c_j)`.

    Minimising the achieved-goal density pushes training towards the
    frontier of what the agent can already reach.

    Where the candidates come from (``candidates``):

    - ``"mixture"``: drawn from the fitted mixture :math:`p_{ag}` itself (restricted to the
      box). The argmin then lands in the mixture's tails, which may lie beyond anything the
      policy achieved.
    - ``"buffer"``: drawn from the buffered achieved goals, each with probability proportional to
      its weight (the empirical, kappa-weighted :math:`p_{ag}`), as the original MEGA draws them
      from its replay buffer and the paper's generate-and-test step from
      :math:`supp(p_{ag})`: every behavioural goal is one the policy has achieved.

    Args:
        n_candidates: ``M``, candidates per returned goal (``M = 1`` is RIG).
        candidates: ``"mixture"`` or ``"buffer"``.
    """

    name = "mega"
    CANDIDATE_SOURCES = ("mixture", "buffer")

    def __init__(self, *, n_candidates: int = 100, candidates: str = "mixture", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if isinstance(n_candidates, bool) or int(n_candidates) != n_candidates or n_candidates < 1:
            raise ValueError(f"n_candidates must be a positive integer, got {n_candidates!r}")
        if candidates not in self.CANDIDATE_SOURCES:
            raise ValueError(f"candidates = {candidates!r}; allowed: one of {list(self.CANDIDATE_SOURCES)}")
        self.n_candidates = int(n_candidates)
        self.candidates = candidates
        self._pool: np.ndarray | None = None  # the buffered goals (in the box) and their probabilities
        self._pool_p: np.ndarray | None = None

    def update(self, buffer: GoalBuffer) -> None:
        super().update(buffer)
        if self.candidates == "buffer" and self._fitted:
            w = np.asarray(buffer.weights, dtype=np.float64)
            self._pool = self.scaler.clip(np.asarray(buffer.goals, dtype=np.float64)[w > 0])
            self._pool_p = w[w > 0] / w[w > 0].sum()

    def _sample(self, n: int) -> np.ndarray:
        m = self.n_candidates
        if self.candidates == "buffer":
            assert self._pool is not None and self._pool_p is not None
            cand = self._pool[self.rng.choice(len(self._pool), size=n * m, p=self._pool_p)]
        else:
            cand = self._sample_density(n * m)  # (n*m, d), already clipped
        log_p = self.gmm.score_samples(self.scaler.transform(cand)).reshape(n, m)
        best = np.argmin(log_p, axis=1)
        return cand.reshape(n, m, self.goal_dim)[np.arange(n), best]


class DiscernSampler(DensitySampler):
    """DISCERN: uniform on the support of ``p_ag``.

    The support is defined as the axis-aligned bounding box of the buffered
    goals whose weight is ``>= support_threshold`` (stale goals whose weight
    has decayed below the threshold are ignored; if none survive, all goals
    are used), intersected with the desired box.  The box is recomputed by
    :meth:`update`; no GMM is fitted, but the same readiness rule
    (``max(min_goals, n_components)`` goals) applies so that all transforms
    switch away from the uniform fallback at the same time.

    Args:
        support_threshold: minimum weight for a goal to count as support.
    """

    name = "discern"

    def __init__(self, *, support_threshold: float = 1e-3, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if not (math.isfinite(support_threshold) and support_threshold >= 0.0):
            raise ValueError(
                f"support_threshold must be a finite non-negative number, got {support_threshold!r}"
            )
        self.support_threshold = float(support_threshold)
        self.box_low: np.ndarray | None = None
        self.box_high: np.ndarray | None = None

    def update(self, buffer: GoalBuffer) -> None:
        if buffer.goal_dim != self.goal_dim:
            raise ValueError(f"buffer goal_dim {buffer.goal_dim} != sampler goal_dim {self.goal_dim}")
        if not self._enough(buffer):
            self._fitted = False
            self.box_low = self.box_high = None
            return
        goals, weights = buffer.goals, buffer.weights
        mask = weights >= self.support_threshold
        if not np.any(mask):
            mask = weights > 0
        support = self.scaler.clip(goals[mask])
        self.box_low = support.min(axis=0)
        self.box_high = support.max(axis=0)
        self._fitted = True

    def _sample(self, n: int) -> np.ndarray:
        assert self.box_low is not None and self.box_high is not None
        return self.rng.uniform(self.box_low, self.box_high, size=(n, self.goal_dim))

    def log_density(self, goals: np.ndarray) -> np.ndarray:
        raise NotImplementedError("DiscernSampler does not fit a density")


def make_sampler(
    name: str | None,
    *,
    low: np.ndarray,
    high: np.ndarray,
    rng: np.random.Generator | int,
    n_components: int = 3,
    min_goals: int = 10,
    n_candidates: int = 100,
    reg_covar: float = 1e-6,
    expert_goals: np.ndarray | None = None,
    max_iter: int = 100,
    tol: float = 1e-3,
    n_init: int = 1,
    support_threshold: float = 1e-3,
    jitter: float = 0.0,
    candidates: str = "mixture",
) -> GoalSampler:
    """Build a sampler by name: one of ``mega``, ``rig``, ``discern``, ``none``, ``expert``.

    Names are case-insensitive; ``"uniform"`` and ``None`` mean ``"none"``.
    Parameters irrelevant to the chosen sampler are ignored (``candidates``: MEGA's candidate
    source, :class:`MegaSampler`).

    Raises:
        ValueError: for an unknown name (the message names it and lists the
            allowed set), or ``"expert"`` without ``expert_goals``.
    """
    key = "none" if name is None else str(name).strip().lower()
    key = _ALIASES.get(key, key)
    if key not in SAMPLER_NAMES:
        raise ValueError(f"unknown goal sampler {name!r}; expected one of {sorted(SAMPLER_NAMES)}")
    common: dict[str, Any] = {"low": low, "high": high, "rng": rng}
    if key == "none":
        return UniformSampler(**common)
    if key == "expert":
        if expert_goals is None:
            raise ValueError("goal sampler 'expert' requires expert_goals")
        return ExpertSampler(**common, expert_goals=expert_goals, jitter=jitter)
    density: dict[str, Any] = dict(
        common,
        n_components=n_components,
        min_goals=min_goals,
        reg_covar=reg_covar,
        max_iter=max_iter,
        tol=tol,
        n_init=n_init,
    )
    if key == "mega":
        return MegaSampler(n_candidates=n_candidates, candidates=candidates, **density)
    if key == "rig":
        return RigSampler(**density)
    return DiscernSampler(support_threshold=support_threshold, **density)


class Curriculum:
    """GCPO self-curriculum: decaying achieved-goal buffer + goal transform.

    Per evaluation round (Algorithm 1, lines 4-13), :meth:`record_evaluation`

    1. decays all stored weights, ``w_i <- kappa * w_i``;
    2. adds the goals achieved in this round with weight 1;
    3. optionally prunes goals with weight below ``prune_below``;
    4. refits the sampler's model of ``p_ag`` (``sampler.update``).

    :meth:`sample_goals` then draws behavioural goals ``g ~ f(p_ag)``.

    Args:
        sampler: the goal transform (see :func:`make_sampler`).
        kappa: forgetting factor in ``(0, 1]``.
        capacity: optional maximum buffer size (FIFO eviction).
        prune_below: drop goals whose weight falls below this (0 = never).
        buffer: optional pre-existing buffer (its goal_dim must match).
    """

    def __init__(
        self,
        *,
        sampler: GoalSampler,
        kappa: float,
        capacity: int | None = None,
        prune_below: float = 0.0,
        buffer: GoalBuffer | None = None,
    ) -> None:
        self.kappa = validate_kappa(kappa)
        if not (math.isfinite(prune_below) and prune_below >= 0.0):
            raise ValueError(f"prune_below must be a finite non-negative number, got {prune_below!r}")
        self.prune_below = float(prune_below)
        self.sampler = sampler
        self.buffer = buffer if buffer is not None else GoalBuffer(capacity=capacity, goal_dim=sampler.goal_dim)
        if self.buffer.goal_dim != sampler.goal_dim:
            raise ValueError(
                f"buffer goal_dim {self.buffer.goal_dim} != sampler goal_dim {sampler.goal_dim}"
            )
        self.n_evaluations = 0

    @property
    def low(self) -> np.ndarray:
        return self.sampler.low

    @property
    def high(self) -> np.ndarray:
        return self.sampler.high

    def evaluation_goals(self, n: int) -> np.ndarray:
        """Goals for an evaluation round: uniform on the desired goal space."""
        return self.sampler.uniform(n)

    def record_evaluation(self, achieved_goals: np.ndarray) -> int:
        """Decay, add this round's achieved goals (weight 1), prune, refit.

        Args:
            achieved_goals: ``(n, d)`` goals the policy achieved in this
                evaluation round (``n`` may be 0). They are clipped into the
                desired box before storage.

        Returns:
            Number of goals added.
        """
        goals = np.asarray(achieved_goals, dtype=np.float64)
        if goals.size == 0:
            goals = goals.reshape(0, self.buffer.goal_dim)
        self.buffer.decay(self.kappa)
        added = self.buffer.add(self.sampler.scaler.clip(goals), weight=1.0)
        if self.prune_below > 0.0:
            self.buffer.prune(self.prune_below)
        self.sampler.update(self.buffer)
        self.n_evaluations += 1
        return added

    def sample_goals(self, n: int) -> np.ndarray:
        """Behavioural goals for training, shape ``(n, d)``."""
        return self.sampler.sample(n)
