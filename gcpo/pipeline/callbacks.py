"""The SB3 callbacks of the learning stages: the best policy by online evaluation with progress
lines (``train_gcpo``, ``refine_demos``), the policy kept at given budgets (``train_gcpo``'s
checkpoints), and progress lines of the SAC baseline."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol, Sequence

from stable_baselines3.common.callbacks import BaseCallback

from gcpo.pipeline.common import checkpoint_path, log
from gcpo.pipeline.models import save_policy


class Evaluations(Protocol):
    """What :class:`BestPolicyCallback` watches (a :class:`gcpo.rl.CurriculumCallback`): one row
    per online evaluation, with its ``eval_success_rate``."""

    history: Sequence[dict[str, Any]]


class BestPolicyCallback(BaseCallback):
    """The best policy by online evaluation success, and a progress line per evaluation.

    After each online evaluation of ``evaluations`` (a row added to its ``history``, seen at the
    next step), the policy is saved as ``path`` when its success rate is above every earlier one,
    and ``label`` is logged with the steps done of ``total_steps``, the throughput, the success
    rate and the behavioural goals' difficulty. The evaluation after ``learn`` ends is offered
    with :meth:`offer`. Place it after ``evaluations`` in the callback list.
    """

    def __init__(self, evaluations: Evaluations, path: str | Path, *, total_steps: int, label: str) -> None:
        super().__init__()
        self.evaluations = evaluations
        self.path = Path(path)
        self.total_steps = int(total_steps)
        self.label = label
        self.best = -1.0
        self.seen = 0
        self.t0 = time.perf_counter()

    def offer(self, rate: float, policy) -> bool:
        """Save ``policy`` as the best one if its success ``rate`` is above the best so far."""
        if rate > self.best:
            self.best = rate
            save_policy(policy, self.path)
            return True
        return False

    def _on_step(self) -> bool:
        history = self.evaluations.history
        if len(history) > self.seen:
            self.seen = len(history)
            h = history[-1]
            rate = float(h["eval_success_rate"])
            self.offer(rate, self.model.policy)
            fps = self.num_timesteps / max(time.perf_counter() - self.t0, 1e-9)
            difficulty = h.get("behaviour_goal_difficulty")
            log(
                f"{self.label}: {self.num_timesteps}/{self.total_steps} steps "
                f"({100 * self.num_timesteps / self.total_steps:.0f}%, {fps:.0f} steps/s) eval success {rate:.3f} "
                f"goal difficulty {'–' if difficulty is None else f'{float(difficulty):.4f}'}"
            )
        return True


class CheckpointCallback(BaseCallback):
    """The policy kept at each budget of ``steps`` (:func:`checkpoint_path` in ``model_dir``).

    The policy of budget ``S`` is the one after the PPO update that brought the step count to
    ``S`` or past it: the policy a run with ``total_steps = S`` ends with (SB3 runs whole rollouts
    until the count reaches the budget), since nothing else of the run depends on its budget under a
    constant learning rate. It is saved when the next rollout starts, or when learning ends.
    """

    def __init__(self, steps: Sequence[int], model_dir: str | Path) -> None:
        super().__init__()
        self.pending = sorted(int(s) for s in steps)
        self.model_dir = Path(model_dir)

    def _save_due(self) -> None:
        while self.pending and self.num_timesteps >= self.pending[0]:
            s = self.pending.pop(0)
            path = checkpoint_path(self.model_dir, s)
            path.parent.mkdir(parents=True, exist_ok=True)
            save_policy(self.model.policy, path)

    def _on_rollout_start(self) -> None:
        self._save_due()

    def _on_training_end(self) -> None:
        self._save_due()

    def _on_step(self) -> bool:
        return True


class ProgressCallback(BaseCallback):
    """A progress line ``<label>: <steps>/<total_steps> steps`` each time the step count passes a
    multiple of ``every`` (each vector step adds one step per env)."""

    def __init__(self, *, total_steps: int, label: str, every: int = 10_000) -> None:
        super().__init__()
        self.total_steps = int(total_steps)
        self.label = label
        self.every = int(every)

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every < self.training_env.num_envs:
            log(f"{self.label}: {self.num_timesteps}/{self.total_steps} steps")
        return True
