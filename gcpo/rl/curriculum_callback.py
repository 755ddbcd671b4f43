"""The GCPO self-curriculum inside SB3's training loop (Algorithm 1, lines 4-13).

Every ``eval_freq`` env steps (checked at the start of each rollout, so a whole rollout is
collected with one behavioural-goal distribution) the callback

1. evaluates the current policy deterministically on ``n_eval_goals`` goals drawn uniformly from
   the desired goal space (its own seeded generator);
2. passes the achieved goals of the successful episodes to ``curriculum.record_evaluation``
   (which decays the buffer, adds them with weight 1 and refits ``p_ag``);
3. installs in every training env a goal source that deals behavioural goals from
   ``curriculum.sample_goals``, drawn in batches of ``goal_batch`` (a fresh queue after each
   evaluation, so no stale goals are dealt).

The curriculum is used only through ``record_evaluation(achieved_goals: (n, 3))`` and
``sample_goals(n) -> (n, 3)`` (e.g. :class:`gcpo.curriculum.Curriculum`).

Episodes already running when goals are installed finish with their old goal; the envs'
first episodes (reset by ``learn`` before any callback runs) have uniform goals.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from gcpo.envs.goals import get_goal_space, goal_difficulty
from gcpo.rl.evaluation import GoalEvaluator
from gcpo.rl.policies import set_goal_sources


class CurriculumLike(Protocol):
    """What the callback needs from a curriculum."""

    def record_evaluation(self, achieved_goals: np.ndarray) -> Any: ...

    def sample_goals(self, n: int) -> np.ndarray: ...


class GoalQueue:
    """A goal source (``callable(rng) -> goal``) dealing goals pre-drawn from ``curriculum``.

    The env's generator is ignored: the curriculum's own generator decides the goals, so the
    sequence does not depend on which env asks first. ``dealt`` counts the goals handed out.
    """

    def __init__(self, *, curriculum: CurriculumLike, batch_size: int, first_batch: np.ndarray | None = None,
                 goal_dim: int = 3) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.curriculum = curriculum
        self.batch_size = int(batch_size)
        self.goal_dim = int(goal_dim)
        self._goals = np.empty((0, self.goal_dim)) if first_batch is None else np.asarray(first_batch, dtype=np.float64)
        self._next = 0
        self.dealt = 0

    def _refill(self) -> None:
        goals = np.asarray(self.curriculum.sample_goals(self.batch_size), dtype=np.float64).reshape(-1, self.goal_dim)
        if len(goals) == 0:
            raise RuntimeError("curriculum.sample_goals returned no goals")
        self._goals = goals
        self._next = 0

    def __call__(self, rng: np.random.Generator | None = None) -> np.ndarray:
        del rng
        if self._next >= len(self._goals):
            self._refill()
        goal = self._goals[self._next].copy()
        self._next += 1
        self.dealt += 1
        return goal


class CurriculumCallback(BaseCallback):
    """Evaluate, update the curriculum, and install behavioural goals in the training envs.

    Args:
        curriculum: anything with ``record_evaluation`` and ``sample_goals`` (see module doc).
        env_kwargs: the training envs' ``VelocityVectorControlEnv`` kwargs; the evaluation uses
            them (goal space = the desired goal space, reward type) via :class:`GoalEvaluator`.
        eval_freq: env steps (over all envs) between evaluations, >= 1.
        n_eval_goals: goals per evaluation (paper's ``N``).
        seed: seeds the generator of the evaluation goals.
        n_eval_envs: envs stepped in a batch during evaluation.
        goal_batch: behavioural goals drawn from the curriculum at once.
        record: ``"achieved"`` (default; the final achieved goals of the successful episodes)
            or ``"desired"`` (their desired goals) go to ``record_evaluation``.
        eval_at_start: evaluate before the first rollout (Algorithm 1 starts with an
            evaluation), else wait ``eval_freq`` steps.
        n_goal_samples: how many of the freshly drawn behavioural goals each history entry keeps.

    ``history`` holds one dict per evaluation: ``timesteps``, ``eval_success_rate`` (under the
    env's reward type), ``eval_success_rate_nmr``, ``eval_success_rate_mr``, ``eval_mean_length``
    (over successes; None if none), ``n_recorded``, ``behaviour_goal_difficulty`` (mean
    :func:`gcpo.envs.goal_difficulty` of the first batch of behavioural goals drawn after the
    update), ``behaviour_goals`` (the first ``n_goal_samples`` of them, as lists) and
    ``goals_dealt`` (behavioural goals handed to episodes since the previous evaluation).
    Logged: ``curriculum/eval_success_rate``, ``curriculum/eval_success_rate_mr``,
    ``curriculum/behaviour_goal_difficulty``, ``curriculum/n_recorded``.
    """

    def __init__(
        self,
        *,
        curriculum: CurriculumLike,
        env_kwargs: Mapping[str, Any],
        eval_freq: int,
        n_eval_goals: int,
        seed: int,
        n_eval_envs: int = 8,
        goal_batch: int = 256,
        record: str = "achieved",
        eval_at_start: bool = True,
        n_goal_samples: int = 32,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        if eval_freq < 1 or n_eval_goals < 1:
            raise ValueError(f"eval_freq and n_eval_goals must be >= 1, got {eval_freq} and {n_eval_goals}")
        if record not in ("achieved", "desired"):
            raise ValueError(f"record must be 'achieved' or 'desired', got {record!r}")
        self.curriculum = curriculum
        self.env_kwargs = dict(env_kwargs)
        self.goal_space = get_goal_space(self.env_kwargs.get("goal_space", "hard"))
        self.goal_dim = 3
        self.eval_freq = int(eval_freq)
        self.n_eval_goals = int(n_eval_goals)
        self.rng = np.random.default_rng(seed)
        self.n_eval_envs = int(n_eval_envs)
        self.goal_batch = int(goal_batch)
        self.record = record
        self.eval_at_start = bool(eval_at_start)
        self.n_goal_samples = int(n_goal_samples)
        self.history: list[dict[str, Any]] = []
        self.last_eval_timesteps: int | None = None
        self.queue: GoalQueue | None = None
        self._evaluator: GoalEvaluator | None = None

    # ------------------------------------------------------------------ SB3 hooks
    def _on_rollout_start(self) -> None:
        if self.last_eval_timesteps is None:
            due = self.eval_at_start or self.num_timesteps >= self.eval_freq
        else:
            due = self.num_timesteps - self.last_eval_timesteps >= self.eval_freq
        if due:
            self.evaluate_and_update()

    def _on_step(self) -> bool:
        return True

    # ------------------------------------------------------------------ the round
    def _sample_eval_goals(self) -> np.ndarray:
        """This round's evaluation goals, drawn from the desired goal space."""
        return self.goal_space.sample(self.rng, self.n_eval_goals)

    def _difficulty(self, goals: np.ndarray) -> np.ndarray:
        return goal_difficulty(goals, self.goal_space)

    def _recorded(self, result: Any) -> np.ndarray:
        """The goals of the successful episodes that go to the curriculum (``record``)."""
        return (result.final_achieved if self.record == "achieved" else result.goals)[result.success]

    def _evaluate(self, goals: np.ndarray):
        """Fly ``goals`` deterministically: (success under the env's reward, NMR success, MR
        success, lengths, the goals to record). Training envs stepped by worker processes
        (:class:`gcpo.rl.workers.WorkerVecEnv`) fly them too, a part each (the same results)."""
        from gcpo.rl.policies import base_vec_env
        from gcpo.rl.workers import WorkerVecEnv

        venv = base_vec_env(self.training_env) if self.training_env is not None else None
        if isinstance(venv, WorkerVecEnv) and venv.n_workers > 1:
            result = venv.evaluate_goals(self.model.policy, goals, env_kwargs=self.env_kwargs, n_envs=self.n_eval_envs)
        else:
            if self._evaluator is None:
                self._evaluator = GoalEvaluator(env_kwargs=self.env_kwargs, n_envs=self.n_eval_envs)
            result = self._evaluator.evaluate(self.model, goals, deterministic=True)
        return result.success, result.success_nmr, result.success_mr, result.length, self._recorded(result)

    def evaluate_and_update(self) -> dict[str, Any]:
        """One curriculum round now (also callable by hand); returns its history entry."""
        goals = self._sample_eval_goals()
        ok, success_nmr, success_mr, length, recorded = self._evaluate(goals)
        self.curriculum.record_evaluation(np.asarray(recorded, dtype=np.float64).reshape(-1, self.goal_dim))

        first = np.asarray(self.curriculum.sample_goals(self.goal_batch), dtype=np.float64).reshape(-1, self.goal_dim)
        dealt = self.queue.dealt if self.queue is not None else 0
        self.queue = GoalQueue(curriculum=self.curriculum, batch_size=self.goal_batch, first_batch=first,
                               goal_dim=self.goal_dim)
        set_goal_sources(self.training_env, self.queue)

        entry = {
            "timesteps": int(self.num_timesteps),
            "eval_success_rate": float(np.mean(ok)),
            "eval_success_rate_nmr": float(np.mean(success_nmr)),
            "eval_success_rate_mr": float(np.mean(success_mr)),
            "eval_mean_length": float(np.mean(length[ok])) if ok.any() else None,
            "n_recorded": int(len(recorded)),
            "behaviour_goal_difficulty": float(np.mean(self._difficulty(first))),
            "behaviour_goals": first[: self.n_goal_samples].tolist(),
            "goals_dealt": int(dealt),
        }
        self.history.append(entry)
        self.last_eval_timesteps = int(self.num_timesteps)
        self.logger.record("curriculum/eval_success_rate", entry["eval_success_rate"])
        self.logger.record("curriculum/eval_success_rate_mr", entry["eval_success_rate_mr"])
        self.logger.record("curriculum/behaviour_goal_difficulty", entry["behaviour_goal_difficulty"])
        self.logger.record("curriculum/n_recorded", entry["n_recorded"])
        if self.verbose >= 1:
            print(
                f"[curriculum] t={entry['timesteps']} success={entry['eval_success_rate']:.3f} "
                f"recorded={entry['n_recorded']} difficulty={entry['behaviour_goal_difficulty']:.4f}"
            )
        return entry


class TaskCurriculumCallback(CurriculumCallback):
    """:class:`CurriculumCallback` on a task of :mod:`gcpo.tasks` (Reach, PointMaze): the
    evaluation goals come from the task's desired distribution (``sample_desired_goals``), the
    evaluation is :class:`gcpo.rl.task_evaluation.TaskEvaluator` (success under the env's own
    reward, so the MR and NMR rates are that one rate), the difficulty the task's own
    (``goal_difficulty``), and the goals have the task's dimension. ``n_eval_envs`` is unused."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        from gcpo.rl.task_evaluation import TaskEvaluator

        self._task_evaluator = TaskEvaluator(env_kwargs=self.env_kwargs)
        self.goal_dim = self._task_evaluator.goal_dim

    def _sample_eval_goals(self) -> np.ndarray:
        return self._task_evaluator.env.sample_desired_goals(self.rng, self.n_eval_goals)

    def _difficulty(self, goals: np.ndarray) -> np.ndarray:
        return self._task_evaluator.env.goal_difficulty(goals)

    def _evaluate(self, goals: np.ndarray):
        result = self._task_evaluator.evaluate(self.model, goals, deterministic=True)
        ok = result.success
        return ok, ok, ok, result.length, self._recorded(result)

    def close(self) -> None:
        """Close the evaluation env (an evaluation after ``learn``, as ``train_gcpo``'s final one,
        runs before this; the env is not closed when training ends)."""
        self._task_evaluator.close()
