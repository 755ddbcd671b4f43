"""gcpo.quality.control_smoothness against hand computations, and the one I_s for demos and policies."""

from __future__ import annotations

import numpy as np
import pytest

from gcpo.quality import control_smoothness

FS = 10.0


def test_constant_and_degenerate_trajectories_score_zero():
    assert control_smoothness(np.full((50, 4), 0.3)) == 0.0
    assert control_smoothness(np.full(7, -2.5)) == 0.0
    assert control_smoothness(np.zeros((0, 4))) == 0.0  # empty trajectory
    assert control_smoothness(np.array([[0.1, 0.2, 0.3, 0.4]])) == 0.0  # one step: DC only
    assert control_smoothness(np.zeros((10, 0))) == 0.0  # no channels
    with pytest.raises(ValueError):
        control_smoothness(np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ValueError):
        control_smoothness(np.zeros((4, 2, 2)))
    with pytest.raises(ValueError):
        control_smoothness(np.zeros(10), fs=0.0)


def test_cosine_on_a_bin_matches_the_hand_computation():
    # T = 40 samples at fs = 10 Hz: rfft has n = 40 // 2 + 1 = 21 bins at f_i = i * 10 / 40 = 0.25 i Hz.
    # x = 0.5 cos(2 pi 2 Hz t) sits on bin i = 8 (f = 2 Hz): |X_8| = 0.5 * 40 / 2 = 10, so
    # M_8 = 2 * 10 / 40 = 0.5 and every other M_i = 0. Hence
    # I_s = 2 / (n fs) * M_8 f_8 = 2 / (21 * 10) * 0.5 * 2 = 1 / 105 = 0.0095238...
    t = np.arange(40) / FS
    x = 0.5 * np.cos(2 * np.pi * 2.0 * t)
    assert control_smoothness(x, FS) == pytest.approx(1 / 105, rel=1e-12)
    # an offset only moves the DC bin, which has f_0 = 0
    assert control_smoothness(x + 3.0, FS) == pytest.approx(1 / 105, rel=1e-12)
    # linear in the amplitude
    assert control_smoothness(2 * x, FS) == pytest.approx(2 / 105, rel=1e-12)


def test_nyquist_and_odd_length():
    # alternating +-1, T = 40: all energy on the Nyquist bin (f = 5 Hz), |X_20| = 40, M_20 = 40 / 40 = 1
    # (no doubling: the Nyquist bin has no mirror image); I_s = 2 / (21 * 10) * 1 * 5 = 1 / 21
    assert control_smoothness(np.resize([1.0, -1.0], 40), FS) == pytest.approx(1 / 21, rel=1e-12)
    # T = 45 (odd): n = 23 bins at i * 10 / 45 Hz; a cosine of amplitude 1 on bin 9 (f = 2 Hz):
    # M_9 = 1, I_s = 2 / (23 * 10) * 1 * 2 = 2 / 115
    x = np.cos(2 * np.pi * 9 * np.arange(45) / 45)
    assert control_smoothness(x, FS) == pytest.approx(2 / 115, rel=1e-12)


def test_channels_are_averaged():
    t = np.arange(40) / FS
    slow = 0.5 * np.cos(2 * np.pi * 2.0 * t)  # 1 / 105 (above)
    flat = np.full(40, 0.7)  # 0
    both = np.stack([slow, flat], axis=1)
    assert control_smoothness(both, FS) == pytest.approx(1 / 210, rel=1e-12)
    fast = np.cos(2 * np.pi * 4.0 * t)  # bin 16: 2 / 210 * 1 * 4 = 4 / 105
    assert control_smoothness(np.stack([slow, fast], axis=1), FS) == pytest.approx((1 / 105 + 4 / 105) / 2, rel=1e-12)


def test_fs_scales_out_for_a_signal_given_in_samples():
    # the same samples read at another rate: f_i and fs scale together, I_s is unchanged
    x = np.random.default_rng(0).normal(size=(64, 3))
    assert control_smoothness(x, 10.0) == pytest.approx(control_smoothness(x, 50.0), rel=1e-12)


def test_kept_formula_is_the_length_normalised_rfft_on_exact_bins():
    # a smooth random walk (the kind of sample on which the old CAPS-linspace formula read 5.7 % higher)
    a = np.cumsum(np.random.default_rng(0).normal(0, 0.01, (50, 4)), axis=0).astype(np.float32)
    x = a.astype(np.float64) - a.mean(axis=0)
    m = np.abs(np.fft.rfft(x, axis=0)) / 50
    m[1:-1] *= 2  # even T: DC and Nyquist are not doubled
    f = np.fft.rfftfreq(50, 1 / FS)
    want = np.mean(2 / (len(f) * FS) * (m * f[:, None]).sum(axis=0))
    assert control_smoothness(a, FS) == pytest.approx(want, rel=1e-12)


def test_demos_and_evaluation_summaries_report_the_same_smoothness():
    from gcpo.demos import dataset
    from gcpo.demos.dataset import DemoSet
    from gcpo.demos.rollout import Episode
    from gcpo.rl import evaluation
    from gcpo.rl.evaluation import EvalResult, summarize

    assert dataset.control_smoothness is control_smoothness  # the public names still work
    assert evaluation.control_smoothness is control_smoothness

    rng = np.random.default_rng(3)
    lengths = [50, 37, 1, 120]
    acts = [np.clip(0.3 + np.cumsum(rng.normal(0, 0.02, (n, 4)), axis=0), -1, 1).astype(np.float32) for n in lengths]
    goals = rng.uniform(-1, 1, (len(lengths), 3))
    eps = [
        Episode(index=i, seed=i, goal=goals[i], success=True, length=n, reason="success",
                observation=np.zeros((n + 1, 8), np.float32), achieved_goal=np.zeros((n + 1, 3), np.float32),
                desired_goal=np.zeros((n + 1, 3), np.float32), actions=a)
        for i, (n, a) in enumerate(zip(lengths, acts))
    ]  # fmt: skip
    demos = DemoSet.from_episodes(eps)
    k = len(lengths)
    result = EvalResult(
        goals=goals, reward_type="NMR", delta=1.0, n_r=1,
        success_nmr=np.ones(k, bool), success_mr=np.ones(k, bool),
        length_nmr=np.array(lengths), length_mr=np.array(lengths),
        achieved_nmr=np.zeros((k, 3)), achieved_mr=np.zeros((k, 3)),
        reason_nmr=["success"] * k, reason_mr=["success"] * k, final_distance_nmr=np.zeros(k), actions_nmr=acts,
    )  # fmt: skip
    d, e = demos.summary(), summarize(result)
    per_traj = [control_smoothness(a) for a in acts]
    assert d["smoothness_mean"] == e["smoothness_mean"] == pytest.approx(np.mean(per_traj), rel=1e-12)
    assert d["smoothness_std"] == e["smoothness_std"] == pytest.approx(np.std(per_traj), rel=1e-12)
    assert d["smoothness_mean"] > 0
