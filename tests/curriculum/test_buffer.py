"""Tests for gcpo.curriculum.buffer.GoalBuffer."""

from __future__ import annotations

import numpy as np
import pytest

from gcpo.curriculum.buffer import GoalBuffer, validate_kappa


def test_add_len_and_copies() -> None:
    buf = GoalBuffer()
    assert len(buf) == 0
    assert buf.add(np.ones((4, 3))) == 4
    assert buf.add(np.zeros((0, 3))) == 0
    assert buf.add(np.array([1.0, 2.0, 3.0])) == 1
    assert len(buf) == 5
    np.testing.assert_array_equal(buf.weights, np.ones(5))
    g = buf.goals
    g[:] = -1.0  # mutating the copy must not affect the buffer
    assert np.all(buf.goals[:4] == 1.0)


def test_add_rejects_bad_shapes_and_values() -> None:
    buf = GoalBuffer()
    with pytest.raises(ValueError, match="shape"):
        buf.add(np.ones((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        buf.add(np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="weight"):
        buf.add(np.ones((1, 3)), weight=0.0)


def test_kappa_decay_powers() -> None:
    kappa = 0.8
    buf = GoalBuffer()
    n_rounds = 6
    for r in range(n_rounds + 1):
        buf.decay(kappa)  # decay before adding this round's goals
        buf.add(np.full((2, 3), float(r)))
    # item added in round r has been decayed (n_rounds - r) times
    expected = np.repeat(kappa ** (n_rounds - np.arange(n_rounds + 1.0)), 2)
    np.testing.assert_allclose(buf.weights, expected, rtol=1e-12)
    assert buf.weights[0] == pytest.approx(kappa**n_rounds)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan"), float("inf")])
def test_kappa_out_of_range_raises(bad: float) -> None:
    buf = GoalBuffer()
    with pytest.raises(ValueError, match="kappa") as info:
        buf.decay(bad)
    assert repr(bad) in str(info.value)
    with pytest.raises(ValueError, match=repr(bad).replace("(", r"\(")):
        validate_kappa(bad)


def test_kappa_one_is_identity() -> None:
    buf = GoalBuffer()
    buf.add(np.ones((3, 3)))
    buf.decay(1.0)
    np.testing.assert_array_equal(buf.weights, np.ones(3))


def test_capacity_fifo() -> None:
    buf = GoalBuffer(capacity=3)
    buf.add(np.arange(6, dtype=float).reshape(2, 3))  # goals 0, 1
    buf.decay(0.5)
    buf.add(np.arange(6, 12, dtype=float).reshape(2, 3))  # goals 2, 3
    assert len(buf) == 3
    np.testing.assert_array_equal(buf.goals[:, 0], [3.0, 6.0, 9.0])
    np.testing.assert_array_equal(buf.weights, [0.5, 1.0, 1.0])
    with pytest.raises(ValueError, match="capacity"):
        GoalBuffer(capacity=0)


def test_prune() -> None:
    buf = GoalBuffer()
    for r in range(5):
        buf.decay(0.5)
        buf.add(np.full((1, 3), float(r)))
    # weights: 1/16, 1/8, 1/4, 1/2, 1
    removed = buf.prune(0.2)
    assert removed == 2
    np.testing.assert_array_equal(buf.goals[:, 0], [2.0, 3.0, 4.0])
    np.testing.assert_allclose(buf.weights, [0.25, 0.5, 1.0])
