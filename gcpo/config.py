"""Typed parameter sections, validated once, up front.

Every stage reads its section of ``params.yaml`` through :func:`load_section`, which turns the
mapping into a frozen dataclass and stops at the first problem with one line naming the key,
the value and what is allowed (:class:`ParamsError`). Constraints live in each field's metadata
(``spec(...)``); the field's ``help`` says what it means.
"""

from __future__ import annotations

import dataclasses
import os
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping, TypeVar

import yaml

from gcpo.compute import BACKENDS
from gcpo.curriculum.samplers import SAMPLER_NAMES
from gcpo.demos.pid import DEMONSTRATORS
from gcpo.envs.goals import GOAL_SPACES

T = TypeVar("T")


class ParamsError(ValueError):
    """A parameter is unknown, of the wrong type or out of range."""


def spec(
    default: Any = dataclasses.MISSING,
    help: str = "",
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with a help line and range/choice constraints."""
    meta = {"help": help, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices}
    if default_factory is not dataclasses.MISSING:
        return field(default_factory=default_factory, metadata=meta)
    return field(default=default, metadata=meta)


def _allowed(meta: Mapping[str, Any]) -> str:
    parts = []
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if meta.get("gt") is not None:
        parts.append(f"> {meta['gt']}")
    if meta.get("ge") is not None:
        parts.append(f">= {meta['ge']}")
    if meta.get("lt") is not None:
        parts.append(f"< {meta['lt']}")
    if meta.get("le") is not None:
        parts.append(f"<= {meta['le']}")
    return " and ".join(parts)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp)).replace("typing.", "")


def _coerce(value: Any, tp: Any, key: str, complete: bool = False) -> Any:
    """Check ``value`` against the annotation ``tp``; return it (ints accepted for floats)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, key, complete)
            except ParamsError as e:
                errors.append(e)
        options = [a for a in args if a is not type(None)]
        if len(options) == 1 and errors and "has the wrong type" not in str(errors[0]):
            raise errors[0]  # the type fits, its shape does not (e.g. a list of the wrong length): say so
        raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: {' or '.join(_type_name(a) for a in args)}")
    if origin is Literal:
        if value not in args:
            raise ParamsError(f"{key} = {value!r} is not allowed; allowed: one of {', '.join(repr(a) for a in args)}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: a list")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ParamsError(f"{key} = {value!r} must have exactly {len(args)} entries")
            return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        out = [_coerce(v, inner, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: a mapping of {_type_name(tp)} keys")
        return parse(tp, value, prefix=key, complete=complete)
    if tp is Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: a number")
        if value != value or value in (float("inf"), float("-inf")):
            raise ParamsError(f"{key} = {value!r} is not allowed; allowed: a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ParamsError(f"{key} = {value!r} has the wrong type; allowed: a string")
        return value
    raise TypeError(f"unsupported parameter type {tp!r} for {key}")  # a programming error


def _check_range(value: Any, meta: Mapping[str, Any], key: str) -> None:
    if value is None:
        return
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ParamsError(f"{key} = {value!r} is not allowed; allowed: {_allowed(meta)}")
    vals = value if isinstance(value, (list, tuple)) else [value]
    for v in vals:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        bad = (
            (meta.get("gt") is not None and not v > meta["gt"])
            or (meta.get("ge") is not None and not v >= meta["ge"])
            or (meta.get("lt") is not None and not v < meta["lt"])
            or (meta.get("le") is not None and not v <= meta["le"])
        )
        if bad:
            raise ParamsError(f"{key} = {value!r} is out of range; allowed: {_allowed(meta)}")


def parse(cls: type[T], data: Mapping[str, Any] | None, *, prefix: str = "", complete: bool = False) -> T:
    """Build the dataclass ``cls`` from ``data``, validating every key (recursively).

    ``complete``: every key must be given (how a params file is read: no effective value may
    come from a default the file does not show); otherwise missing keys take the field defaults
    (for library use and partial overrides)."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise ParamsError(f"{prefix or cls.__name__} must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        k = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ParamsError(f"{k} is not a known key; allowed: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in data:
            if complete or (f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING):
                raise ParamsError(f"{key} is missing; it is required ({f.metadata.get('help', '')})")
            continue
        value = _coerce(data[name], hints[name], key, complete)
        _check_range(value, f.metadata, key)
        kwargs[name] = value
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if callable(check):
        check(prefix)
    return obj


def to_dict(obj: Any) -> Any:
    """A dataclass (recursively) as plain dicts/lists, e.g. to write into metrics."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj


class ParamsFile(dict):
    """The sections of a params file, with the file's path (for messages)."""

    path: str = "params.yaml"


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (YAML would keep the last)."""


def _construct_unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    out: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in out:
            mark = key_node.start_mark
            raise ParamsError(f"{mark.name}: key {key!r} is given twice (line {mark.line + 1}); allowed: each key once")
        out[key] = loader.construct_object(value_node, deep=deep)
    return out


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)


def read_params(path: str | Path = "params.yaml") -> ParamsFile:
    """The whole params file as a mapping of sections; any problem reading it is one
    :class:`ParamsError` line naming the file (missing, a directory, not text, not YAML, a key
    given twice, not a mapping, an unknown section)."""
    p = Path(path)
    if not p.exists():
        raise ParamsError(f"params file {str(p)!r} does not exist")
    if not p.is_file():
        raise ParamsError(f"params file {str(p)!r} is not a file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ParamsError(f"params file {str(p)!r} cannot be read as UTF-8 text ({type(e).__name__})") from None
    try:
        loader = _UniqueKeyLoader(text)
        loader.name = str(p)
        try:
            data = loader.get_single_data()
        finally:
            loader.dispose()
    except ParamsError:
        raise
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or type(e).__name__
        raise ParamsError(f"params file {str(p)!r} is not valid YAML{where}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ParamsError(f"params file {str(p)!r} must hold a mapping of sections, got {type(data).__name__}")
    unknown = sorted(str(k) for k in data if k not in SECTION_NAMES)
    if unknown:
        raise ParamsError(f"{unknown[0]} in {p} is not a known section; allowed: {', '.join(SECTION_NAMES)}")
    out = ParamsFile(data)
    out.path = str(p)
    return out


def load_section(cls: type[T], name: str, path: str | Path = "params.yaml", params: Mapping[str, Any] | None = None) -> T:
    """Parse and validate one section of the params file: every key must be given."""
    data = read_params(path) if params is None else params
    where = getattr(data, "path", str(path))
    if name not in data:
        raise ParamsError(f"{name} is missing from {where}; it is a required section")
    return parse(cls, data[name], prefix=name, complete=True)


# ============================================================================ the sections
GOAL_SPACE_NAMES: tuple[str, ...] = tuple(GOAL_SPACES)
"""the named goal spaces, from :data:`gcpo.envs.goals.GOAL_SPACES`"""
DEMONSTRATOR_NAMES: tuple[str, ...] = DEMONSTRATORS
"""the PID demonstrators, from :data:`gcpo.demos.pid.DEMONSTRATORS` (and ``SAMPLER_NAMES`` from
:data:`gcpo.curriculum.samplers.SAMPLER_NAMES`)"""
LR_SCHEDULES = ("constant", "linear")
MAX_EPISODE_STEPS = 100_000
"""the largest episode cap accepted (the reference's demonstrations use 1200)"""
TASK_NAMES: tuple[str, ...] = ("vvc", "reach", "pointmaze")
"""``env.task``'s choices (:data:`gcpo.tasks.TASKS`, named here so that reading params imports no simulator)"""
MAX_FRAME_STACK = 32
"""the most states the policy may see (its input grows by 11 features per state)"""
SECTION_NAMES = (
    "seeds", "env", "collect_demos", "refine_demos", "pretrain_bc", "warmup_value", "train_gcpo",
    "train_sac_her_mega", "evaluate", "compute",
)
"""the top-level keys of a params file; each is required"""


def _check_rollout(prefix: str, n_envs: int, n_steps: int, batch_size: int) -> None:
    """An SB3 on-policy rollout of ``n_envs * n_steps`` transitions cut into minibatches of
    ``batch_size``: SB3 needs at least 2 transitions and (advantages are normalised per
    minibatch) minibatches of at least 2."""
    size = n_envs * n_steps
    if size < 2:
        raise ParamsError(
            f"{prefix}.n_envs * {prefix}.n_steps = {n_envs} * {n_steps} = {size}; allowed: >= 2 transitions per rollout"
        )
    if not 2 <= batch_size <= size:
        raise ParamsError(
            f"{prefix}.batch_size = {batch_size} does not fit a rollout of n_envs * n_steps = {size}; "
            f"allowed: 2 <= batch_size <= {size}"
        )


@dataclass(frozen=True)
class EnvParams:
    """``env``: the task every learning stage trains and evaluates on (paper Table 5).

    ``task`` picks the goal-conditioned problem (:mod:`gcpo.tasks`): ``vvc``, the F-16, or
    ``reach`` / ``pointmaze`` (paper appendix D). For those two, ``reward_type`` (MR: the env's
    own; NMR: its path condition), ``max_episode_steps`` (their T_max) and ``gamma`` are theirs;
    ``goal_space``, ``delta`` and ``n_r`` are the F-16's only, and ``frame_stack`` must be 1."""

    task: str = spec("vvc", "the task: vvc (the F-16) | reach (PandaReach) | pointmaze (PointMaze large)",
                     choices=TASK_NAMES)
    goal_space: str = spec("hard", "desired goal space", choices=GOAL_SPACE_NAMES)
    reward_type: str = spec("NMR", "Markovian (MR, eq. 4) or non-Markovian (NMR, eq. 5) reward", choices=("MR", "NMR"))
    delta: float = spec(0.058, "success tolerance on the goal distance", gt=0.0)
    n_r: int = spec(10, "steps the NMR looks back on", ge=1)
    max_episode_steps: int = spec(400, "episode cap T_max", ge=1, le=MAX_EPISODE_STEPS)
    gamma: float = spec(
        0.995, "the task's one discount: the failure penalty's remaining-horizon sum and every learner's "
        "(PPO, the value warm-up, refinement, SAC)", gt=0.0, lt=1.0,
    )
    frame_stack: int = spec(
        1, "states the policy sees, newest first (paper appendix F; 1: the current state only): BC, the "
        "value warm-up, GCPO, SAC+HER+MEGA and the evaluations; never the demonstrations or their refinement",
        ge=1, le=MAX_FRAME_STACK,
    )

    @property
    def is_vvc(self) -> bool:
        """Whether the task is the F-16's (every other task is one of :mod:`gcpo.tasks`)."""
        return self.task == "vvc"

    def validate(self, prefix: str) -> None:
        if not self.is_vvc:
            if self.frame_stack != 1:
                raise ParamsError(
                    f"{prefix}.frame_stack = {self.frame_stack} with {prefix}.task = {self.task!r}: frame stacking is "
                    f"the F-16's (paper appendix F); allowed: 1"
                )
            if self.max_episode_steps < 3:
                raise ParamsError(f"{prefix}.max_episode_steps = {self.max_episode_steps} with {prefix}.task = "
                                  f"{self.task!r}; allowed: >= 3")
            return
        if self.n_r > self.max_episode_steps:
            raise ParamsError(
                f"{prefix}.n_r = {self.n_r} exceeds {prefix}.max_episode_steps = {self.max_episode_steps}: "
                f"NMR success would be impossible; allowed: n_r <= max_episode_steps"
            )

    def env_kwargs(self, **override: Any) -> dict[str, Any]:
        """The keyword arguments of :class:`gcpo.envs.VelocityVectorControlEnv` for this task;
        ``override`` replaces some (the demonstrations' own goal space, reward and T_max).
        ``frame_stack`` is there only when it is not 1 (the env's default), so that the kwargs of
        the default task, which some outputs record, stay what they were before the key existed.
        For a task of :mod:`gcpo.tasks` they are ``task``, ``reward_type`` and ``max_episode_steps``
        (:func:`gcpo.tasks.make_goal_env`); ``override`` may replace the last two."""
        if not self.is_vvc:
            task_kw: dict[str, Any] = {"task": self.task, "reward_type": self.reward_type,
                                       "max_episode_steps": self.max_episode_steps}
            unknown = set(override) - {"reward_type", "max_episode_steps", "frame_stack", "goal_space"}
            if unknown:
                raise TypeError(f"unknown env keyword(s) {sorted(unknown)}")
            task_kw.update({k: v for k, v in override.items() if k in task_kw})
            return task_kw
        kw: dict[str, Any] = {
            "goal_space": self.goal_space,
            "reward_type": self.reward_type,
            "delta": self.delta,
            "n_r": self.n_r,
            "max_episode_steps": self.max_episode_steps,
            "gamma": self.gamma,
            "frame_stack": self.frame_stack,
        }
        unknown = set(override) - set(kw)
        if unknown:
            raise TypeError(f"unknown env keyword(s) {sorted(unknown)}")
        kw.update(override)
        if kw["frame_stack"] == 1:
            del kw["frame_stack"]
        return kw


@dataclass(frozen=True)
class GridParams:
    """A regular goal grid: ``[min, max, step]`` per axis, both ends included ((max - min) must be
    a whole number of steps)."""

    v: tuple[float, float, float] = spec((100.0, 300.0, 20.0), "airspeed [m/s]: min, max, step")
    mu: tuple[float, float, float] = spec((-80.0, 80.0, 10.0), "flight-path elevation [deg]: min, max, step")
    chi: tuple[float, float, float] = spec((-170.0, 170.0, 20.0), "flight-path azimuth [deg]: min, max, step")

    def validate(self, prefix: str) -> None:
        for axis in ("v", "mu", "chi"):
            lo, hi, step = getattr(self, axis)
            key = f"{prefix}.{axis}"
            if step <= 0:
                raise ParamsError(f"{key} = {[lo, hi, step]} has step {step}; allowed: step > 0")
            if lo > hi:
                raise ParamsError(f"{key} = {[lo, hi, step]} has min {lo} > max {hi}; allowed: min <= max")
            n = (hi - lo) / step
            if abs(n - round(n)) > 1e-6:
                raise ParamsError(
                    f"{key} = {[lo, hi, step]}: max - min = {hi - lo:g} is not a whole number of steps {step:g}, "
                    f"so the max would be left out; allowed: (max - min) a multiple of step"
                )
            if round(n) + 1 > 100_000:
                raise ParamsError(f"{key} = {[lo, hi, step]} has {round(n) + 1} points; allowed: at most 100000 per axis")


@dataclass(frozen=True)
class CollectParams:
    """``collect_demos``: PID demonstrations on a goal grid (paper appendix A.5). The success
    tolerance, NMR look-back and discount are the task's (``env``)."""

    seed: int = spec(0, "seed of the stage", ge=0)
    demonstrator: str = spec("energy", "which PID demonstrator flies the grid", choices=DEMONSTRATOR_NAMES)
    goal_space: str = spec("hard", "goal space the grid must lie in", choices=GOAL_SPACE_NAMES)
    reward_type: str = spec("NMR", "success criterion of a demonstration", choices=("MR", "NMR"))
    max_episode_steps: int = spec(
        1200, "episode cap for demonstrations (the reference used 1200)", ge=1, le=MAX_EPISODE_STEPS
    )
    grid: GridParams = spec(default_factory=GridParams, help="the goal grid")
    mirror: bool = spec(True, "add chi-mirrored trajectories where they succeed and are shorter")
    task_goals: int = spec(
        1000, "goals the demonstrator of a task of gcpo.tasks flies for D^0 (env.task reach or pointmaze; "
        "the paper's 1000), drawn from the task's desired goals", ge=2, le=1_000_000,
    )
    n_workers: int = spec(0, "worker processes (0 = every core); speed only: the same bytes for any value", ge=0)
    chunk_size: int = spec(128, "goals per resumable chunk; speed only: the same bytes for any value", ge=1)

    def validate(self, prefix: str) -> None:
        space = GOAL_SPACES[self.goal_space]
        for i, axis in enumerate(("v", "mu", "chi")):
            lo, hi, _ = getattr(self.grid, axis)
            if lo < space.low[i] - 1e-9 or hi > space.high[i] + 1e-9:
                raise ParamsError(
                    f"{prefix}.grid.{axis} = {list(getattr(self.grid, axis))} leaves the {self.goal_space} goal space; "
                    f"allowed: within [{space.low[i]}, {space.high[i]}]"
                )

    def env_kwargs(self, env: EnvParams) -> dict[str, Any]:
        """The demonstrations' env: the task's ``env`` with this section's goal space, reward and T_max
        (a task of :mod:`gcpo.tasks`: its reward and T_max)."""
        if not env.is_vvc:
            if self.max_episode_steps < 3:
                raise ParamsError(f"collect_demos.max_episode_steps = {self.max_episode_steps} with env.task = "
                                  f"{env.task!r}; allowed: >= 3")
            return env.env_kwargs(reward_type=self.reward_type, max_episode_steps=self.max_episode_steps)
        if env.n_r > self.max_episode_steps:
            raise ParamsError(
                f"env.n_r = {env.n_r} exceeds collect_demos.max_episode_steps = {self.max_episode_steps}: "
                f"NMR success would be impossible; allowed: n_r <= max_episode_steps"
            )
        return env.env_kwargs(  # the PID flies the current state: no frame stacking
            goal_space=self.goal_space, reward_type=self.reward_type, max_episode_steps=self.max_episode_steps,
            frame_stack=1,
        )


SPEED_KNOBS: dict[str, tuple[str, ...]] = {
    "collect_demos": ("n_workers", "chunk_size"),
    "refine_demos": ("n_workers", "chunk_size"),
    "evaluate": ("n_envs",),
    "compute": ("backend", "address", "cpus_per_task", "env_workers"),  # the whole section
}
"""keys that change how fast a stage runs, never what it writes: no stage declares them as a
DVC param, and no output records them (tests/test_speed_knobs.py)"""


TASK_KEYS: dict[str, tuple[str, ...]] = {"collect_demos": ("task_goals",)}
"""keys read only for a task of :mod:`gcpo.tasks` (``env.task`` not ``vvc``): the F-16's outputs
never record them"""


def outcome_dict(obj: Any, section: str, task: str = "vvc") -> dict[str, Any]:
    """:func:`to_dict` of a section without its :data:`SPEED_KNOBS` (what outputs may record), and
    on the F-16 (``task`` vvc) without its :data:`TASK_KEYS`."""
    d = to_dict(obj)
    for k in SPEED_KNOBS.get(section, ()) + (TASK_KEYS.get(section, ()) if task == "vvc" else ()):
        d.pop(k, None)
    return d


def grid_axis(lo: float, hi: float, step: float) -> "list[float]":
    """The points ``lo, lo + step, ...`` up to ``hi`` (included when on the grid)."""
    n = int(round((hi - lo) / step + 1e-9)) if hi > lo else 0
    pts = [lo + i * step for i in range(n + 1)]
    return [p for p in pts if p <= hi + 1e-9]


def make_grid(grid: GridParams) -> "Any":
    """All goals of the grid, shape ``(n, 3)``, ordered v-major, then mu, then chi."""
    import numpy as np

    axes = [grid_axis(*getattr(grid, a)) for a in ("v", "mu", "chi")]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1).astype(np.float64)


@dataclass(frozen=True)
class BCFitParams:
    """How imitation's BC fits a policy (paper Table 6a); ``refine_demos.bc``."""

    batch_size: int = spec(2048, "minibatch size", ge=1)
    epochs: int = spec(40, "training epochs", ge=1)
    lr: float = spec(1e-3, "Adam learning rate", gt=0.0)
    ent_weight: float = spec(1e-2, "entropy bonus weight", ge=0.0)
    l2_weight: float = spec(0.0, "L2 weight-decay weight", ge=0.0)
    val_fraction: float = spec(0.1, "fraction of trajectories held out for validation", ge=0.0, lt=1.0)
    eval_goals: int = spec(200, "goals of the quick success evaluation of the BC policy (0 = none)", ge=0)


@dataclass(frozen=True)
class GoalFilterParams:
    """Which demonstrations to keep by their goal: per axis ``null`` (any goal) or ``[min, max]``
    (both ends included; ``chi: [90, 90]`` is the paper's D_[chi=90], appendix E.1)."""

    v: tuple[float, float] | None = spec(None, "airspeed goal range [m/s], or null for any")
    mu: tuple[float, float] | None = spec(None, "flight-path elevation goal range [deg], or null for any")
    chi: tuple[float, float] | None = spec(None, "flight-path azimuth goal range [deg], or null for any")

    def validate(self, prefix: str) -> None:
        for axis in ("v", "mu", "chi"):
            r = getattr(self, axis)
            if r is not None and r[0] > r[1]:
                raise ParamsError(
                    f"{prefix}.{axis} = {list(r)} has min {r[0]:g} > max {r[1]:g}; allowed: null or [min, max], min <= max"
                )

    @property
    def active(self) -> bool:
        """Whether any axis is restricted."""
        return any(getattr(self, a) is not None for a in ("v", "mu", "chi"))

    def keep(self, goals: "Any") -> "Any":
        """A bool mask over goals ``(N, 3)``: inside every given range."""
        import numpy as np

        g = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
        mask = np.ones(len(g), dtype=bool)
        for i, axis in enumerate(("v", "mu", "chi")):
            r = getattr(self, axis)
            if r is not None:
                mask &= (g[:, i] >= r[0]) & (g[:, i] <= r[1])
        return mask


@dataclass(frozen=True)
class BCParams(BCFitParams):
    """``pretrain_bc``: behavioural cloning with imitation's BC on one demonstration set.

    The demonstrations used are, in this order: those of ``demos`` whose goal passes ``goals``,
    then a random ``fraction`` of them, then ``count`` of those drawn at random (all without
    replacement, from the stage's seed; the defaults keep every demonstration)."""

    demos: int = spec(0, "which demonstration set D^k to train on (0 = the PID's)", ge=0)
    fraction: float = spec(1.0, "fraction of the demonstrations used (10/50/100 % ablation)", gt=0.0, le=1.0)
    count: int = spec(0, "how many demonstrations to use, drawn after the filter and fraction (0 = all)", ge=0)
    goals: GoalFilterParams = spec(
        default_factory=GoalFilterParams, help="keep only demonstrations whose goal lies in these ranges"
    )


@dataclass(frozen=True)
class WarmupParams:
    """``warmup_value``: train the value net with the policy frozen (paper appendix C)."""

    max_steps: int = spec(200_000, "step budget [env steps]; at least two rounds (one measured, one trained)", ge=1)
    lr: float = spec(1e-3, "value learning rate", gt=0.0)
    patience: int = spec(3, "rounds without explained-variance gain before stopping", ge=1)
    min_delta: float = spec(0.005, "explained-variance gain that counts as progress", ge=0.0)
    n_envs: int = spec(16, "parallel envs in one DummyVecEnv", ge=1)
    n_steps: int = spec(256, "rollout steps per env and round", ge=1)
    batch_size: int = spec(1024, "minibatch size", ge=1)
    n_epochs: int = spec(5, "epochs per round", ge=1)
    gae_lambda: float = spec(0.95, "GAE lambda of the value targets", ge=0.0, le=1.0)
    max_grad_norm: float = spec(0.5, "gradient clipping norm of the value updates", gt=0.0)
    log_std: float = spec(-1.6, "policy log-std for online learning (BC leaves a tiny one)", ge=-5.0, le=1.0)
    reward_scale: float = spec(0.01, "reward multiplier seen by the learner", gt=0.0)
    use_sde: bool = spec(False, "gSDE exploration of the frozen policy's rollouts; false: SB3's diagonal noise")
    sde_sample_freq: int = spec(-1, "gSDE: env steps between noise redraws (-1: once per rollout)", ge=-1)

    def validate(self, prefix: str) -> None:
        _check_rollout(prefix, self.n_envs, self.n_steps, self.batch_size)
        need = 2 * self.n_envs * self.n_steps
        if self.max_steps < need:
            raise ParamsError(
                f"{prefix}.max_steps = {self.max_steps} leaves no round to train the value net; "
                f"allowed: >= 2 * n_envs * n_steps = {need}"
            )


@dataclass(frozen=True)
class PPOParams:
    """KL-regularised PPO (paper eq. 3, Table 6b; budgets sized for 2 CPU cores). Its discount is
    the task's (``env.gamma``)."""

    total_steps: int = spec(2_000_000, "training budget [env steps]", ge=1)
    n_envs: int = spec(16, "parallel envs in one DummyVecEnv", ge=1)
    n_steps: int = spec(256, "rollout steps per env per update", ge=1)
    batch_size: int = spec(1024, "minibatch size", ge=1)
    n_epochs: int = spec(5, "epochs per update", ge=1)
    lr: float = spec(3e-4, "Adam learning rate (the initial one under a linear schedule)", gt=0.0)
    lr_schedule: str = spec("constant", "learning-rate schedule: constant, or linear from lr to 0 over total_steps",
                            choices=LR_SCHEDULES)
    gae_lambda: float = spec(0.95, "GAE lambda", ge=0.0, le=1.0)
    clip_range: float = spec(0.2, "PPO clip range", gt=0.0)
    ent_coef: float = spec(0.0, "entropy coefficient", ge=0.0)
    vf_coef: float = spec(0.5, "value-loss coefficient", ge=0.0)
    max_grad_norm: float = spec(0.5, "gradient clipping norm", gt=0.0)
    kl_coef: float = spec(1e-3, "lambda: weight of KL(pi_0 || pi) in the loss", ge=0.0, le=1.0)
    log_std: float = spec(-1.6, "log of the initial action std (also the reference's)", ge=-5.0, le=1.0)
    reward_scale: float = spec(0.01, "reward multiplier seen by the learner", gt=0.0)
    use_sde: bool = spec(False, "gSDE: exploration noise as a function of the state, redrawn per rollout (paper: True)")
    sde_sample_freq: int = spec(-1, "gSDE: env steps between noise redraws (-1: once per rollout)", ge=-1)

    def validate(self, prefix: str) -> None:
        _check_rollout(prefix, self.n_envs, self.n_steps, self.batch_size)


@dataclass(frozen=True)
class CurriculumParams:
    """Online self-curriculum (paper Algorithm 1, appendix B)."""

    sampler: str = spec("mega", "behavioural-goal transform f", choices=SAMPLER_NAMES)
    n_eval_goals: int = spec(32, "N: goals per online evaluation, uniform on the desired space", ge=1)
    eval_freq: int = spec(100_000, "env steps between online evaluations", ge=1)
    kappa: float = spec(0.9, "weight decay of historically achieved goals per evaluation", gt=0.0, le=1.0)
    n_components: int = spec(3, "Gaussian-mixture components", ge=1)
    min_goals: int = spec(10, "achieved goals needed before the mixture is fitted", ge=1)
    n_candidates: int = spec(20, "M: MEGA's generate-and-test candidates", ge=1)
    candidates: str = spec(
        "mixture", "where MEGA's M candidates come from: the fitted mixture, or the buffered achieved goals "
        "(by weight; the original MEGA's replay buffer, the paper's supp(p_ag))", choices=("mixture", "buffer"),
    )
    reg_covar: float = spec(1e-3, "covariance regularisation (normalised goal space)", gt=0.0)

    def validate(self, prefix: str) -> None:
        if self.min_goals < self.n_components:
            raise ParamsError(
                f"{prefix}.min_goals = {self.min_goals} is below {prefix}.n_components = {self.n_components}: "
                f"a mixture needs at least one goal per component; allowed: min_goals >= n_components"
            )


@dataclass(frozen=True)
class TrainParams:
    """``train_gcpo``: KL-PPO with the self-curriculum from the warmed-up policy."""

    ppo: PPOParams = spec(default_factory=PPOParams, help="KL-regularised PPO")
    curriculum: CurriculumParams = spec(default_factory=CurriculumParams, help="self-curriculum")
    checkpoints: tuple[int, ...] = spec(
        (), "budgets [env steps] at which the policy is also kept (a budget curve from one run; each is the "
        "policy a run with that total_steps ends with, under a constant lr_schedule)", ge=1,
    )

    def validate(self, prefix: str) -> None:
        c = list(self.checkpoints)
        if c != sorted(set(c)):
            raise ParamsError(f"{prefix}.checkpoints = {c} is not strictly increasing; allowed: increasing budgets, "
                              f"each given once")
        if c and c[-1] >= self.ppo.total_steps:
            raise ParamsError(f"{prefix}.checkpoints = {c} reaches {prefix}.ppo.total_steps = {self.ppo.total_steps} "
                              f"(the final policy); allowed: budgets < total_steps")
        if c and self.ppo.lr_schedule != "constant":
            raise ParamsError(f"{prefix}.checkpoints = {c} with {prefix}.ppo.lr_schedule = {self.ppo.lr_schedule!r}: "
                              f"a checkpoint is a shorter run's policy only at a constant learning rate; "
                              f"allowed: [] or lr_schedule 'constant'")


@dataclass(frozen=True)
class RefineParams:
    """``refine_demos``: IRPO-style refinement D^0 -> D^1 -> ... -> D^K. Each iteration runs BC
    (``bc``), the value warm-up (``warmup``) and KL-PPO (``ppo``) with goals uniform on the
    desired space, evaluated online on ``eval_goals`` goals at its start and end, then rolls the
    policy out on every grid goal of ``collect_demos``."""

    seed: int = spec(0, "seed of the stage", ge=0)
    iterations: int = spec(1, "number of refinement iterations K (0 = none)", ge=0)
    bc: BCFitParams = spec(default_factory=lambda: BCFitParams(epochs=30, eval_goals=0), help="BC of each iteration")
    warmup: WarmupParams = spec(default_factory=WarmupParams, help="value warm-up of each iteration")
    ppo: PPOParams = spec(default_factory=lambda: PPOParams(total_steps=1_000_000), help="KL-PPO of each iteration")
    eval_goals: int = spec(32, "goals of the KL-PPO's online evaluations (at its start and its end)", ge=1)
    mirror: bool = spec(True, "mirror-augment each D^k")
    n_workers: int = spec(0, "rollout worker processes (0 = every core); speed only", ge=0)
    chunk_size: int = spec(128, "goals per resumable rollout chunk; speed only", ge=1)


@dataclass(frozen=True)
class SACParams:
    """``train_sac_her_mega``: the SAC + HER + MEGA baseline (trained on the Markovian reward;
    its discount is the task's, ``env.gamma``)."""

    total_steps: int = spec(150_000, "training budget [env steps]", ge=1)
    n_envs: int = spec(4, "parallel envs", ge=1)
    learning_starts: int = spec(5_000, "random steps before learning", ge=0)
    batch_size: int = spec(512, "minibatch size", ge=1)
    train_freq: int = spec(4, "env steps (per env) between updates", ge=1)
    gradient_steps: int = spec(1, "gradient steps per update", ge=1)
    lr: float = spec(3e-4, "learning rate", gt=0.0)
    n_sampled_goal: int = spec(4, "HER relabelled goals per transition", ge=0)
    refit_every: int = spec(5_000, "steps between MEGA refits on the replay buffer", ge=1)
    n_candidates: int = spec(20, "MEGA candidates M", ge=1)


@dataclass(frozen=True)
class EvaluateParams:
    """``evaluate``: every policy on one fixed, seeded set of goals."""

    seed: int = spec(12345, "seed of the evaluation goals", ge=0)
    n_goals: int = spec(1000, "goals drawn uniformly from the desired space", ge=1)
    n_envs: int = spec(16, "envs stepped in one batch; speed only: the same results for any value", ge=1)


_RAY_ADDRESS = re.compile(r"^(ray://)?[^\s:/]+:(\d{1,5})$")


@dataclass(frozen=True)
class ComputeParams:
    """``compute``: where the work of every stage runs (:mod:`gcpo.compute`); speed only: no stage
    declares it as a DVC param and no output depends on it (the same bytes on every backend)."""

    backend: str = spec(
        "local", "local (processes on this machine) or ray (tasks on a Ray cluster)", choices=BACKENDS
    )
    address: str | None = spec(
        None, "ray: the cluster (null: a Ray instance started for the stage; 'auto': the cluster running on "
        "this machine; 'ray://host:10001' or 'host:6379')",
    )
    cpus_per_task: int = spec(1, "ray: CPUs each task (a seed's training, a chunk of goals) reserves", ge=1, le=1024)
    env_workers: int = spec(
        1, "env worker processes per training seed (1 = in the training process; 0 = the cores shared among "
        "the seeds)", ge=0, le=1024,
    )

    def validate(self, prefix: str) -> None:
        a = self.address
        if a is None or a == "auto":
            return
        m = _RAY_ADDRESS.match(a)
        if m is None or not 1 <= int(m.group(2)) <= 65535:
            raise ParamsError(
                f"{prefix}.address = {a!r} is not a Ray address; allowed: null, 'auto', 'host:port' or "
                f"'ray://host:port' (port 1..65535)"
            )

    def env_workers_for(self, n_replicates: int, cpus: int | None = None) -> int:
        """Env worker processes per training seed when ``n_replicates`` seeds train at once on
        ``cpus`` cores (default: this machine's): ``env_workers``, or for 0 the cores shared
        among the seeds (at least 1; on the ray backend, the ``cpus_per_task`` a seed's task holds)."""
        if n_replicates < 1:
            raise ValueError(f"n_replicates={n_replicates} must be >= 1")
        if self.env_workers > 0:
            return self.env_workers
        if self.backend == "ray":  # a seed's task holds cpus_per_task CPUs of the cluster
            return self.cpus_per_task
        cores = cpus if cpus is not None else (os.cpu_count() or 1)
        return max(1, cores // n_replicates)


def load_seeds(path: str | Path = "params.yaml", params: Mapping[str, Any] | None = None) -> list[int]:
    """The top-level ``seeds`` list (required): every learning stage runs once per seed."""
    data = read_params(path) if params is None else params
    if "seeds" not in data:
        where = getattr(data, "path", str(path))
        raise ParamsError(f"seeds is missing from {where}; it is required (a non-empty list of distinct integers >= 0)")
    seeds = data["seeds"]
    if not isinstance(seeds, list) or not seeds:
        raise ParamsError(f"seeds = {seeds!r} has the wrong type; allowed: a non-empty list of integers >= 0")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ParamsError(f"seeds = {seeds!r} holds {s!r}; allowed: integers >= 0")
    if len(set(seeds)) != len(seeds):
        raise ParamsError(f"seeds = {seeds!r} repeats a seed; allowed: distinct integers")
    return list(seeds)
