"""Tests for goal samplers, the factory and the Curriculum loop."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from gcpo.curriculum import (
    Curriculum,
    DiscernSampler,
    ExpertSampler,
    GoalBuffer,
    MegaSampler,
    RigSampler,
    UniformSampler,
    make_sampler,
)

LOW = np.array([100.0, -85.0, -170.0])
HIGH = np.array([300.0, 85.0, 170.0])
NAMES = ["mega", "rig", "discern", "none", "expert"]


def _expert_goals() -> np.ndarray:
    return np.array([[200.0, 0.0, 0.0], [250.0, 30.0, 90.0], [150.0, -20.0, -45.0]])


def _sampler(name: str, seed: int = 0, **kw: Any) -> Any:
    params: dict[str, Any] = dict(
        low=LOW, high=HIGH, rng=np.random.default_rng(seed), n_components=2,
        min_goals=20, n_candidates=50, reg_covar=1e-6, expert_goals=_expert_goals(),
    )
    params.update(kw)
    return make_sampler(name, **params)


def _mixture_buffer(seed: int = 0, n: int = 400) -> GoalBuffer:
    """Achieved goals from a known 2-component mixture concentrated in the box."""
    rng = np.random.default_rng(seed)
    a = rng.normal([150.0, 0.0, 0.0], [10.0, 8.0, 15.0], size=(n // 2, 3))
    b = rng.normal([240.0, 40.0, 80.0], [12.0, 6.0, 20.0], size=(n - n // 2, 3))
    buf = GoalBuffer()
    buf.add(np.clip(np.concatenate([a, b]), LOW, HIGH))
    return buf


def test_factory_types() -> None:
    assert isinstance(_sampler("mega"), MegaSampler)
    assert isinstance(_sampler("rig"), RigSampler)
    assert isinstance(_sampler("discern"), DiscernSampler)
    assert isinstance(_sampler("none"), UniformSampler)
    assert isinstance(_sampler("uniform"), UniformSampler)
    assert isinstance(_sampler("expert"), ExpertSampler)
    assert _sampler("mega").n_candidates == 50


def test_unknown_sampler_name() -> None:
    with pytest.raises(ValueError, match="bogus") as info:
        _sampler("bogus")
    for name in NAMES:
        assert name in str(info.value)
    with pytest.raises(ValueError, match="expert_goals"):
        make_sampler("expert", low=LOW, high=HIGH, rng=np.random.default_rng(0))


@pytest.mark.parametrize("name", ["mega", "rig", "discern"])
def test_fallback_to_uniform_before_min_goals(name: str) -> None:
    s = _sampler(name, seed=3)
    ref = UniformSampler(low=LOW, high=HIGH, rng=np.random.default_rng(3))
    buf = GoalBuffer()
    buf.add(np.tile([[200.0, 0.0, 0.0]], (19, 1)))  # 19 < min_goals=20
    s.update(buf)
    assert not s.ready
    np.testing.assert_array_equal(s.sample(100), ref.sample(100))
    # once enough goals are there, the transform takes over and samples concentrate
    buf.add(np.tile([[200.0, 0.0, 0.0]], (5, 1)) + np.random.default_rng(0).normal(0, 1, (5, 3)))
    s.update(buf)
    assert s.ready
    g = s.sample(200)
    assert np.all(np.abs(g[:, 0] - 200.0) < 20.0)


def test_min_goals_at_least_n_components() -> None:
    s = _sampler("rig", min_goals=0, n_components=3)
    buf = GoalBuffer()
    buf.add(np.array([[200.0, 0.0, 0.0], [210.0, 5.0, 5.0]]))
    s.update(buf)
    assert not s.ready


@pytest.mark.parametrize("name", NAMES)
def test_samples_inside_box_and_deterministic(name: str) -> None:
    # a buffer with goals partly outside the box: samples must still be clipped
    rng = np.random.default_rng(11)
    buf = GoalBuffer()
    buf.add(rng.normal([295.0, 80.0, 165.0], [30.0, 20.0, 40.0], size=(100, 3)))
    out = []
    for _ in range(2):
        s = _sampler(name, seed=42)
        s.update(buf)
        out.append(s.sample(300))
    g = out[0]
    assert g.shape == (300, 3)
    assert np.all(g >= LOW) and np.all(g <= HIGH)
    np.testing.assert_array_equal(out[0], out[1])
    other = _sampler(name, seed=43)
    other.update(buf)
    assert not np.array_equal(other.sample(300), g)
    assert _sampler(name).sample(0).shape == (0, 3)


@pytest.mark.parametrize("name", ["mega", "rig"])
def test_density_samples_are_truncated_not_piled_on_the_faces(name: str) -> None:
    # achieved goals near the v = 300 face: half of the mixture's mass lies outside the box
    rng = np.random.default_rng(5)
    buf = GoalBuffer()
    buf.add(np.clip(rng.normal([290.0, 0.0, 0.0], [15.0, 10.0, 20.0], size=(300, 3)), LOW, HIGH))
    s = _sampler(name, seed=1)
    s.update(buf)
    g = s.sample(2000)
    assert np.all(g >= LOW) and np.all(g <= HIGH)
    on_face = np.isclose(g, LOW) | np.isclose(g, HIGH)
    assert on_face.any(axis=1).mean() < 0.01  # clipping alone would put ~50 % (MEGA: more) on v = 300
    assert np.mean(g[:, 0] > 280.0) > 0.2  # the samples still reach towards the face


def test_no_global_randomness() -> None:
    np.random.seed(0)
    before = np.random.get_state()[1].copy()
    s = _sampler("mega")
    s.update(_mixture_buffer())
    s.sample(50)
    np.testing.assert_array_equal(np.random.get_state()[1], before)


def test_mega_picks_lower_density_than_rig_and_uniform() -> None:
    buf = _mixture_buffer()
    mega = _sampler("mega", seed=1)
    rig = _sampler("rig", seed=1)
    uni = _sampler("none", seed=1)
    for s in (mega, rig):
        s.update(buf)
        assert s.ready
    g_mega, g_rig, g_uni = mega.sample(500), rig.sample(500), uni.sample(500)
    ld_mega = rig.log_density(g_mega).mean()
    ld_rig = rig.log_density(g_rig).mean()
    assert ld_mega < ld_rig - 1.0
    # MEGA stays on the support (unlike uniform): every goal is near a mode in v
    near = np.minimum(np.abs(g_mega[:, 0] - 150.0), np.abs(g_mega[:, 0] - 240.0))
    assert np.all(near < 80.0)
    ld_uni = rig.log_density(g_uni).mean()
    assert ld_uni < ld_mega  # uniform goals mostly fall far outside p_ag


def test_mega_selects_argmin_of_candidates() -> None:
    buf = _mixture_buffer()
    s = _sampler("mega", seed=5, n_candidates=1)
    r = _sampler("rig", seed=5)
    s.update(buf)
    r.update(buf)
    # with M = 1 MEGA degenerates to RIG (same RNG stream)
    np.testing.assert_array_equal(s.sample(64), r.sample(64))


def test_mega_buffer_candidates_are_achieved_goals_by_weight() -> None:
    buf = _mixture_buffer()
    buf.decay(0.5)  # the first goals weigh half of the later ones
    late = np.clip(np.random.default_rng(9).normal([200.0, 20.0, 40.0], [5.0, 5.0, 5.0], size=(200, 3)), LOW, HIGH)
    buf.add(late)
    mix = _sampler("mega", seed=3)
    pool = _sampler("mega", seed=3, candidates="buffer")
    for s in (mix, pool):
        s.update(buf)
    g = pool.sample(300)
    # every behavioural goal is one of the buffered achieved goals
    assert all(np.any(np.all(buf.goals == x, axis=1)) for x in g)
    # the mixture's candidates are new points; each pick is its M candidates' lowest density
    assert not any(np.any(np.all(buf.goals == x, axis=1)) for x in mix.sample(50))
    assert pool.log_density(g).mean() < pool.log_density(buf.goals).mean()
    # M = 1: a draw from the buffer by weight (the later goals twice as likely per goal)
    one = _sampler("mega", seed=4, candidates="buffer", n_candidates=1)
    one.update(buf)
    d = one.sample(6000)
    is_late = np.array([np.any(np.all(late == x, axis=1)) for x in d])
    assert is_late.mean() == pytest.approx(200 * 1.0 / (400 * 0.5 + 200 * 1.0), abs=0.03)
    with pytest.raises(ValueError, match="candidates = 'replay'"):
        _sampler("mega", candidates="replay")


def test_rig_reproduces_mixture() -> None:
    s = _sampler("rig", seed=2)
    s.update(_mixture_buffer())
    g = s.sample(4000)
    frac_low_v = np.mean(g[:, 0] < 195.0)
    assert frac_low_v == pytest.approx(0.5, abs=0.05)


def test_discern_uniform_on_weighted_bounding_box() -> None:
    buf = GoalBuffer()
    buf.add(np.array([[120.0, -50.0, -100.0], [290.0, 80.0, 160.0]] * 10))  # stale, will decay
    for _ in range(4):
        buf.decay(0.1)  # weight 1e-4 < support_threshold 1e-3
    rng = np.random.default_rng(0)
    recent = rng.uniform([180.0, -10.0, -20.0], [220.0, 10.0, 20.0], size=(30, 3))
    buf.add(recent)
    s = _sampler("discern", seed=0)
    s.update(buf)
    np.testing.assert_allclose(s.box_low, recent.min(axis=0))
    np.testing.assert_allclose(s.box_high, recent.max(axis=0))
    g = s.sample(2000)
    assert np.all(g >= recent.min(axis=0)) and np.all(g <= recent.max(axis=0))
    # roughly uniform: mean near box centre
    centre = (recent.min(0) + recent.max(0)) / 2
    assert np.all(np.abs(g.mean(axis=0) - centre) < 0.05 * (recent.max(0) - recent.min(0)))


def test_expert_sampler() -> None:
    e = _expert_goals()
    s = _sampler("expert", seed=0)
    g = s.sample(300)
    # every sample is one of the expert goals, and all of them appear
    match = (g[:, None, :] == e[None]).all(-1)
    assert match.any(1).all() and match.any(0).all()
    j = _sampler("expert", seed=0, jitter=0.01).sample(300)
    assert not (j[:, None, :] == e[None]).all(-1).any()
    assert np.all(np.abs(j - g).max(0) < 0.1 * (HIGH - LOW))


def test_curriculum_order_decay_add_refit() -> None:
    kappa = 0.7
    cur = Curriculum(sampler=_sampler("rig"), kappa=kappa)
    rng = np.random.default_rng(0)
    for r in range(5):
        assert cur.record_evaluation(rng.uniform(LOW, HIGH, size=(8, 3))) == 8
    w = cur.buffer.weights
    # round-0 goals decayed 4 times, newest round has weight exactly 1
    np.testing.assert_allclose(w[:8], kappa**4)
    np.testing.assert_array_equal(w[-8:], 1.0)
    assert cur.sampler.ready  # 40 goals >= min_goals
    cur.record_evaluation(np.empty((0, 3)))  # nothing achieved: still decays
    np.testing.assert_allclose(cur.buffer.weights[:8], kappa**5)
    with pytest.raises(ValueError, match="1.5"):
        Curriculum(sampler=_sampler("rig"), kappa=1.5)


def test_curriculum_prune_and_eval_goals() -> None:
    cur = Curriculum(sampler=_sampler("mega"), kappa=0.5, prune_below=0.2)
    for _ in range(5):
        cur.record_evaluation(np.full((2, 3), 200.0))
    assert len(cur.buffer) == 6  # weights 0.25, 0.5, 1 survive
    e = cur.evaluation_goals(100)
    assert e.shape == (100, 3) and np.all(e >= LOW) and np.all(e <= HIGH)
