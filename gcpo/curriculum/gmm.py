r"""Full-covariance Gaussian mixture fitted by EM on *weighted* samples.

scikit-learn's :class:`~sklearn.mixture.GaussianMixture` has no
``sample_weight``; GCPO needs one because every achieved goal carries a
time-decayed weight :math:`w_i \ge 0`.  The weighted EM below maximises the
weighted log-likelihood

.. math::

    \mathcal{L}(\theta) = \sum_i \tilde w_i \log \sum_k \pi_k
        \mathcal{N}(x_i \mid \mu_k, \Sigma_k),
    \qquad \tilde w_i = w_i / \textstyle\sum_j w_j ,

i.e. the likelihood of a data set in which sample :math:`x_i` is repeated
proportionally to :math:`w_i`.  For integer weights this is *exactly* the
unweighted EM on the expanded data set, which is what the tests check
against scikit-learn.

E-step (log domain, log-sum-exp for stability):

.. math::

    \log r_{ik} = \log\pi_k + \log\mathcal{N}(x_i\mid\mu_k,\Sigma_k)
                  - \operatorname{logsumexp}_j\big(\log\pi_j
                  + \log\mathcal{N}(x_i\mid\mu_j,\Sigma_j)\big).

M-step (weights enter every sufficient statistic):

.. math::

    N_k = \sum_i \tilde w_i r_{ik},\quad
    \pi_k = N_k / \textstyle\sum_j N_j,\quad
    \mu_k = \frac{1}{N_k}\sum_i \tilde w_i r_{ik} x_i,\quad
    \Sigma_k = \frac{1}{N_k}\sum_i \tilde w_i r_{ik}(x_i-\mu_k)(x_i-\mu_k)^\top
               + \epsilon I,

with ``reg_covar`` :math:`=\epsilon` keeping every :math:`\Sigma_k` positive
definite.  Log densities use the Cholesky factor :math:`\Sigma_k = L_k L_k^\top`:

.. math::

    \log\mathcal{N}(x\mid\mu,\Sigma) = -\tfrac{d}{2}\log 2\pi
        - \textstyle\sum_j \log (L)_{jj} - \tfrac12\lVert L^{-1}(x-\mu)\rVert^2 .

EM stops when the change of the weighted mean log-likelihood between two
E-steps is below ``tol`` (same criterion and iteration counting as
scikit-learn) or after ``max_iter`` iterations.  Initialisation is weighted
k-means++ seeding (first centre drawn with probability :math:`\propto w_i`,
later ones :math:`\propto w_i D(x_i)^2`) optionally refined by weighted
Lloyd iterations; hard assignments are turned into initial parameters by one
M-step.  With ``n_init > 1`` the best of several initialisations (highest
final weighted log-likelihood) is kept.  All randomness comes from an
explicit :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import math
import warnings
from typing import Literal

import numpy as np

__all__ = ["WeightedGaussianMixture", "logsumexp"]

_LOG_2PI = math.log(2.0 * math.pi)
# Same floor scikit-learn adds to the component masses N_k, so that an empty
# component does not divide by zero.
_EPS = 10.0 * np.finfo(np.float64).eps


def logsumexp(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """Numerically stable ``log(sum(exp(a), axis))`` (handles all ``-inf`` rows)."""
    a = np.asarray(a, dtype=np.float64)
    a_max = np.max(a, axis=axis, keepdims=True)
    a_max = np.where(np.isfinite(a_max), a_max, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - a_max), axis=axis, keepdims=True)) + a_max
    return np.squeeze(out, axis=axis)


def _cholesky(covariances: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a stack of covariance matrices ``(K, d, d)``."""
    try:
        return np.linalg.cholesky(covariances)
    except np.linalg.LinAlgError:
        raise ValueError(
            "Fitted covariance is not positive definite (a component collapsed "
            "onto too few distinct points); increase reg_covar or reduce "
            "n_components."
        ) from None


def _precision_cholesky(chol: np.ndarray) -> np.ndarray:
    r"""Return :math:`P_k = L_k^{-\top}` so that :math:`(x-\mu)^\top P_k = (L_k^{-1}(x-\mu))^\top`."""
    d = chol.shape[-1]
    eye = np.broadcast_to(np.eye(d), chol.shape)
    return np.transpose(np.linalg.solve(chol, eye), (0, 2, 1))


