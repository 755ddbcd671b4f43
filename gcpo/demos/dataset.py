"""Demonstration sets: one on-disk format, loaded into a frozen :class:`DemoSet`.

On disk
-------
A demonstration set is a directory holding two files:

``demos.npz``
    An uncompressed NumPy ``.npz`` archive (readable with ``np.load``; no pickles) with the
    arrays below, written in this order with fixed zip timestamps, so the same set always has
    the same bytes. ``N`` trajectories of lengths ``T_i``, ``M = sum(T_i + 1)`` observation rows,
    ``K = sum(T_i) = M - N`` action rows, ``G`` goals tried. Trajectory i owns the observation rows
    ``offsets[i] : offsets[i+1]`` (``T_i + 1`` of them, reset to terminal observation) and the
    action rows ``offsets[i] - i : offsets[i+1] - i - 1`` (``T_i``):

    | array | shape | dtype | meaning |
    |-------|-------|-------|---------|
    | ``goal`` | (N, 3) | float64 | the pinned goal (v, mu, chi) of each trajectory |
    | ``length`` | (N,) | int64 | its number of steps ``T_i`` |
    | ``success`` | (N,) | bool | always True: only successes are demonstrations |
    | ``source`` | (N,) | int8 | who flew it, index into :data:`SOURCES` (0 pid, 1 mirror, 2 policy) |
    | ``iteration`` | (N,) | int64 | refinement iteration k of D^k that produced it |
    | ``offsets`` | (N+1,) | int64 | trajectory i's observation rows: ``offsets[i] : offsets[i+1]`` |
    | ``obs_observation`` | (M, 8) | float32 | the env's ``observation`` (phi, theta, psi, v, mu, chi, p, h) |
    | ``obs_achieved_goal`` | (M, 3) | float32 | the env's ``achieved_goal`` |
    | ``obs_desired_goal`` | (M, 3) | float32 | the env's ``desired_goal`` |
    | ``actions`` | (K, 4) | float32 | aileron, elevator, rudder, throttle, exactly as applied |
    | ``tried_goal`` | (G, 3) | float64 | every goal attempted |
    | ``tried_success`` | (G,) | bool | whether the set holds a demonstration for it |
    | ``tried_length`` | (G,) | int64 | that demonstration's length, else the failed attempt's length |
    | ``tried_reason`` | (G,) | int8 | ``success`` or the failure's termination reason, index into :data:`REASONS` |

``meta.json``
    ``format``/``version``, the ``content_hash`` (:meth:`DemoSet.content_hash`), the array
    dtypes and shapes, the code tables, the :meth:`DemoSet.summary` and free-form ``info``
    (e.g. the params that produced the set). :meth:`DemoSet.load` refuses a set whose arrays do
    not match its hash.

:meth:`DemoSet.save` writes the folder with :func:`gcpo.files.staged_dir` (a temporary sibling,
renamed into place), so an interrupted save never leaves a set that looks complete.

The packed layout
-----------------
Episodes are packed into arrays one way, here, for the sets and for the chunk files of a
collection (:mod:`gcpo.demos.collect`): the *trajectory arrays* ``goal``, ``length``,
``offsets``, ``obs_*`` and ``actions`` above (:func:`pack_trajectories`; :func:`trajectory`
reads one back) and the *tried record* ``tried_*`` (:func:`pack_tried`). A set adds
``success``, ``source`` and ``iteration``; a chunk (:func:`pack_episodes`,
:func:`unpack_episodes`) adds each episode's ``index``, ``seed`` and ``trajectory`` (the row of
its trajectory, -1 where only the outcome was kept).
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from gcpo.demos.rollout import REASON_CODE, REASONS, Episode, empty_trajectory
from gcpo.files import (
    InputError,
    MissingInputError,
    atomic_write,
    one_line,
    read_json,
    staged_dir,
    write_json,
    zip_entry,
)
from gcpo.quality import control_smoothness  # noqa: F401  (re-exported: I_s of demos and policies alike)

FORMAT = "gcpo-demoset"
VERSION = 1

SOURCES: tuple[str, ...] = ("pid", "mirror", "policy")
"""trajectory source codes (index = code)"""
SOURCE_CODE: dict[str, int] = {s: i for i, s in enumerate(SOURCES)}

ARRAY_NAMES: tuple[str, ...] = (
    "goal",
    "length",
    "success",
    "source",
    "iteration",
    "offsets",
    "obs_observation",
    "obs_achieved_goal",
    "obs_desired_goal",
    "actions",
    "tried_goal",
    "tried_success",
    "tried_length",
    "tried_reason",
)
"""the arrays of a set, in file and hash order"""

_DTYPES: dict[str, str] = {
    "goal": "<f8",
    "length": "<i8",
    "success": "|b1",
    "source": "|i1",
    "iteration": "<i8",
    "offsets": "<i8",
    "obs_observation": "<f4",
    "obs_achieved_goal": "<f4",
    "obs_desired_goal": "<f4",
    "actions": "<f4",
    "tried_goal": "<f8",
    "tried_success": "|b1",
    "tried_length": "<i8",
    "tried_reason": "|i1",
}
_WIDTH = {"goal": 3, "obs_observation": 8, "obs_achieved_goal": 3, "obs_desired_goal": 3, "actions": 4, "tried_goal": 3}
"""the F-16's widths: those of a set given 1-D or empty arrays; a set of another task
(:mod:`gcpo.tasks`) keeps the widths of its 2-D arrays"""
_GOAL_ARRAYS = ("goal", "obs_achieved_goal", "obs_desired_goal", "tried_goal")


def _layout(observation: int, goal: int, action: int) -> dict[str, int]:
    return {"obs_observation": observation, "actions": action, **{n: goal for n in _GOAL_ARRAYS}}


_LAYOUTS: dict[str, dict[str, int]] = {
    "vvc": dict(_WIDTH), "reach": _layout(6, 3, 3), "pointmaze": _layout(4, 2, 2),
}
"""the widths a stored set may have: the F-16's and those of the tasks of :mod:`gcpo.tasks`"""


