"""Trajectory quality measures shared by every layer (numpy only: no other gcpo imports).

The demonstration sets (:meth:`gcpo.demos.dataset.DemoSet.summary`) and the policy evaluation
(:func:`gcpo.rl.evaluation.summarize`) both report ``I_s`` through :func:`control_smoothness`,
so the two figures are comparable. The report's intervals on success rates come from
:func:`success_interval`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["control_smoothness", "success_interval"]


def control_smoothness(actions: np.ndarray, fs: float = 10.0) -> float:
    """Control smoothness ``I_s`` of one trajectory, after Mysore et al. (ICRA 2021); lower is smoother.

    ``actions`` is ``(T, C)`` (T steps of C action channels) or ``(T,)`` (one channel), sampled
    at ``fs`` Hz (the env steps at 10 Hz). For each channel ``x`` (as float64):

    - ``X = numpy.fft.rfft(x)``: the one-sided spectrum, ``n = T // 2 + 1`` bins (the number of
      frequency bins, DC and, for even ``T``, Nyquist included) at the exact bin frequencies
      ``f_i = i * fs / T``, ``i = 0 .. n-1`` (``numpy.fft.rfftfreq(T, 1 / fs)``, 0 to ``fs/2``);
    - ``M_i`` is the one-sided amplitude normalised by the signal length: ``M_i = 2 |X_i| / T``,
      except ``M_0 = |X_0| / T`` and, for even ``T``, ``M_{n-1} = |X_{n-1}| / T`` (those bins have
      no mirror image), so ``A cos(2 pi f_k t)`` on bin ``k`` has ``M_k = A``;
    - then::

          I_s(x) = 2 / (n * fs) * sum_{i=0}^{n-1} M_i * f_i

      i.e. the mean over the ``n`` bins of ``M_i * f_i / (fs / 2)``, the amplitude weighted by the
      frequency as a fraction of Nyquist.

    ``I_s`` of the trajectory is the unweighted mean of ``I_s(x)`` over the C channels (a
    data set's or an evaluation's figure is then the mean over its trajectories).

    The DC term never counts (``f_0 = 0``), so a constant channel scores exactly 0 (it is set to 0,
    not left to FFT round-off; the channel mean is removed before the FFT, which changes only the
    DC bin). Examples: ``A cos(2 pi f t)`` on a bin scores ``2 A f / (n fs)``; alternating
    ``+-A`` (the Nyquist frequency, even ``T``) scores ``A / n``.

    Degenerate input: a trajectory of 0 or 1 steps (no frequency above DC) and an action array
    with no channels score 0.0. Non-finite actions or ``fs <= 0`` raise ``ValueError``.

    Mysore et al.'s CAPS code computes the same sum over ``scipy.fftpack.fft(x)[: T // 2]``
    (``2 |X_i| / T``, no Nyquist bin, ``n = T // 2``) but puts the amplitudes at
    ``linspace(0, fs/2, T // 2)`` rather than at their bins' frequencies ``i fs / T`` (which
    inflates every frequency by ``T / (2 (T // 2 - 1))``, 4 % at T = 50, 0.5 % at T = 400) and
    divides by ``T // 2`` bins; this function uses the bins and frequencies the formula names.
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"actions must have shape (T,) or (T, C), got {a.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a finite number > 0, got {fs!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError("actions must be finite")
    t, c = a.shape
    if t < 2 or c == 0:
        return 0.0
    # the mean only feeds the DC bin, which has f_0 = 0: removing it changes nothing but rounding
    amp = np.abs(np.fft.rfft(a - a.mean(axis=0), axis=0)) / t  # (n, C)
    amp[1:] *= 2.0
    if t % 2 == 0:
        amp[-1] /= 2.0  # the Nyquist bin has no mirror image
    freqs = np.fft.rfftfreq(t, d=1.0 / fs)
    n = len(freqs)
    per_channel = 2.0 / (n * fs) * np.sum(amp * freqs[:, None], axis=0)
    per_channel[np.ptp(a, axis=0) == 0] = 0.0  # a constant channel: exactly 0, not FFT round-off
    return float(np.mean(per_channel))


def success_interval(
    rates: "np.ndarray | list[float]", n_goals: "np.ndarray | list[int]", *, level: float = 0.95,
    n_boot: int = 10_000, seed: int = 0,
) -> tuple[float, float]:
    """A percentile-bootstrap interval for the mean success rate over seeds, resampling the seeds
    and, within each, its evaluation goals (the stratified bootstrap of Agarwal et al., NeurIPS
    2021, the ``rliable`` library's, for one task).

    ``rates[i]`` is seed i's success rate on its ``n_goals[i]`` goals. One bootstrap draw takes as
    many seeds as there are, with replacement, and for each drawn seed resamples its goals with
    replacement; the number of successes among ``n`` goals resampled from ``k`` successes is
    ``Binomial(n, k / n)``, so the per-goal outcomes are not needed. Returns the ``(1 - level) / 2``
    and ``(1 + level) / 2`` quantiles of the draws' means (rates, not percent); seeded, so the same
    inputs give the same interval.
    """
    r = np.asarray(rates, dtype=np.float64).reshape(-1)
    n = np.asarray(n_goals, dtype=np.int64).reshape(-1)
    if r.size == 0 or r.size != n.size:
        raise ValueError(f"{r.size} rates for {n.size} goal counts; allowed: one of each per seed, at least one")
    if not (np.all(n > 0) and np.all((r >= 0.0) & (r <= 1.0))):
        raise ValueError("rates must lie in [0, 1] and goal counts be > 0")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level = {level}; allowed: 0 < level < 1")
    rng = np.random.default_rng(seed)
    k = np.rint(r * n).astype(np.int64)
    pick = rng.integers(0, r.size, size=(int(n_boot), r.size))
    draws = rng.binomial(n[pick], k[pick] / n[pick]) / n[pick]
    means = draws.mean(axis=1)
    lo, hi = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
    return float(lo), float(hi)
