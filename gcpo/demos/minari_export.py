"""A task's demonstration set as a Minari dataset (the format of the paper's PointMaze
demonstrations, Minari's ``pointmaze-large-v1``).

    python -m gcpo.demos.minari_export data/demos/d0 --out data/minari [--dataset-id gcpo/pointmaze-nmr-v0]

Each demonstration of a set of :mod:`gcpo.demos.tasks` (``env.task`` reach or pointmaze) is
replayed in the task's env from its own reset (the collection's seed and goal index give it) with
its stored actions: the replay must give back the stored observations, and it gives the rewards,
terminations and truncations that the set does not keep. The episodes are written with
``minari.create_dataset_from_buffers`` under ``--out/<dataset id>`` (Minari's HDF5 layout), and
``minari.load_dataset`` reads them back with ``MINARI_DATASETS_PATH=<out>``. Needs the ``tasks``
extra (``minari``, ``h5py``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from gcpo.demos.dataset import DemoSet
from gcpo.demos.rollout import episode_seed
from gcpo.files import InputError
from gcpo.tasks import TASKS, make_goal_env, missing_extra

__all__ = ["export_minari", "main", "replay_episodes"]


@contextlib.contextmanager
def _datasets_path(root: Path) -> Iterator[None]:
    """``MINARI_DATASETS_PATH`` set to ``root`` for the block (Minari reads it on every call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _task_meta(demos: DemoSet, where: str) -> tuple[dict[str, Any], int]:
    kwargs, seed = demos.meta.get("env_kwargs"), demos.meta.get("seed")
    if not isinstance(kwargs, dict) or kwargs.get("task") not in TASKS[1:] or not isinstance(seed, int):
        raise InputError(f"{where}: is no demonstration set of a task of gcpo.tasks (its meta names no task env "
                         "kwargs and seed); allowed: a set of collect_demos with env.task reach or pointmaze")
    return kwargs, seed


def replay_episodes(demos: DemoSet, *, where: str = "the set") -> tuple[list[dict[str, Any]], Any]:
    """Every demonstration replayed in its task env: per episode its ``seed``, the observations
    ``(T + 1, .)`` per key (in the env's dtypes), the actions ``(T, .)`` and the per-step rewards,
    terminations and truncations; and the env's spaces as ``(observation_space, action_space)``.
    A replay that does not give back the stored observations is an :class:`InputError`."""
    kwargs, seed = _task_meta(demos, where)
    env = make_goal_env(kwargs)
    episodes = []
    try:
        tried = np.flatnonzero(np.asarray(demos.tried_success))
        if len(tried) != demos.n_trajectories:
            raise InputError(f"{where}: {demos.n_trajectories} demonstrations but {len(tried)} successful tried goals")
        spaces = env.observation_space.spaces
        for j, i in enumerate(tried):
            s = episode_seed(seed, int(i))
            obs, _ = env.reset(seed=s, options={"goal": np.asarray(demos.tried_goal[i], dtype=np.float64)})
            stored = demos.obs(j)
            rows = {k: [obs[k]] for k in spaces}
            rewards, terms, truncs = [], [], []
            for a in demos.acts(j):
                obs, r, term, trunc, _ = env.step(a)
                for k in spaces:
                    rows[k].append(obs[k])
                rewards.append(float(r))
                terms.append(bool(term))
                truncs.append(bool(trunc))
            replayed = {k: np.asarray(v, dtype=spaces[k].dtype) for k, v in rows.items()}
            for k in spaces:
                if not np.array_equal(replayed[k].astype(np.float32), stored[k]):
                    raise InputError(f"{where}: demonstration {j} does not replay in {kwargs} ({k} differs); the set "
                                     "was made by another simulator version or is no task set of this project")
            if not terms[-1]:
                raise InputError(f"{where}: demonstration {j} does not end in success when replayed")
            episodes.append({"seed": s, "observations": replayed, "actions": np.asarray(demos.acts(j), np.float32),
                             "rewards": rewards, "terminations": terms, "truncations": truncs})
        return episodes, (env.observation_space, env.action_space)
    finally:
        env.close()


def export_minari(demos_dir: str | Path, out: str | Path, dataset_id: str | None = None) -> Path:
    """The set in ``demos_dir`` as the Minari dataset ``dataset_id`` (default
    ``gcpo/<task>-<reward>-v0``) under ``out``; returns the dataset's folder. An existing dataset
    of that id is replaced."""
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as e:
        raise missing_extra("minari", e) from None
    demos = DemoSet.load(demos_dir)
    kwargs, _ = _task_meta(demos, str(demos_dir))
    task, reward = kwargs["task"], kwargs.get("reward_type", "MR")
    dataset_id = dataset_id or f"gcpo/{task}-{reward.lower()}-v0"
    episodes, (obs_space, act_space) = replay_episodes(demos, where=str(demos_dir))
    buffers = [
        EpisodeBuffer(id=j, seed=e["seed"], observations=e["observations"], actions=e["actions"],
                      rewards=e["rewards"], terminations=e["terminations"], truncations=e["truncations"])
        for j, e in enumerate(episodes)
    ]
    root = Path(out).resolve()
    root.mkdir(parents=True, exist_ok=True)
    with _datasets_path(root), warnings.catch_warnings():
        # the tasks' envs are built by gcpo.tasks, not gym.make: Minari warns that it records no env spec
        warnings.filterwarnings("ignore", message=".*(env_spec is None|eval_env. is set to None)")
        if dataset_id in minari.list_local_datasets():
            minari.delete_dataset(dataset_id)
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id, buffer=buffers, observation_space=obs_space, action_space=act_space,
            algorithm_name=f"gcpo {task} demonstrator", code_permalink="gcpo/demos/tasks.py",
            author="gcpo", author_email="gcpo@localhost",
            description=f"gcpo's {task} demonstrations under {reward} ({demos.n_trajectories} episodes; env kwargs "
                        f"{kwargs})",
            data_format="hdf5",
        )
    return root / dataset_id


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m gcpo.demos.minari_export", description=__doc__.split("\n\n")[0])
    ap.add_argument("demos", help="a task's demonstration set (data/demos/d0 of an env.task reach / pointmaze run)")
    ap.add_argument("--out", required=True, help="the Minari datasets root (MINARI_DATASETS_PATH)")
    ap.add_argument("--dataset-id", default=None, help="namespace/name-vN (default gcpo/<task>-<reward>-v0)")
    args = ap.parse_args(argv)
    try:
        path = export_minari(args.demos, args.out, args.dataset_id)
    except (InputError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote the Minari dataset {path} (MINARI_DATASETS_PATH={Path(args.out).resolve()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