# ---------------------------------------------------------------------------- npz files
def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray], *, atomic: bool = False) -> None:
    """Write ``arrays`` as an uncompressed ``.npz`` with fixed timestamps (same input, same bytes).

    With ``atomic`` the file is written to a temporary name next to ``path`` and moved into place
    with ``os.replace``, so ``path`` is either the old file, the complete new one, or absent.
    """
    def write(target: Path) -> None:
        with open(target, "wb") as fh:
            with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                for name, a in arrays.items():
                    with zf.open(zip_entry(f"{name}.npy"), "w", force_zip64=True) as f:
                        np.lib.format.write_array(f, np.asarray(a), allow_pickle=False)
            fh.flush()
            os.fsync(fh.fileno())

    if atomic:
        atomic_write(path, write)
    else:
        write(Path(path))


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file, read into memory (no pickles allowed)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def goal_key(goal: Iterable[float]) -> tuple[float, float, float]:
    """A hashable key for a goal (rounded to 1e-6, with -0.0 folded into 0.0)."""
    v = tuple(float(round(float(x), 6)) + 0.0 for x in goal)
    if len(v) != 3:
        raise ValueError(f"a goal has 3 entries, got {v}")
    return v  # type: ignore[return-value]


# ---------------------------------------------------------------------------- the set
def fraction_size(n: int, frac: float) -> int:
    """How many of ``n`` trajectories :meth:`DemoSet.fraction` keeps: ``round(frac * n)``, at
    least one (none of none)."""
    return min(n, max(1, int(round(frac * n)))) if n else 0


