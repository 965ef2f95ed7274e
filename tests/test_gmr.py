"""GMR (Eq. 7) against independent computations."""

from __future__ import annotations

import gmr
import numpy as np
import pytest
from conftest import random_mixture

from dsmp.learn.gmr import GaussianMixtureRegression


def closed_form_single(mean: np.ndarray, cov: np.ndarray, d: int, x: np.ndarray):
    """Conditional of one Gaussian: mu_y + S_yx S_xx^-1 (x - mu_x), S_yy - S_yx S_xx^-1 S_xy."""
    s_xx, s_xy, s_yx, s_yy = cov[:d, :d], cov[:d, d:], cov[d:, :d], cov[d:, d:]
    mean_y = mean[d:] + s_yx @ np.linalg.solve(s_xx, x - mean[:d])
    return mean_y, s_yy - s_yx @ np.linalg.solve(s_xx, s_xy)


@pytest.mark.parametrize("d", [1, 2, 3, 4])
def test_single_gaussian_matches_closed_form(d: int) -> None:
    rng = np.random.default_rng(d)
    priors, means, covs = random_mixture(rng, 1, 2 * d)
    model = GaussianMixtureRegression(priors, means, covs, in_dim=d)
    for _ in range(20):
        x = rng.normal(0, 2, d)
        want_mean, want_cov = closed_form_single(means[0], covs[0], d, x)
        got_mean, got_cov = model.predict_with_covariance(x)
        np.testing.assert_allclose(got_mean, want_mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got_cov, want_cov, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("k", "d", "seed"), [(2, 2, 0), (4, 3, 1), (8, 3, 2), (5, 4, 3)])
def test_mixture_matches_gmr_package(k: int, d: int, seed: int) -> None:
    """Mean and total conditional covariance agree with the `gmr` package to 1e-9."""
    rng = np.random.default_rng(seed)
    priors, means, covs = random_mixture(rng, k, 2 * d)
    ours = GaussianMixtureRegression(priors, means, covs, in_dim=d)
    ref = gmr.GMM(n_components=k, priors=priors, means=means, covariances=covs)
    xs = rng.normal(0, 1.5, (50, d))
    batch_mean, batch_cov = ours.predict_batch(xs, return_covariance=True)
    for i, x in enumerate(xs):
        cond = ref.condition(np.arange(d), x)
        mvn = cond.to_mvn()
        mean, cov = ours.predict_with_covariance(x)
        np.testing.assert_allclose(mean, mvn.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cov, mvn.covariance, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ours.predict(x), mvn.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ours.weights(x), cond.priors, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch_mean[i], mvn.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch_cov[i], mvn.covariance, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.predict_batch(xs), ref.predict(np.arange(d), xs),
                               rtol=0, atol=1e-9)


def test_batch_larger_than_chunk_matches_single() -> None:
    rng = np.random.default_rng(7)
    priors, means, covs = random_mixture(rng, 6, 6)
    model = GaussianMixtureRegression(priors, means, covs, in_dim=3)
    xs = rng.normal(0, 1, (9000, 3))
    batch = model.predict_batch(xs)
    for i in rng.choice(len(xs), 25, replace=False):
        np.testing.assert_allclose(batch[i], model.predict(xs[i]), rtol=0, atol=1e-12)


def test_far_away_state_is_finite() -> None:
    """Every density underflows far from the data; log-sum-exp keeps the answer finite."""
    rng = np.random.default_rng(3)
    priors, means, covs = random_mixture(rng, 4, 6)
    model = GaussianMixtureRegression(priors, means, covs, in_dim=3)
    for x in ([1e3, -1e3, 1e3], [1e6, 0, 0], [0, 0, -1e8]):
        mean, cov = model.predict_with_covariance(np.array(x, float))
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
        assert abs(model.weights(np.array(x, float)).sum() - 1.0) < 1e-12
    batch = model.predict_batch(np.array([[1e6, 0, 0], [0, 1e7, 0]]))
    assert np.all(np.isfinite(batch))


def test_covariance_is_symmetric_positive_semidefinite() -> None:
    rng = np.random.default_rng(11)
    priors, means, covs = random_mixture(rng, 5, 8)
    model = GaussianMixtureRegression(priors, means, covs, in_dim=4)
    _, batch_cov = model.predict_batch(rng.normal(0, 1, (200, 4)), return_covariance=True)
    np.testing.assert_allclose(batch_cov, batch_cov.transpose(0, 2, 1), atol=1e-14)
    assert np.linalg.eigvalsh(batch_cov).min() > 0


def test_repeated_queries_do_not_share_state() -> None:
    """The single-query path reuses buffers; results handed out must not change later."""
    rng = np.random.default_rng(5)
    priors, means, covs = random_mixture(rng, 3, 4)
    model = GaussianMixtureRegression(priors, means, covs, in_dim=2)
    a = model.predict(np.array([0.1, 0.2]))
    a_copy = a.copy()
    model.predict(np.array([-1.0, 2.0]))
    np.testing.assert_array_equal(a, a_copy)