class WeightedGaussianMixture:
    """Full-covariance Gaussian mixture model fitted by weighted EM.

    Args:
        n_components: number of mixture components ``K``.
        reg_covar: non-negative ridge added to every covariance diagonal.
        max_iter: maximum number of EM iterations per initialisation.
        tol: convergence threshold on the change of the weighted mean
            log-likelihood between consecutive E-steps.
        n_init: number of initialisations; the best fit is kept.
        init_params: ``"kmeans"`` (weighted k-means++ seeding followed by up
            to ``kmeans_iter`` weighted Lloyd steps) or ``"k-means++"``
            (seeding only).
        kmeans_iter: Lloyd iterations used by ``init_params="kmeans"``.
        weights_init, means_init, covariances_init: optional user-supplied
            initial parameters (shapes ``(K,)``, ``(K, d)``, ``(K, d, d)``);
            any supplied one overrides the data-driven initialisation (then
            every ``n_init`` round starts from it).
        rng: source of randomness (a Generator, or a seed for
            :func:`numpy.random.default_rng`).  ``None`` uses seed 0 so that
            results are reproducible by default.

    Attributes (after :meth:`fit`):
        weights_ (K,), means_ (K, d), covariances_ (K, d, d),
        precisions_cholesky_ (K, d, d), converged_ (bool), n_iter_ (int),
        lower_bound_ (float, weighted mean log-likelihood at the last E-step).
    """

    def __init__(
        self,
        n_components: int = 1,
        *,
        reg_covar: float = 1e-6,
        max_iter: int = 100,
        tol: float = 1e-3,
        n_init: int = 1,
        init_params: Literal["kmeans", "k-means++"] = "kmeans",
        kmeans_iter: int = 10,
        weights_init: np.ndarray | None = None,
        means_init: np.ndarray | None = None,
        covariances_init: np.ndarray | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        if isinstance(n_components, bool) or int(n_components) != n_components or n_components < 1:
            raise ValueError(f"n_components must be a positive integer, got {n_components!r}")
        if not (math.isfinite(reg_covar) and reg_covar >= 0.0):
            raise ValueError(f"reg_covar must be a finite non-negative number, got {reg_covar!r}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
        if not (math.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"tol must be a finite non-negative number, got {tol!r}")
        if int(n_init) != n_init or n_init < 1:
            raise ValueError(f"n_init must be a positive integer, got {n_init!r}")
        if init_params not in ("kmeans", "k-means++"):
            raise ValueError(
                f"init_params must be one of ['kmeans', 'k-means++'], got {init_params!r}"
            )
        if int(kmeans_iter) != kmeans_iter or kmeans_iter < 0:
            raise ValueError(f"kmeans_iter must be a non-negative integer, got {kmeans_iter!r}")
        self.n_components = int(n_components)
        self.reg_covar = float(reg_covar)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.n_init = int(n_init)
        self.init_params = init_params
        self.kmeans_iter = int(kmeans_iter)
        self.weights_init = None if weights_init is None else np.asarray(weights_init, dtype=np.float64)
        self.means_init = None if means_init is None else np.asarray(means_init, dtype=np.float64)
        self.covariances_init = (
            None if covariances_init is None else np.asarray(covariances_init, dtype=np.float64)
        )
        self.rng: np.random.Generator = (
            rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
        )

        self.weights_: np.ndarray | None = None
        self.means_: np.ndarray | None = None
        self.covariances_: np.ndarray | None = None
        self.precisions_cholesky_: np.ndarray | None = None
        self.converged_: bool = False
        self.n_iter_: int = 0
        self.lower_bound_: float = -math.inf

    # ---------------------------------------------------------------- helpers
    @property
    def is_fitted(self) -> bool:
        return self.means_ is not None

    def _check_fitted(self) -> None:
        if not self.is_fitted:
            raise RuntimeError("WeightedGaussianMixture is not fitted; call fit() first")

    @staticmethod
    def _check_X(X: np.ndarray, d: int | None = None) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2:
            raise ValueError(f"X must be 2-D (n_samples, n_features), got shape {X.shape}")
        if d is not None and X.shape[1] != d:
            raise ValueError(f"X has {X.shape[1]} features, model expects {d}")
        if not np.all(np.isfinite(X)):
            raise ValueError("X must be finite (found NaN or inf)")
        return X

    @staticmethod
    def _normalise_weights(weights: np.ndarray | None, n: int) -> np.ndarray:
        if weights is None:
            return np.full(n, 1.0 / n)
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape[0] != n:
            raise ValueError(f"weights has {w.shape[0]} entries, X has {n} rows")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weights must be finite and non-negative")
        total = w.sum()
        if total <= 0.0:
            raise ValueError("weights must not all be zero")
        return w / total

    def _estimate_log_gaussian(self, X: np.ndarray, means: np.ndarray, prec_chol: np.ndarray) -> np.ndarray:
        """``log N(x_i | mu_k, Sigma_k)`` for all i, k, shape ``(n, K)``."""
        d = X.shape[1]
        # log det(L^{-T}) = -sum log diag(L)
        log_det = np.sum(np.log(np.diagonal(prec_chol, axis1=1, axis2=2)), axis=1)  # (K,)
        # y_ik = (x_i - mu_k)^T P_k  -> squared Mahalanobis distance = ||y_ik||^2
        y = np.einsum("nd,kde->nke", X, prec_chol) - np.einsum("kd,kde->ke", means, prec_chol)[None]
        maha = np.sum(y * y, axis=2)
        return -0.5 * (d * _LOG_2PI + maha) + log_det[None, :]

    def _e_step(
        self, X: np.ndarray, w: np.ndarray, weights: np.ndarray, means: np.ndarray, prec_chol: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """Return (weighted mean log-likelihood, log responsibilities ``(n, K)``)."""
        with np.errstate(divide="ignore"):
            log_weighted = self._estimate_log_gaussian(X, means, prec_chol) + np.log(weights)[None, :]
        log_norm = logsumexp(log_weighted, axis=1)
        log_resp = log_weighted - log_norm[:, None]
        return float(np.dot(w, log_norm)), log_resp

    def _m_step(
        self, X: np.ndarray, w: np.ndarray, resp: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Weighted M-step from responsibilities ``resp`` (n, K); ``w`` sums to 1."""
        d = X.shape[1]
        wr = resp * w[:, None]  # (n, K): w_i r_ik
        nk = wr.sum(axis=0) + _EPS  # (K,)
        means = (wr.T @ X) / nk[:, None]
        covs = np.empty((self.n_components, d, d))
        for k in range(self.n_components):
            diff = X - means[k]
            covs[k] = (wr[:, k, None] * diff).T @ diff / nk[k]
            covs[k].flat[:: d + 1] += self.reg_covar
        weights = nk / nk.sum()
        prec_chol = _precision_cholesky(_cholesky(covs))
        return weights, means, covs, prec_chol

    def _kmeanspp(self, X: np.ndarray, w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Weighted k-means++ seeding, returns ``(K, d)`` centres."""
        n = X.shape[0]
        K = self.n_components
        centres = np.empty((K, X.shape[1]))
        idx = rng.choice(n, p=w)
        centres[0] = X[idx]
        d2 = np.sum((X - centres[0]) ** 2, axis=1)
        for k in range(1, K):
            p = w * d2
            total = p.sum()
            if total <= 0.0:  # fewer distinct (positive-weight) points than K
                p = w
                total = 1.0
            idx = rng.choice(n, p=p / total)
            centres[k] = X[idx]
            d2 = np.minimum(d2, np.sum((X - centres[k]) ** 2, axis=1))
        return centres

    def _initial_resp(self, X: np.ndarray, w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        centres = self._kmeanspp(X, w, rng)
        labels = np.argmin(((X[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        if self.init_params == "kmeans":
            for _ in range(self.kmeans_iter):
                new = centres.copy()
                for k in range(self.n_components):
                    mask = labels == k
                    wk = w[mask].sum()
                    if wk > 0.0:  # empty clusters keep their centre
                        new[k] = w[mask] @ X[mask] / wk
                centres = new
                new_labels = np.argmin(((X[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
                if np.array_equal(new_labels, labels):
                    break
                labels = new_labels
        resp = np.zeros((X.shape[0], self.n_components))
        resp[np.arange(X.shape[0]), labels] = 1.0
        return resp

    def _initialise(
        self, X: np.ndarray, w: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        K, d = self.n_components, X.shape[1]
        user = (self.weights_init, self.means_init, self.covariances_init)
        if all(p is not None for p in user):
            weights, means, covs = (np.array(p, dtype=np.float64) for p in user)
        else:
            weights, means, covs, _ = self._m_step(X, w, self._initial_resp(X, w, rng))
            if self.weights_init is not None:
                weights = np.array(self.weights_init, dtype=np.float64)
            if self.means_init is not None:
                means = np.array(self.means_init, dtype=np.float64)
            if self.covariances_init is not None:
                covs = np.array(self.covariances_init, dtype=np.float64)
        if weights.shape != (K,) or means.shape != (K, d) or covs.shape != (K, d, d):
            raise ValueError(
                f"initial parameters must have shapes ({K},), ({K}, {d}), ({K}, {d}, {d}); "
                f"got {weights.shape}, {means.shape}, {covs.shape}"
            )
        if np.any(weights < 0) or not math.isclose(weights.sum(), 1.0, rel_tol=1e-6):
            raise ValueError("weights_init must be non-negative and sum to 1")
        return weights, means, covs, _precision_cholesky(_cholesky(covs))

    # -------------------------------------------------------------------- API
    def fit(self, X: np.ndarray, weights: np.ndarray | None = None) -> WeightedGaussianMixture:
        """Fit the mixture to rows of ``X`` with non-negative sample ``weights``.

        Weights are normalised to sum to one, so ``w`` and ``c * w`` (``c > 0``)
        give identical fits; ``weights=None`` is the ordinary unweighted EM.
        At least ``n_components`` samples with positive weight are required.
        """
        X = self._check_X(X)
        n = X.shape[0]
        w = self._normalise_weights(weights, n) if n else None
        n_pos = 0 if w is None else int(np.count_nonzero(w > 0))
        if n_pos < self.n_components:
            raise ValueError(
                f"need at least n_components={self.n_components} samples with positive "
                f"weight, got {n_pos}"
            )
        assert w is not None
        # Zero-weight rows contribute nothing to any statistic: drop them.
        keep = w > 0
        X, w = X[keep], w[keep]

        best: tuple[float, tuple[np.ndarray, ...], bool, int] | None = None
        for _ in range(self.n_init):
            params = self._initialise(X, w, self.rng)
            lower_bound = -math.inf
            converged = False
            n_iter = 0
            for n_iter in range(1, self.max_iter + 1):
                prev = lower_bound
                lower_bound, log_resp = self._e_step(X, w, params[0], params[1], params[3])
                params = self._m_step(X, w, np.exp(log_resp))
                if abs(lower_bound - prev) < self.tol:
                    converged = True
                    break
            if best is None or lower_bound > best[0]:
                best = (lower_bound, params, converged, n_iter)

        assert best is not None
        lower_bound, params, converged, n_iter = best
        if not converged:
            warnings.warn(
                f"WeightedGaussianMixture did not converge in max_iter={self.max_iter} "
                f"iterations (tol={self.tol}); consider increasing max_iter or tol.",
                RuntimeWarning,
                stacklevel=2,
            )
        self.weights_, self.means_, self.covariances_, self.precisions_cholesky_ = params
        self.lower_bound_ = float(lower_bound)
        self.converged_ = bool(converged)
        self.n_iter_ = int(n_iter)
        return self

    def score_samples(self, X: np.ndarray) -> np.ndarray:
        """Log density ``log p(x_i) = logsumexp_k(log pi_k + log N(x_i|mu_k,Sigma_k))`` per row."""
        self._check_fitted()
        assert self.means_ is not None and self.weights_ is not None and self.precisions_cholesky_ is not None
        X = self._check_X(X, self.means_.shape[1])
        with np.errstate(divide="ignore"):
            log_weighted = (
                self._estimate_log_gaussian(X, self.means_, self.precisions_cholesky_)
                + np.log(self.weights_)[None, :]
            )
        return logsumexp(log_weighted, axis=1)

    def score(self, X: np.ndarray, weights: np.ndarray | None = None) -> float:
        """Weighted mean log-likelihood ``sum_i w_i log p(x_i) / sum_i w_i``.

        With ``weights=None`` this is the plain mean, identical to
        scikit-learn's ``GaussianMixture.score``.
        """
        log_p = self.score_samples(X)
        if log_p.shape[0] == 0:
            raise ValueError("cannot score an empty X")
        w = self._normalise_weights(weights, log_p.shape[0])
        return float(np.dot(w, log_p))

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Posterior responsibilities ``r_ik``, shape ``(n, K)``."""
        self._check_fitted()
        assert self.means_ is not None and self.weights_ is not None and self.precisions_cholesky_ is not None
        X = self._check_X(X, self.means_.shape[1])
        w = np.full(X.shape[0], 1.0 / max(X.shape[0], 1))
        _, log_resp = self._e_step(X, w, self.weights_, self.means_, self.precisions_cholesky_)
        return np.exp(log_resp)

    def sample(self, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """Draw ``n`` i.i.d. samples, shape ``(n, d)``, in random component order.

        Component labels are drawn from ``Categorical(pi)`` and each sample is
        ``mu_k + L_k z`` with ``z ~ N(0, I)``.  ``rng`` defaults to the model's
        own generator.
        """
        self._check_fitted()
        assert self.means_ is not None and self.weights_ is not None and self.covariances_ is not None
        if int(n) != n or n < 0:
            raise ValueError(f"n must be a non-negative integer, got {n!r}")
        n = int(n)
        rng = self.rng if rng is None else rng
        d = self.means_.shape[1]
        if n == 0:
            return np.empty((0, d))
        chol = _cholesky(self.covariances_)
        labels = rng.choice(self.n_components, size=n, p=self.weights_ / self.weights_.sum())
        z = rng.standard_normal((n, d))
        return self.means_[labels] + np.einsum("nij,nj->ni", chol[labels], z)
