"""Fly a controller on every goal of a grid, on every core, resumably.

:func:`collect` splits the goals into chunks of ``chunk_size`` consecutive goals. Each chunk is
flown by one worker process (a ``multiprocessing`` pool; ``n_workers=1`` runs in this process)
and, with a ``resume_dir``, written atomically as ``<resume_dir>/<key>/chunk_{i:05d}.npz``
(a temporary file, then ``os.replace``). A rerun with the same inputs loads the finished chunks
and flies only the missing ones, so a killed collection resumes where it stopped.

``<key>`` is a hash of everything that determines the result (:func:`collection_key`): the goals,
the controller spec (for a policy, the file's bytes), the env kwargs, the seed, the chunking, and
the source of every file a collection can execute: the import closure of this module
(:func:`gcpo.codedeps.import_closure`: the env, the rollout and PID code, and the policy-loading
code of ``gcpo.rl`` that :class:`~gcpo.demos.rollout.PolicyController` imports), plus, for an
``("import", ...)`` controller, the closure of the factory's module. A changed grid, controller or
code therefore never reuses stale chunks; each chunk file carries the key too and is rejected if it
does not match or cannot be read.

Results do not depend on ``n_workers`` or on ``chunk_size``: goal ``i`` is always flown from the
env's exact reset with seed ``episode_seed(seed, i)`` and a freshly reset controller.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from gcpo.demos.dataset import read_npz, write_npz
from gcpo.demos.rollout import (
    REASON_CODE,
    REASONS,
    ControllerSpec,
    Episode,
    check_spec,
    episode_seed,
    make_controller,
    make_env,
    run_episode,
)
from gcpo.files import atomic_write

CHUNK_FORMAT = "gcpo-collect-chunk/1"
"""version tag of the chunk files (part of the key)"""

_ROOT = Path(__file__).resolve().parents[2]
"""the folder that holds the ``gcpo`` package (the repository root in a checkout)"""

_NOT_IN_KEY = frozenset({"gcpo/codedeps.py"})
"""in the closure (the key is computed with it) but it decides what is hashed, not what is flown"""


# ---------------------------------------------------------------------------- keys
def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _code_files(root: Path | None = None) -> list[str]:
    """Repo-relative paths of the sources whose content is part of the key: the import closure of
    this module (a changed env, rollout, PID or policy code never reuses old chunks)."""
    from gcpo.codedeps import import_closure

    return [f for f in import_closure("gcpo.demos.collect", _ROOT if root is None else root) if f not in _NOT_IN_KEY]


def _hash_files(root: Path, files: Iterable[str]) -> dict[str, str]:
    out = {}
    for rel in files:
        p = root / rel
        out[rel] = _file_sha256(p) if p.is_file() else "missing"
    return out


def _code_fingerprint(root: Path | None = None) -> dict[str, str]:
    """sha256 of every file of :func:`_code_files` (under ``root``, default this checkout) and the
    JSBSim version."""
    root = _ROOT if root is None else Path(root)
    out = _hash_files(root, _code_files(root))
    try:
        import jsbsim

        out["jsbsim"] = str(jsbsim.__version__)
    except Exception:  # pragma: no cover
        out["jsbsim"] = "unknown"
    return out


def _spec_fingerprint(spec: ControllerSpec) -> Any:
    spec = check_spec(spec)
    if spec[0] == "policy":  # the code that loads and runs it is in the closure (_code_files)
        p = Path(spec[1])
        return ["policy", _file_sha256(p) if p.exists() else f"missing:{p}"]
    out = [spec[0], spec[1], dict(spec[2]) if len(spec) > 2 and spec[2] else {}]
    if spec[0] == "import":  # the factory's module (and, under the repository, what it imports)
        import importlib.util

        try:
            found = importlib.util.find_spec(spec[1].partition(":")[0])
        except (ImportError, ValueError):
            found = None
        origin = getattr(found, "origin", None)
        if not (origin and Path(origin).is_file()):
            out.append("unknown")
        else:
            origin_path = Path(origin).resolve()
            out.append(_file_sha256(origin_path))
            if origin_path.is_relative_to(_ROOT):
                from gcpo.codedeps import import_closure

                out.append(_hash_files(_ROOT, import_closure(origin_path, _ROOT)))
    return out


def collection_key(
    goals: np.ndarray,
    controller_spec: ControllerSpec,
    *,
    env_kwargs: Mapping[str, Any],
    seed: int,
    chunk_size: int,
    keep_failures: bool,
) -> str:
    """sha256 (hex) of everything that determines a collection's chunks."""
    g = np.ascontiguousarray(np.asarray(goals, dtype="<f8").reshape(-1, 3))
    doc = {
        "format": CHUNK_FORMAT,
        "goals": hashlib.sha256(g.tobytes()).hexdigest(),
        "n_goals": int(g.shape[0]),
        "controller": _spec_fingerprint(controller_spec),
        "env_kwargs": {k: env_kwargs[k] for k in sorted(env_kwargs)},
        "seed": int(seed),
        "chunk_size": int(chunk_size),
        "keep_failures": bool(keep_failures),
        "code": _code_fingerprint(),
    }
    text = json.dumps(doc, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


# ---------------------------------------------------------------------------- chunk files
def episodes_to_arrays(episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """Pack episodes into flat arrays (the chunk-file layout)."""
    n = len(episodes)
    obs_off = np.zeros(n + 1, np.int64)
    act_off = np.zeros(n + 1, np.int64)
    for i, e in enumerate(episodes):
        obs_off[i + 1] = obs_off[i] + e.observation.shape[0]
        act_off[i + 1] = act_off[i] + e.actions.shape[0]

    def cat(name: str, width: int) -> np.ndarray:
        parts = [getattr(e, name) for e in episodes]
        return np.concatenate(parts).astype(np.float32) if parts else np.zeros((0, width), np.float32)

    return {
        "index": np.array([e.index for e in episodes], np.int64),
        "seed": np.array([e.seed for e in episodes], np.int64),
        "goal": np.array([e.goal for e in episodes], np.float64).reshape(n, 3),
        "success": np.array([e.success for e in episodes], np.bool_),
        "length": np.array([e.length for e in episodes], np.int64),
        "reason": np.array([REASON_CODE[e.reason] for e in episodes], np.int8),
        "obs_offsets": obs_off,
        "act_offsets": act_off,
        "observation": cat("observation", 8),
        "achieved_goal": cat("achieved_goal", 3),
        "desired_goal": cat("desired_goal", 3),
        "actions": cat("actions", 4),
    }


def arrays_to_episodes(a: Mapping[str, np.ndarray]) -> list[Episode]:
    """Inverse of :func:`episodes_to_arrays`."""
    out = []
    oo, ao = a["obs_offsets"], a["act_offsets"]
    for i in range(len(a["index"])):
        out.append(
            Episode(
                index=int(a["index"][i]),
                seed=int(a["seed"][i]),
                goal=np.array(a["goal"][i], np.float64),
                success=bool(a["success"][i]),
                length=int(a["length"][i]),
                reason=REASONS[int(a["reason"][i])],
                observation=a["observation"][oo[i] : oo[i + 1]],
                achieved_goal=a["achieved_goal"][oo[i] : oo[i + 1]],
                desired_goal=a["desired_goal"][oo[i] : oo[i + 1]],
                actions=a["actions"][ao[i] : ao[i + 1]],
            )
        )
    return out


def chunk_path(directory: Path, i: int) -> Path:
    return Path(directory) / f"chunk_{i:05d}.npz"


def _write_chunk(path: Path, arrays: Mapping[str, np.ndarray], key: str) -> None:
    data = dict(arrays)
    data["key"] = np.array(key)
    write_npz(path, data, atomic=True)


def _read_chunk(path: Path, key: str, expect_index: np.ndarray) -> dict[str, np.ndarray] | None:
    """The chunk's arrays, or None if it is missing, unreadable or from another collection."""
    if not path.exists():
        return None
    try:
        a = read_npz(path)
        if str(a.pop("key")) != key or not np.array_equal(a["index"], expect_index):
            return None
        return a
    except Exception:
        return None


# ---------------------------------------------------------------------------- workers
_WORKER: dict[str, Any] = {}


def _init_worker(spec: ControllerSpec, env_kwargs: Mapping[str, Any]) -> None:
    _WORKER["env"] = make_env(env_kwargs)
    _WORKER["controller"] = make_controller(spec)


def _fly_chunk(task: tuple) -> tuple[int, dict[str, np.ndarray], int]:
    i, indices, goals, seed, keep_failures, out_path, key = task
    env, ctrl = _WORKER["env"], _WORKER["controller"]
    eps = [
        run_episode(env, ctrl, g, seed=episode_seed(seed, k), index=int(k), keep_trajectory=keep_failures)
        for k, g in zip(indices, goals)
    ]
    arrays = episodes_to_arrays(eps)
    if out_path is not None:
        _write_chunk(Path(out_path), arrays, key)
    return i, arrays, int(sum(e.length for e in eps))


def resolve_workers(n_workers: int) -> int:
    """``0`` means every core."""
    if n_workers < 0:
        raise ValueError(f"n_workers={n_workers} must be >= 0 (0 = every core)")
    return n_workers if n_workers > 0 else (os.cpu_count() or 1)


# ---------------------------------------------------------------------------- collect
class CollectStats(dict):
    """Counters of the last :func:`collect` call (a dict: chunks, reused, flown, steps, wall_s)."""


LAST_STATS = CollectStats()
"""what the most recent :func:`collect` in this process did"""


def collect(
    goals: Sequence[Sequence[float]] | np.ndarray,
    controller_spec: ControllerSpec,
    *,
    env_kwargs: Mapping[str, Any],
    seed: int,
    n_workers: int = 0,
    chunk_size: int = 128,
    resume_dir: str | Path | None = None,
    progress: bool = True,
    keep_failures: bool = False,
    mp_context: str | None = None,
    desc: str = "collect",
) -> list[Episode]:
    """Fly ``controller_spec`` on every goal; return one :class:`Episode` per goal, in order.

    - ``goals``: ``(G, 3)`` goals (v, mu, chi), each pinned for its episode.
    - ``controller_spec``: see :mod:`gcpo.demos.rollout` (``("pid", "energy")``, ``("policy", path)``).
    - ``env_kwargs``: keyword arguments of :class:`~gcpo.envs.VelocityVectorControlEnv`.
    - ``seed``: goal ``i``'s episode is seeded with ``episode_seed(seed, i)``.
    - ``n_workers``: worker processes, 0 = every core; 1 runs in this process.
    - ``chunk_size``: goals per chunk (the unit of work and of resumption).
    - ``resume_dir``: where finished chunks are kept (``<resume_dir>/<key>/``); None keeps nothing.
    - ``keep_failures``: also keep the trajectories of failed episodes (default: outcome only).
    - ``mp_context``: ``"fork"``/``"spawn"``/``"forkserver"``; default ``fork`` for PID
      controllers and ``spawn`` for policies (torch and fork do not mix well).

    The statistics of the call are left in :data:`LAST_STATS`.
    """
    t0 = time.perf_counter()
    spec = check_spec(controller_spec)
    goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
    if chunk_size < 1:
        raise ValueError(f"chunk_size={chunk_size} must be >= 1")
    n_workers = resolve_workers(n_workers)
    env_kwargs = dict(env_kwargs)
    n = len(goals)
    bounds = [(i, s, min(s + chunk_size, n)) for i, s in enumerate(range(0, n, chunk_size))]
    key = collection_key(
        goals, spec, env_kwargs=env_kwargs, seed=seed, chunk_size=chunk_size, keep_failures=keep_failures
    )
    directory: Path | None = None
    if resume_dir is not None:
        directory = Path(resume_dir) / key[:20]
        directory.mkdir(parents=True, exist_ok=True)
        for stale in directory.glob("*.tmp*"):  # left by a killed writer; never a finished chunk
            stale.unlink(missing_ok=True)
        manifest = directory / "key.json"
        if not manifest.exists():
            doc = {"key": key, "n_goals": n, "chunk_size": chunk_size, "controller": list(spec[:2])}
            text = json.dumps(doc, default=repr)
            atomic_write(manifest, lambda tmp: tmp.write_text(text))

    results: dict[int, dict[str, np.ndarray]] = {}
    todo = []
    for i, s, e in bounds:
        idx = np.arange(s, e, dtype=np.int64)
        if directory is not None:
            arrays = _read_chunk(chunk_path(directory, i), key, idx)
            if arrays is not None:
                results[i] = arrays
                continue
        out = str(chunk_path(directory, i)) if directory is not None else None
        todo.append((i, idx, goals[s:e], int(seed), bool(keep_failures), out, key))

    reused = len(results)
    steps = 0
    bar = None
    workers = min(n_workers, len(todo))
    pool = None
    try:
        if workers > 1:
            method = mp_context or ("spawn" if spec[0] == "policy" else "fork")
            if method not in mp.get_all_start_methods():
                method = "spawn"
            pool = mp.get_context(method).Pool(workers, initializer=_init_worker, initargs=(spec, env_kwargs))
        if progress:
            from tqdm.auto import tqdm

            done_goals = sum(len(r["index"]) for r in results.values())
            bar = tqdm(total=n, initial=done_goals, desc=desc, unit="goal", dynamic_ncols=True)
        if pool is not None:
            it: Iterable = pool.imap_unordered(_fly_chunk, todo, chunksize=1)
        else:
            if todo:
                _init_worker(spec, env_kwargs)
            it = map(_fly_chunk, todo)
        for i, arrays, n_steps in it:
            results[i] = arrays
            steps += n_steps
            if bar is not None:
                bar.update(len(arrays["index"]))
        if pool is not None:
            pool.close()
            pool.join()
            pool = None
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        if bar is not None:
            bar.close()
        _WORKER.clear()

    episodes: list[Episode] = []
    for i, _, _ in bounds:
        episodes.extend(arrays_to_episodes(results[i]))
    LAST_STATS.clear()
    LAST_STATS.update(
        chunks=len(bounds),
        reused_chunks=reused,
        flown_chunks=len(todo),
        flown_steps=steps,
        wall_s=time.perf_counter() - t0,
        n_workers=max(workers, 1),
        key=key,
        directory=str(directory) if directory is not None else None,
    )
    return episodes
