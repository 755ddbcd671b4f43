"""Tests for the weighted EM Gaussian mixture (checked against scikit-learn)."""

from __future__ import annotations

import numpy as np
import pytest

from gcpo.curriculum.gmm import WeightedGaussianMixture

sklearn_mixture = pytest.importorskip("sklearn.mixture")

K = 3


def _data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Three well separated, anisotropic 3-D blobs + integer weights 1..4."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 0.0], [0.0, 6.0, 6.0]])
    blocks = []
    for c in centres:
        A = rng.normal(size=(3, 3)) * 0.5 + np.eye(3) * 0.6
        blocks.append(c + rng.normal(size=(60, 3)) @ A)
    X = np.concatenate(blocks)
    w = rng.integers(1, 5, size=X.shape[0]).astype(float)
    return X, w


def _init_params(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    means = X[[0, 70, 150]] + 0.3
    covs = np.stack([np.eye(3) * 1.5] * K)
    weights = np.array([0.2, 0.3, 0.5])
    return weights, means, covs


def test_weighted_em_matches_sklearn_on_expanded_data_same_init() -> None:
    X, w = _data()
    X_exp = np.repeat(X, w.astype(int), axis=0)
    weights0, means0, covs0 = _init_params(X)
    common = dict(reg_covar=1e-6, max_iter=500, tol=1e-10)

    ref = sklearn_mixture.GaussianMixture(
        n_components=K,
        covariance_type="full",
        weights_init=weights0,
        means_init=means0,
        precisions_init=np.linalg.inv(covs0),
        random_state=0,
        **common,
    ).fit(X_exp)
    ours = WeightedGaussianMixture(
        K,
        weights_init=weights0,
        means_init=means0,
        covariances_init=covs0,
        rng=np.random.default_rng(0),
        **common,
    ).fit(X, w)

    assert ours.converged_ and ref.converged_
    ref_ll = ref.score(X_exp)
    assert ours.score(X, w) == pytest.approx(ref_ll, rel=1e-6)
    assert ours.lower_bound_ == pytest.approx(ref.lower_bound_, rel=1e-6)
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ours.covariances_, ref.covariances_, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(ours.weights_, ref.weights_, rtol=1e-5, atol=1e-7)
    # per-sample log densities agree as well
    np.testing.assert_allclose(ours.score_samples(X), ref.score_samples(X), rtol=1e-6, atol=1e-6)


def test_weighted_em_matches_sklearn_with_own_init() -> None:
    """Independent (k-means) inits still reach the same optimum on separated blobs."""
    X, w = _data(1)
    X_exp = np.repeat(X, w.astype(int), axis=0)
    ref = sklearn_mixture.GaussianMixture(n_components=K, tol=1e-6, max_iter=300, random_state=0).fit(X_exp)
    ours = WeightedGaussianMixture(K, tol=1e-6, max_iter=300, n_init=2, rng=np.random.default_rng(3)).fit(X, w)
    assert ours.score(X, w) == pytest.approx(ref.score(X_exp), rel=1e-3)
    order = lambda m: m[np.lexsort(m.T[::-1])]  # noqa: E731 - compare up to permutation
    np.testing.assert_allclose(order(ours.means_), order(ref.means_), atol=1e-2)


def test_uniform_weights_equal_unweighted_and_scale_invariance() -> None:
    X, w = _data(2)
    kw = dict(tol=1e-8, max_iter=300)
    a = WeightedGaussianMixture(K, rng=np.random.default_rng(7), **kw).fit(X)
    b = WeightedGaussianMixture(K, rng=np.random.default_rng(7), **kw).fit(X, np.full(X.shape[0], 3.7))
    np.testing.assert_allclose(a.means_, b.means_, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.covariances_, b.covariances_, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.weights_, b.weights_, rtol=1e-10)

    c = WeightedGaussianMixture(K, rng=np.random.default_rng(7), **kw).fit(X, w)
    d = WeightedGaussianMixture(K, rng=np.random.default_rng(7), **kw).fit(X, 10.0 * w)
    np.testing.assert_allclose(c.means_, d.means_, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(c.covariances_, d.covariances_, rtol=1e-10, atol=1e-12)
    assert c.score(X, w) == pytest.approx(d.score(X, 10.0 * w), rel=1e-12)


def test_zero_weights_ignored() -> None:
    X, w = _data(3)
    rng = np.random.default_rng(0)
    junk = rng.uniform(-50, 50, size=(20, 3))
    kw = dict(tol=1e-8, max_iter=300)
    a = WeightedGaussianMixture(K, rng=np.random.default_rng(1), **kw).fit(X, w)
    b = WeightedGaussianMixture(K, rng=np.random.default_rng(1), **kw).fit(
        np.concatenate([X, junk]), np.concatenate([w, np.zeros(20)])
    )
    np.testing.assert_allclose(a.means_, b.means_, rtol=1e-8, atol=1e-10)


def test_sample_and_density_consistency() -> None:
    X, w = _data(4)
    gmm = WeightedGaussianMixture(K, tol=1e-6, rng=np.random.default_rng(0)).fit(X, w)
    S = gmm.sample(20000, np.random.default_rng(5))
    assert S.shape == (20000, 3)
    # overall mean of samples ~ mixture mean
    mix_mean = gmm.weights_ @ gmm.means_
    np.testing.assert_allclose(S.mean(axis=0), mix_mean, atol=0.1)
    # density integrates to ~1: importance estimate E_q[p/q] with q = the mixture itself is 1
    # by construction, so instead check score_samples against a direct formula for one point.
    x = X[:1]
    dens = 0.0
    for k in range(K):
        diff = x[0] - gmm.means_[k]
        cov = gmm.covariances_[k]
        dens += gmm.weights_[k] * np.exp(-0.5 * diff @ np.linalg.solve(cov, diff)) / np.sqrt(
            (2 * np.pi) ** 3 * np.linalg.det(cov)
        )
    assert gmm.score_samples(x)[0] == pytest.approx(np.log(dens), rel=1e-10)
    # determinism
    np.testing.assert_array_equal(gmm.sample(5, np.random.default_rng(1)), gmm.sample(5, np.random.default_rng(1)))


def test_input_validation() -> None:
    X, w = _data()
    with pytest.raises(ValueError, match="n_components"):
        WeightedGaussianMixture(4).fit(X[:3])
    with pytest.raises(ValueError, match="non-negative"):
        WeightedGaussianMixture(2).fit(X, -w)
    with pytest.raises(ValueError, match="all be zero"):
        WeightedGaussianMixture(2).fit(X, np.zeros_like(w))
    with pytest.raises(RuntimeError, match="not fitted"):
        WeightedGaussianMixture(2).score_samples(X)
    with pytest.raises(ValueError, match="n_components"):
        WeightedGaussianMixture(0)
