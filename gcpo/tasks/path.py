"""The achieved goals of an episode so far, for rewards that judge the path (NMR).

A non-Markovian reward depends on where the episode has been, so relabelling a transition with
another goal (HER) needs the path up to that transition, not only its last achieved goal. Copying
the path into every step's info would cost O(T) memory per transition. Instead, one
:class:`EpisodePath` per episode holds the rows, and each step's info holds a :class:`PathView`:
the episode's record and how many of its rows existed at that step. Later steps append rows
after them, so a view never sees the future, and a replay buffer that keeps the infos keeps one
array per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PATH_KEY = "achieved_path"
"""the step info's key for its :class:`PathView`"""


class EpisodePath:
    """The achieved goals of one episode, in order (the reset's first)."""

    __slots__ = ("rows", "n")

    def __init__(self, capacity: int, dim: int) -> None:
        self.rows = np.full((int(capacity), int(dim)), np.nan, dtype=np.float64)
        self.n = 0

    def append(self, achieved_goal: np.ndarray) -> "PathView":
        if self.n == len(self.rows):  # an env stepped past its cap: grow rather than lose rows
            self.rows = np.concatenate([self.rows, np.full_like(self.rows, np.nan)])
        self.rows[self.n] = achieved_goal
        self.n += 1
        return PathView(self, self.n)


@dataclass(frozen=True)
class PathView:
    """The first ``n`` rows of an :class:`EpisodePath`: the path as it was at one step."""

    record: EpisodePath
    n: int

    def rows(self) -> np.ndarray:
        return self.record.rows[: self.n]


def path_rows(info: object, name: str = "info") -> np.ndarray:
    """The path ``(n, dim)`` a step info carries; a clear error when it carries none."""
    view = info.get(PATH_KEY) if isinstance(info, dict) else None
    if not isinstance(view, PathView):
        raise ValueError(
            f"{name} has no {PATH_KEY!r} entry; allowed: a step info of this env (the NMR judges the "
            f"episode's path, which the step info carries)"
        )
    return view.rows()
