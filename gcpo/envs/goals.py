"""Goal spaces, the goal distance of the paper's appendix A.3 and the goal difficulty of A.4.

A goal is a velocity vector ``g = (v, mu, chi)``: true airspeed [m/s], flight-path elevation
[deg] and flight-path azimuth [deg]. Every function here is vectorised over leading axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

GOAL_NAMES: tuple[str, ...] = ("v", "mu", "chi")
"""goal components, in order"""


@dataclass(frozen=True)
class GoalSpace:
    """An axis-aligned box of goals ``[v_min, v_max] x [mu_min, mu_max] x [chi_min, chi_max]``."""

    low: tuple[float, float, float]
    """lower corner (v [m/s], mu [deg], chi [deg])"""
    high: tuple[float, float, float]
    """upper corner (v [m/s], mu [deg], chi [deg])"""
    name: str = "custom"
    """a label for logs and metrics"""

    def __post_init__(self) -> None:
        low = np.asarray(self.low, dtype=float)
        high = np.asarray(self.high, dtype=float)
        if low.shape != (3,) or high.shape != (3,):
            raise ValueError(f"goal space bounds must have 3 entries (v, mu, chi), got {self.low} and {self.high}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f"goal space bounds must be finite, got low={self.low}, high={self.high}")
        if np.any(low > high):
            raise ValueError(f"goal space low must be <= high on every axis, got low={self.low}, high={self.high}")
        if low[0] <= 0:
            raise ValueError(f"goal airspeed must be > 0 m/s, got v_min={low[0]}")
        if low[1] < -90 or high[1] > 90:
            raise ValueError(f"goal mu must lie in [-90, 90] deg, got [{low[1]}, {high[1]}]")
        if low[2] < -180 or high[2] > 180:
            raise ValueError(f"goal chi must lie in [-180, 180] deg, got [{low[2]}, {high[2]}]")
        object.__setattr__(self, "low", tuple(float(x) for x in low))
        object.__setattr__(self, "high", tuple(float(x) for x in high))

    @property
    def low_array(self) -> np.ndarray:
        return np.asarray(self.low, dtype=np.float64)

    @property
    def high_array(self) -> np.ndarray:
        return np.asarray(self.high, dtype=np.float64)

    def contains(self, goal: np.ndarray, atol: float = 1e-6) -> np.ndarray:
        """Whether each goal (shape ``(..., 3)``) lies in the box, up to ``atol``."""
        g = np.asarray(goal, dtype=np.float64)
        return np.all((g >= self.low_array - atol) & (g <= self.high_array + atol), axis=-1)

    def sample(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform goals: shape ``(3,)`` if ``n`` is None, else ``(n, 3)``."""
        size = (3,) if n is None else (n, 3)
        return rng.uniform(self.low_array, self.high_array, size=size)


GOAL_SPACES: dict[str, GoalSpace] = {
    # the paper's Table 5a
    "easy": GoalSpace((150.0, -10.0, -30.0), (250.0, 10.0, 30.0), "easy"),
    # the FlyCraft reference code's intermediate setting
    "medium": GoalSpace((150.0, -30.0, -60.0), (250.0, 30.0, 60.0), "medium"),
    # the paper's Table 5b, used for all main results
    "hard": GoalSpace((100.0, -85.0, -170.0), (300.0, 85.0, 170.0), "hard"),
}
"""the named goal spaces"""


def get_goal_space(spec: str | GoalSpace | Sequence[Sequence[float]] | dict) -> GoalSpace:
    """A goal space from a name (``easy``, ``medium``, ``hard``), a :class:`GoalSpace`,
    a pair ``(low, high)`` or a dict ``{"low": [...], "high": [...]}``."""
    if isinstance(spec, GoalSpace):
        return spec
    if isinstance(spec, str):
        if spec not in GOAL_SPACES:
            raise ValueError(f"unknown goal space {spec!r}; allowed: {sorted(GOAL_SPACES)} or a (low, high) box")
        return GOAL_SPACES[spec]
    if isinstance(spec, dict):
        if set(spec) - {"low", "high", "name"} or not {"low", "high"} <= set(spec):
            raise ValueError(f"a goal-space dict needs exactly the keys low, high (and optionally name), got {sorted(spec)}")
        return GoalSpace(tuple(spec["low"]), tuple(spec["high"]), spec.get("name", "custom"))
    try:
        low, high = spec  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"goal space must be a name, a GoalSpace or a (low, high) pair, got {spec!r}") from None
    return GoalSpace(tuple(low), tuple(high))