@dataclass(frozen=True, eq=False)
class DemoSet:
    """A set of successful demonstrations and the record of every goal tried.

    Shapes (``N`` trajectories, ``M = sum(T_i + 1)``, ``K = sum(T_i)``, ``G`` goals tried; the
    module docstring documents each array):

    - ``goal (N, 3)`` float64, ``length (N,)`` int64, ``success (N,)`` bool, ``source (N,)`` int8,
      ``iteration (N,)`` int64, ``offsets (N+1,)`` int64
    - ``obs_observation (M, 8)``, ``obs_achieved_goal (M, 3)``, ``obs_desired_goal (M, 3)`` float32
    - ``actions (K, 4)`` float32
    - ``tried_goal (G, 3)`` float64, ``tried_success (G,)`` bool, ``tried_length (G,)`` int64,
      ``tried_reason (G,)`` int8

    Arrays are read-only. ``meta`` is free-form JSON-able information (not part of the hash).
    """

    goal: np.ndarray
    length: np.ndarray
    success: np.ndarray
    source: np.ndarray
    iteration: np.ndarray
    offsets: np.ndarray
    obs_observation: np.ndarray
    obs_achieved_goal: np.ndarray
    obs_desired_goal: np.ndarray
    actions: np.ndarray
    tried_goal: np.ndarray
    tried_success: np.ndarray
    tried_length: np.ndarray
    tried_reason: np.ndarray
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ARRAY_NAMES:
            a = np.asarray(getattr(self, name))
            if name in _WIDTH and not (a.ndim == 2 and a.shape[1] >= 1):
                a = a.reshape(-1, _WIDTH[name])
            a = np.ascontiguousarray(a.astype(_DTYPES[name], copy=False))
            if a is getattr(self, name):
                a = a.copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "meta", dict(self.meta))
        widths = {name: getattr(self, name).shape[1] for name in _GOAL_ARRAYS}
        if len(set(widths.values())) != 1:
            raise ValueError(f"the goal arrays differ in width: {widths}; allowed: one goal width")
        n = self.goal.shape[0]
        for name in ("length", "success", "source", "iteration"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, expected ({n},)")
        if self.offsets.shape != (n + 1,) or self.offsets[0] != 0:
            raise ValueError(f"offsets must have shape ({n + 1},) and start at 0, got {self.offsets.shape}")
        if not np.array_equal(np.diff(self.offsets), self.length + 1):
            raise ValueError("offsets do not match length + 1 observation rows per trajectory")
        if np.any(self.length < 1):
            raise ValueError("every trajectory needs at least one action")
        m = int(self.offsets[-1])
        for name in ("obs_observation", "obs_achieved_goal", "obs_desired_goal"):
            if getattr(self, name).shape[0] != m:
                raise ValueError(f"{name} has {getattr(self, name).shape[0]} rows, expected {m}")
        if self.actions.shape[0] != m - n:
            raise ValueError(f"actions has {self.actions.shape[0]} rows, expected {m - n}")
        g = self.tried_goal.shape[0]
        for name in ("tried_success", "tried_length", "tried_reason"):
            if getattr(self, name).shape != (g,):
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, expected ({g},)")
        if np.any((self.source < 0) | (self.source >= len(SOURCES))):
            raise ValueError("source holds an unknown code")
        if np.any((self.tried_reason < 0) | (self.tried_reason >= len(REASONS))):
            raise ValueError("tried_reason holds an unknown code")

    # ------------------------------------------------------------------ construction
    @classmethod
    def empty(cls, meta: Mapping[str, Any] | None = None) -> "DemoSet":
        z3 = np.zeros((0, 3))
        return cls(
            goal=z3, length=np.zeros(0), success=np.zeros(0), source=np.zeros(0), iteration=np.zeros(0),
            offsets=np.zeros(1), obs_observation=np.zeros((0, 8)), obs_achieved_goal=z3, obs_desired_goal=z3,
            actions=np.zeros((0, 4)), tried_goal=z3, tried_success=np.zeros(0), tried_length=np.zeros(0),
            tried_reason=np.zeros(0), meta=meta or {},
        )  # fmt: skip

    @classmethod
    def from_episodes(
        cls,
        episodes: Sequence[Episode],
        *,
        source: str = "pid",
        iteration: int | Sequence[int] = 0,
        meta: Mapping[str, Any] | None = None,
    ) -> "DemoSet":
        """Successful episodes become demonstrations; every episode becomes a tried row.

        ``iteration`` is the refinement iteration of every demonstration, or one per episode.
        """
        if source not in SOURCE_CODE:
            raise ValueError(f"source={source!r} is unknown; allowed: {list(SOURCES)}")
        its = [int(iteration)] * len(episodes) if np.ndim(iteration) == 0 else [int(k) for k in iteration]
        if len(its) != len(episodes):
            raise ValueError(f"{len(its)} iterations for {len(episodes)} episodes")
        wins = [(e, k) for e, k in zip(episodes, its) if e.success]
        for e, _ in wins:
            if not e.has_trajectory or e.length < 1:
                raise ValueError(f"successful episode {e.index} (goal {e.goal.tolist()}) has no stored trajectory")
        like = next((e for e in episodes if e.has_trajectory), None)
        return cls(**_demo_arrays([e for e, _ in wins], [SOURCE_CODE[source]] * len(wins), [k for _, k in wins], like),
                   **pack_tried(episodes), meta=meta or {})  # fmt: skip

    # ------------------------------------------------------------------ access
    @property
    def n_trajectories(self) -> int:
        return int(self.goal.shape[0])

    def __len__(self) -> int:
        return self.n_trajectories

    def obs_slice(self, i: int) -> slice:
        return _obs_slice(self.offsets, i)

    def act_slice(self, i: int) -> slice:
        return _act_slice(self.offsets, i)

    def obs(self, i: int) -> dict[str, np.ndarray]:
        """Trajectory ``i``'s dict observations, each ``(T_i + 1, .)``."""
        s = self.obs_slice(i)
        return {
            "observation": self.obs_observation[s],
            "achieved_goal": self.obs_achieved_goal[s],
            "desired_goal": self.obs_desired_goal[s],
        }

    def acts(self, i: int) -> np.ndarray:
        """Trajectory ``i``'s actions ``(T_i, 4)``."""
        return self.actions[self.act_slice(i)]

    def episode(self, i: int) -> Episode:
        """Trajectory ``i`` as an :class:`Episode` record."""
        return Episode(index=i, seed=-1, goal=self.goal[i].copy(), success=bool(self.success[i]),
                       length=int(self.length[i]), reason="success", **trajectory(self.arrays(), i))  # fmt: skip

    def _tried(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAY_NAMES if name.startswith("tried_")}

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays, in :data:`ARRAY_NAMES` order."""
        return {name: getattr(self, name) for name in ARRAY_NAMES}

    def content_hash(self) -> str:
        """sha256 (hex) over every array's name, dtype, shape and bytes, in a fixed order.

        Independent of the zip container and of ``meta``: equal hashes mean equal contents.
        """
        h = hashlib.sha256()
        for name in ARRAY_NAMES:
            a = getattr(self, name)
            h.update(name.encode())
            h.update(a.dtype.str.encode())
            h.update(repr(tuple(a.shape)).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def by_goal(self) -> dict[tuple[float, float, float], int]:
        """Goal key (:func:`goal_key`) -> index of its (shortest) demonstration."""
        out: dict[tuple[float, float, float], int] = {}
        for i, g in enumerate(self.goal):
            k = goal_key(g)
            if k not in out or self.length[i] < self.length[out[k]]:
                out[k] = i
        return out

    # ------------------------------------------------------------------ derived sets
    def subset(self, indices: Sequence[int] | np.ndarray) -> "DemoSet":
        """The trajectories at ``indices`` (in that order); the tried record is kept unchanged."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_trajectories):
            raise IndexError(f"indices must lie in [0, {self.n_trajectories}), got {idx.min()}..{idx.max()}")
        eps = [self.episode(int(i)) for i in idx]
        return DemoSet(**_demo_arrays(eps, self.source[idx], self.iteration[idx]), **self._tried(), meta=self.meta)

    def fraction(self, frac: float, rng: np.random.Generator | int) -> "DemoSet":
        """A random ``frac`` of the trajectories (at least one), in their original order.

        Reproducible: the same ``rng`` seed draws the same subset.
        """
        if not 0.0 < frac <= 1.0:
            raise ValueError(f"frac={frac} must lie in (0, 1]")
        rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
        n = self.n_trajectories
        k = fraction_size(n, frac)
        return self.subset(np.sort(rng.choice(n, size=k, replace=False)) if k else [])

    def merge(self, other: "DemoSet") -> tuple["DemoSet", dict[str, int]]:
        """Add ``other``'s demonstrations where they help (IRPO's rule).

        For each of ``other``'s trajectories, in order: if its goal has no demonstration here, it
        is added (appended); if it has a strictly longer one, that one is replaced in place;
        otherwise it is dropped. The tried record becomes the union of both (this set's goals
        first): ``tried_success`` says whether the merged set holds a demonstration, with its
        length; a goal still without one keeps this set's failure record (else ``other``'s).
        Returns the merged set and counts ``{"added", "replaced", "kept"}``.
        """
        eps = [self.episode(i) for i in range(self.n_trajectories)]
        src = list(self.source)
        it = list(self.iteration)
        where = self.by_goal()
        # one demonstration per goal from here on: the shortest
        keep = sorted(where.values())
        eps, src, it = [eps[i] for i in keep], [src[i] for i in keep], [it[i] for i in keep]
        where = {goal_key(e.goal): j for j, e in enumerate(eps)}
        added = replaced = kept = 0
        for j in range(other.n_trajectories):
            k = goal_key(other.goal[j])
            e = other.episode(j)
            if k not in where:
                where[k] = len(eps)
                eps.append(e)
                src.append(other.source[j])
                it.append(other.iteration[j])
                added += 1
            elif e.length < eps[where[k]].length:
                eps[where[k]] = e
                src[where[k]] = other.source[j]
                it[where[k]] = other.iteration[j]
                replaced += 1
            else:
                kept += 1
        # the tried record
        rows: dict[tuple, tuple[np.ndarray, int, int]] = {}
        for t in (other, self):  # self's failure records take precedence
            for g, ln, rs in zip(t.tried_goal, t.tried_length, t.tried_reason):
                rows[goal_key(g)] = (g, int(ln), int(rs))
        order = list(dict.fromkeys([goal_key(g) for g in self.tried_goal] + [goal_key(g) for g in other.tried_goal]))
        for k in where:  # demonstrations of goals nobody listed as tried
            if k not in rows:
                order.append(k)
        tg, ts, tl, tr = [], [], [], []
        for k in order:
            if k in where:
                e = eps[where[k]]
                tg.append(e.goal), ts.append(True), tl.append(e.length), tr.append(REASON_CODE["success"])
            else:
                g, ln, rs = rows[k]
                tg.append(g), ts.append(False), tl.append(ln), tr.append(rs)
        merged = DemoSet(
            **_demo_arrays(eps, src, it),
            tried_goal=np.array(tg).reshape(-1, 3), tried_success=np.array(ts, bool),
            tried_length=np.array(tl, np.int64), tried_reason=np.array(tr, np.int8), meta=self.meta,
        )  # fmt: skip
        return merged, {"added": added, "replaced": replaced, "kept": kept}

    def with_meta(self, **info: Any) -> "DemoSet":
        """The same arrays with ``meta`` updated."""
        return DemoSet(**self.arrays(), meta={**self.meta, **info})

    # ------------------------------------------------------------------ learning views
    def to_trajectories(self, frame_stack: int = 1, encode: Callable[[Mapping[str, np.ndarray]], np.ndarray] | None = None) -> list:
        """imitation trajectories: ``obs`` = :func:`encode_observation` ``(T+1, 19)`` (with
        ``frame_stack`` k > 1: of each step's last k states, stacked as the env stacks them,
        :func:`gcpo.envs.encoding.stack_states`, ``(T+1, 19 + 11 (k - 1))``), ``acts (T, 4)``.
        A set of another task passes its env's ``encode``
        (:attr:`gcpo.tasks.reach.ReachGoalEnv.encode_observation`, ...; ``frame_stack`` 1)."""
        from imitation.data.types import Trajectory

        from gcpo.envs.encoding import encode_observation, stack_states

        if encode is not None and frame_stack != 1:
            raise ValueError(f"frame_stack={frame_stack} with a task's own encoding; allowed: 1")
        if frame_stack == 1:
            enc = encode_observation if encode is None else encode
            feats = enc({"observation": self.obs_observation, "desired_goal": self.obs_desired_goal})
            return [
                Trajectory(obs=feats[self.obs_slice(i)], acts=np.array(self.acts(i)), infos=None, terminal=True)
                for i in range(self.n_trajectories)
            ]
        out = []
        for i in range(self.n_trajectories):
            sl = self.obs_slice(i)
            states = stack_states(self.obs_observation[sl], frame_stack)
            feats = encode_observation({"observation": states, "desired_goal": self.obs_desired_goal[sl]})
            out.append(Trajectory(obs=feats, acts=np.array(self.acts(i)), infos=None, terminal=True))
        return out

    def to_transitions(self, frame_stack: int = 1, encode: Callable[[Mapping[str, np.ndarray]], np.ndarray] | None = None):
        """All trajectories flattened into imitation ``Transitions`` (for BC); ``encode`` as in
        :meth:`to_trajectories`."""
        from imitation.data.rollout import flatten_trajectories

        return flatten_trajectories(self.to_trajectories(frame_stack, encode))

    # ------------------------------------------------------------------ statistics
    def smoothness(self, fs: float = 10.0) -> np.ndarray:
        """:func:`control_smoothness` of every trajectory ``(N,)``."""
        return np.array([control_smoothness(self.acts(i), fs) for i in range(self.n_trajectories)], np.float64)

    def summary(self) -> dict[str, Any]:
        """Counts, coverage and quality (I_l: length, I_s: :func:`control_smoothness`)."""
        n = self.n_trajectories
        g = int(self.tried_goal.shape[0])
        succ = int(self.tried_success.sum())
        sm = self.smoothness()
        reasons = {r: int(np.sum(self.tried_reason[~self.tried_success] == c)) for c, r in enumerate(REASONS)}
        return {
            "n_trajectories": n,
            "n_transitions": int(self.actions.shape[0]),
            "goals_tried": g,
            "successes": succ,
            "coverage_pct": 100.0 * succ / g if g else 0.0,
            "length_mean": float(self.length.mean()) if n else 0.0,
            "length_std": float(self.length.std()) if n else 0.0,
            "smoothness_mean": float(sm.mean()) if n else 0.0,
            "smoothness_std": float(sm.std()) if n else 0.0,
            "by_source": {s: int(np.sum(self.source == c)) for c, s in enumerate(SOURCES)},
            "failure_reasons": {r: c for r, c in reasons.items() if c},
        }

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write the set to directory ``path`` atomically (:func:`gcpo.files.staged_dir`)."""
        path = Path(path)
        arrays = self.arrays()
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "content_hash": self.content_hash(),
            "arrays": {k: {"dtype": v.dtype.str, "shape": list(v.shape)} for k, v in arrays.items()},
            "codes": {"source": list(SOURCES), "tried_reason": list(REASONS)},
            "summary": self.summary(),
            "info": self.meta,
        }
        with staged_dir(path) as tmp:
            write_npz(tmp / "demos.npz", arrays)
            write_json(tmp / "meta.json", meta)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "DemoSet":
        """Read a set written by :meth:`save`; refuse one that is incomplete or altered.

        Every refusal is a :class:`gcpo.files.InputError` naming the path (a
        :class:`~gcpo.files.MissingInputError`, also a ``FileNotFoundError``, for a missing folder
        or file): a missing folder or file, a ``meta.json`` that is not valid JSON or not the
        object :meth:`save` writes, a ``demos.npz`` that is truncated or not an ``.npz``, lacks an
        array or holds one of the wrong dtype or shape, arrays that are not one consistent set
        (offsets, lengths, codes), and arrays that do not match the ``content_hash``.
        """
        path = Path(path)
        if not path.exists():
            raise MissingInputError(f"demonstration set {path} does not exist")
        if not path.is_dir():
            raise InputError(f"{path} is not a demonstration set: it is a file, not a folder")
        meta_path, npz_path = path / "meta.json", path / "demos.npz"
        missing = [p.name for p in (npz_path, meta_path) if not p.is_file()]
        if missing:
            raise MissingInputError(f"{path} is not a demonstration set: missing {' and '.join(missing)}")
        meta = _read_meta(meta_path)
        if meta["format"] != FORMAT or meta["version"] != VERSION:
            raise InputError(f"{path}: format {meta['format']!r} v{meta['version']} is not {FORMAT} v{VERSION}")
        arrays = _read_arrays(npz_path)
        try:
            ds = cls(**{n: arrays[n] for n in ARRAY_NAMES}, meta=meta.get("info") or {})
        except ValueError as e:
            raise InputError(f"{npz_path} is not a consistent demonstration set: {e}") from None
        if ds.content_hash() != meta["content_hash"]:
            raise InputError(f"{path}: the arrays do not match the content_hash in meta.json (altered or incomplete)")
        return ds


_META_KEYS = ("format", "version", "content_hash")
_META_TYPES = {"format": str, "version": int, "content_hash": str}


def _read_meta(meta_path: Path) -> dict[str, Any]:
    """``meta.json`` of a set, checked to be the object :meth:`DemoSet.save` writes."""
    meta = read_json(meta_path, "demonstration-set metadata", keys=_META_KEYS)
    wanted = f"a JSON object with keys {', '.join(_META_KEYS)}"
    for key, typ in _META_TYPES.items():
        v = meta[key]
        if not isinstance(v, typ) or isinstance(v, bool):
            raise InputError(f"{meta_path} is not {wanted} ({key} is {v!r}, not a {typ.__name__})")
    if not isinstance(meta.get("info") or {}, dict):
        raise InputError(f"{meta_path} is not {wanted} (info is a {type(meta['info']).__name__}, not an object)")
    return meta


def _read_arrays(npz_path: Path) -> dict[str, np.ndarray]:
    """The arrays of ``demos.npz``, checked for presence, dtype and number of dimensions (the
    widths are the task's; :class:`DemoSet` checks that they agree)."""
    if not zipfile.is_zipfile(npz_path):  # reads only the end of the file
        raise InputError(f"{npz_path} is truncated or not an .npz archive (no zip directory at its end)")
    try:
        arrays = read_npz(npz_path)
    except Exception as e:  # a damaged member: BadZipFile, a bad CRC, a short .npy, a pickle...
        raise InputError(f"{npz_path} is truncated or not an .npz archive ({type(e).__name__}: {one_line(e)})") from None
    missing = [n for n in ARRAY_NAMES if n not in arrays]
    if missing:
        raise InputError(f"{npz_path} is not a demonstration set: it lacks the arrays {', '.join(missing)}")
    for n in ARRAY_NAMES:
        a = arrays[n]
        if a.dtype.str != _DTYPES[n]:
            raise InputError(f"{npz_path}: {n} has dtype {a.dtype.str}, expected {_DTYPES[n]}")
        want = 2 if n in _WIDTH else 1
        if a.ndim != want or (want == 2 and a.shape[1] < 1):
            shape = "(rows, width)" if want == 2 else "(rows,)"
            raise InputError(f"{npz_path}: {n} has shape {a.shape}, expected {shape}")
    widths = {n: arrays[n].shape[1] for n in _WIDTH}
    if widths not in _LAYOUTS.values():  # name the first array off the closest known layout
        task, best = max(_LAYOUTS.items(), key=lambda kv: sum(widths[n] == w for n, w in kv[1].items()))
        n = next(n for n in _WIDTH if widths[n] != best[n])
        raise InputError(f"{npz_path}: {n} has shape {arrays[n].shape}, expected (rows, {best[n]}) (a {task} set)")
    return arrays


# ---------------------------------------------------------------------------- the packed layout
def _obs_slice(offsets: np.ndarray, i: int) -> slice:
    return slice(int(offsets[i]), int(offsets[i + 1]))


def _act_slice(offsets: np.ndarray, i: int) -> slice:
    return slice(int(offsets[i]) - i, int(offsets[i + 1]) - i - 1)


def pack_trajectories(episodes: Sequence[Episode], like: Episode | None = None) -> dict[str, np.ndarray]:
    """The trajectory arrays (``goal``, ``length``, ``offsets``, ``obs_*``, ``actions``) of
    episodes that each hold their trajectory (:attr:`Episode.has_trajectory`), in order. With no
    episodes the arrays are empty, as wide as ``like``'s (default: the F-16's widths)."""
    n = len(episodes)
    lengths = np.array([e.length for e in episodes], np.int64)
    offsets = np.zeros(n + 1, np.int64)
    np.cumsum(lengths + 1, out=offsets[1:])

    def cat(name: str, width: int) -> np.ndarray:
        if n:
            return np.concatenate([getattr(e, name) for e in episodes])
        return np.zeros((0, width if like is None else np.shape(getattr(like, name))[1]), np.float32)

    goal_width = 3 if like is None else len(like.goal)
    return {
        "goal": np.array([e.goal for e in episodes], np.float64).reshape(n, -1) if n else np.zeros((0, goal_width)),
        "length": lengths,
        "offsets": offsets,
        "obs_observation": cat("observation", 8),
        "obs_achieved_goal": cat("achieved_goal", 3),
        "obs_desired_goal": cat("desired_goal", 3),
        "actions": cat("actions", 4),
    }


def trajectory(arrays: Mapping[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
    """Trajectory ``i`` of packed trajectory arrays: the :class:`Episode` fields ``observation``,
    ``achieved_goal``, ``desired_goal`` ``(T_i + 1, .)`` and ``actions`` ``(T_i, 4)`` (views)."""
    s, a = _obs_slice(arrays["offsets"], i), _act_slice(arrays["offsets"], i)
    return {
        "observation": arrays["obs_observation"][s],
        "achieved_goal": arrays["obs_achieved_goal"][s],
        "desired_goal": arrays["obs_desired_goal"][s],
        "actions": arrays["actions"][a],
    }


def pack_tried(episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """The tried record (``tried_goal``, ``tried_success``, ``tried_length``, ``tried_reason``)
    of episodes: one row each, in order."""
    return {
        "tried_goal": np.array([e.goal for e in episodes]).reshape(len(episodes), -1) if episodes else np.zeros((0, 3)),
        "tried_success": np.array([e.success for e in episodes], bool),
        "tried_length": np.array([e.length for e in episodes], np.int64),
        "tried_reason": np.array([REASON_CODE[e.reason] for e in episodes], np.int8),
    }


def pack_episodes(episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """Episodes as arrays (a collection's chunk file): each one's ``index`` and ``seed``, the
    tried record, and the trajectory arrays of those that kept theirs (``trajectory``: the row
    of each episode's trajectory, -1 for an outcome only). :func:`unpack_episodes` inverts it."""
    kept = [e for e in episodes if e.has_trajectory]
    rows, j = [], 0
    for e in episodes:
        rows.append(j if e.has_trajectory else -1)
        j += e.has_trajectory
    return {
        "index": np.array([e.index for e in episodes], np.int64),
        "seed": np.array([e.seed for e in episodes], np.int64),
        "trajectory": np.array(rows, np.int64),
        **pack_tried(episodes),
        **pack_trajectories(kept),
    }


def unpack_episodes(arrays: Mapping[str, np.ndarray]) -> list[Episode]:
    """The episodes :func:`pack_episodes` packed (trajectories are views into ``arrays``)."""
    out = []
    for k in range(len(arrays["index"])):
        j = int(arrays["trajectory"][k])
        out.append(
            Episode(
                index=int(arrays["index"][k]),
                seed=int(arrays["seed"][k]),
                goal=np.array(arrays["tried_goal"][k], np.float64),
                success=bool(arrays["tried_success"][k]),
                length=int(arrays["tried_length"][k]),
                reason=REASONS[int(arrays["tried_reason"][k])],
                **(trajectory(arrays, j) if j >= 0 else empty_trajectory()),
            )
        )
    return out


def _demo_arrays(episodes: Sequence[Episode], source: Sequence[int], iteration: Sequence[int],
                 like: Episode | None = None) -> dict[str, np.ndarray]:
    """The trajectory arrays of a set's demonstrations with their ``success``, ``source`` and ``iteration``."""
    n = len(episodes)
    return {
        **pack_trajectories(episodes, like),
        "success": np.ones(n, bool),
        "source": np.asarray(source, np.int8).reshape(n),
        "iteration": np.asarray(iteration, np.int64).reshape(n),
    }