def wrap_deg(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles in degrees to ``[-180, 180)``."""
    return (np.asarray(angle, dtype=np.float64) + 180.0) % 360.0 - 180.0


def direction(mu_deg: np.ndarray, chi_deg: np.ndarray) -> np.ndarray:
    """Unit velocity direction for flight-path elevation ``mu`` and azimuth ``chi`` (shape ``(..., 3)``)."""
    mu = np.radians(mu_deg)
    chi = np.radians(chi_deg)
    cm = np.cos(mu)
    return np.stack([cm * np.cos(chi), cm * np.sin(chi), np.sin(mu)], axis=-1)


def direction_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle [deg] between the velocity directions of goals ``a`` and ``b`` (shape ``(..., 3)``).

    Computed as ``atan2(|u x w|, u . w)``, which is accurate for small angles (arccos is not).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    u = direction(a[..., 1], a[..., 2])
    w = direction(b[..., 1], b[..., 2])
    cross = np.linalg.norm(np.cross(u, w), axis=-1)
    dot = np.sum(u * w, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


@dataclass(frozen=True)
class DistanceParams:
    """Weights and scales of the goal distance (paper appendix A.3, Table 5)."""

    w_v: float = 0.5
    """weight of the speed error"""
    w_d: float = 0.5
    """weight of the direction error"""
    sigma_v: float = 100.0
    """speed scale [m/s]"""
    sigma_d: float = 180.0
    """direction scale [deg]"""


def goal_distance(achieved: np.ndarray, desired: np.ndarray, params: DistanceParams = DistanceParams()) -> np.ndarray:
    """``d = w_v |v - v_g| / sigma_v + w_d angle(v, v_g) / sigma_d`` (appendix A.3), vectorised."""
    a = np.asarray(achieved, dtype=np.float64)
    b = np.asarray(desired, dtype=np.float64)
    dv = np.abs(a[..., 0] - b[..., 0])
    return params.w_v * dv / params.sigma_v + params.w_d * direction_angle_deg(a, b) / params.sigma_d


def goal_difficulty(
    goals: np.ndarray,
    space: GoalSpace,
    *,
    start: tuple[float, float, float] = (200.0, 0.0, 0.0),
    alpha: tuple[float, float, float] = (0.1, 0.1, 0.1),
) -> np.ndarray:
    """Goal difficulty of the paper's appendix A.4 (eq. 6-7), vectorised over goals ``(..., 3)``.

    ``d_x = alpha_x + (1 - alpha_x) |x_g - x_0| / |x_max - x_min|`` per axis (the azimuth error
    wrapped to [-180, 180)), and the difficulty is the product ``d_v * d_mu * d_chi``. ``start``
    is the initial velocity vector (v_0, mu_0, chi_0) and ``alpha`` the base values, which the
    paper leaves unspecified (0.1 here).
    """
    g = np.asarray(goals, dtype=np.float64)
    x0 = np.asarray(start, dtype=np.float64)
    al = np.asarray(alpha, dtype=np.float64)
    span = np.maximum(space.high_array - space.low_array, 1e-12)
    err = np.abs(g - x0)
    err[..., 2] = np.abs(wrap_deg(g[..., 2] - x0[2]))
    per_axis = al + (1.0 - al) * err / span
    return np.prod(per_axis, axis=-1)


def goal_distance_scalar(
    v: float, mu: float, chi: float, vg: float, mug: float, chig: float, params: DistanceParams = DistanceParams()
) -> float:
    """:func:`goal_distance` for one pair of goals, in plain ``math`` (:func:`distance_to` the
    goal, evaluated once)."""
    return distance_to(vg, mug, chig, params)(v, mu, chi)

def distance_to(
    vg: float, mug: float, chig: float, params: DistanceParams = DistanceParams()
) -> Callable[[float, float, float], float]:
    """The distance ``d`` of appendix A.3 to the goal ``(vg, mug, chig)`` as a function of
    ``(v, mu, chi)`` (plain floats), with the goal's unit vector computed once: the env's
    per-step distance to its episode's goal (:func:`goal_distance`, vectorised, agrees with it)."""
    r = math.pi / 180.0
    cg, sg = math.cos(mug * r), math.sin(mug * r)
    w0, w1, w2 = cg * math.cos(chig * r), cg * math.sin(chig * r), sg
    w_v, w_d, sigma_v, sigma_d = params.w_v, params.w_d, params.sigma_v, params.sigma_d
    cos, sin, atan2, sqrt, degrees = math.cos, math.sin, math.atan2, math.sqrt, math.degrees

    def distance(v: float, mu: float, chi: float) -> float:
        cm, sm = cos(mu * r), sin(mu * r)
        u0, u1 = cm * cos(chi * r), cm * sin(chi * r)
        cx = u1 * w2 - sm * w1
        cy = sm * w0 - u0 * w2
        cz = u0 * w1 - u1 * w0
        dot = u0 * w0 + u1 * w1 + sm * w2
        angle = degrees(atan2(sqrt(cx * cx + cy * cy + cz * cz), dot))
        return w_v * abs(v - vg) / sigma_v + w_d * angle / sigma_d

    return distance
