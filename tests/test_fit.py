"""GMM fitting (Eq. 4-6): initialisations, BIC, regularisation, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from dsmp.errors import DsmpError
from dsmp.learn.gmm import fit_gmm, fit_gmm_bic, max_components, n_parameters


def clusters(rng: np.random.Generator, centres: np.ndarray, n: int, spread: float) -> np.ndarray:
    return np.concatenate([c + spread * rng.normal(size=(n, centres.shape[1])) for c in centres])


def test_bic_finds_well_separated_clusters() -> None:
    rng = np.random.default_rng(0)
    centres = np.array([[0, 0, 0, 0], [5, 5, 0, 0], [0, 5, 5, 5]], float)
    data = clusters(rng, centres, 200, 0.3)
    for init in ("mesh", "kmeans++"):
        result = fit_gmm_bic(data, range(1, 7), init=init, seed=0,
                             phase=np.linspace(0, 1, len(data)))
        assert result.gmm.n_components == 3, result.bic_curve
        assert [k for k, _ in result.bic_curve] == list(range(1, 7))
        found = np.sort(result.gmm.means[:, 0] + result.gmm.means[:, 2])
        np.testing.assert_allclose(found, [0, 5, 5], atol=0.1)


def test_fit_is_deterministic_given_seed() -> None:
    rng = np.random.default_rng(1)
    data = rng.normal(size=(400, 6)) @ rng.normal(size=(6, 6))
    for init in ("mesh", "kmeans++"):
        a = fit_gmm(data, 4, init=init, seed=3)
        b = fit_gmm(data, 4, init=init, seed=3)
        np.testing.assert_array_equal(a.gmm.means, b.gmm.means)
        np.testing.assert_array_equal(a.gmm.covariances, b.gmm.covariances)
        np.testing.assert_array_equal(a.gmm.priors, b.gmm.priors)


def test_regularisation_is_explicit_and_in_data_units() -> None:
    """A straight line is rank-deficient; the recorded diagonal keeps covariances SPD."""
    t = np.linspace(0, 1, 300)
    line = np.stack([t, 2 * t, -t, np.ones_like(t), 2 * np.ones_like(t), -np.ones_like(t)], 1)
    line[:, 3:] += 1e-3 * np.sin(40 * t)[:, None]  # near-constant velocity
    result = fit_gmm(line, 3, reg_covar=1e-3)
    np.testing.assert_allclose(result.reg_diagonal, 1e-3 * line.std(axis=0) ** 2)
    for cov in result.gmm.covariances:
        eig = np.linalg.eigvalsh(cov)
        assert eig.min() >= 0.99 * result.reg_diagonal.min()
    assert np.isfinite(result.log_likelihood)


def test_log_likelihood_and_bic_are_consistent() -> None:
    rng = np.random.default_rng(2)
    data = rng.normal(size=(300, 4))
    result = fit_gmm(data, 2, seed=0)
    ll = result.gmm.log_pdf(data).sum()
    assert result.log_likelihood == pytest.approx(ll)
    assert result.bic == pytest.approx(-2 * ll + n_parameters(2, 4) * np.log(300))
    # a single Gaussian's ML fit: log-likelihood of the sample mean and covariance
    one = fit_gmm(data, 1, reg_covar=1e-9)
    cov = np.cov(data.T, bias=True)
    want = -0.5 * 300 * (4 * np.log(2 * np.pi) + np.log(np.linalg.det(cov)) + 4)
    assert one.log_likelihood == pytest.approx(want, rel=1e-6)


def test_too_many_components_is_a_user_error() -> None:
    data = np.random.default_rng(3).normal(size=(30, 6))
    assert max_components(30, 6) == 4
    with pytest.raises(DsmpError, match="more than the data allow"):
        fit_gmm(data, 5)
    with pytest.raises(DsmpError, match="too few"):
        fit_gmm_bic(data[:5], range(1, 4))


def test_lloyd_gives_scikit_learns_k_means_labels() -> None:
    """The mesh initialisation's own Lloyd iterations (no scikit-learn import in a fit) label
    every sample as ``KMeans(init=seeds, n_init=1)`` does, on clustered, elongated and
    trajectory-like data; a cluster that empties is left to scikit-learn (``None``)."""
    from sklearn.cluster import KMeans

    from dsmp.learn.gmm import _mesh_centres, lloyd_labels

    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 600)
    cases = [rng.normal(size=(500, 4)) + np.repeat(rng.normal(0, 4, (5, 4)), 100, axis=0),
             rng.normal(size=(400, 6)) * np.array([10.0, 1, 1, 0.1, 0.1, 0.01]),
             np.stack([np.cos(3 * s), np.sin(5 * s), s, -3 * np.sin(3 * s), 5 * np.cos(5 * s),
                       np.ones_like(s)], axis=1) + 0.01 * rng.normal(size=(600, 6))]
    for z in cases:
        phase = np.linspace(0.0, 1.0, len(z))
        for k in (2, 3, 5, 8):
            seeds = _mesh_centres(z, phase, k)
            ours = lloyd_labels(z, seeds)
            theirs = KMeans(n_clusters=k, init=seeds, n_init=1).fit_predict(z)
            assert ours is not None
            np.testing.assert_array_equal(ours, theirs)
    # two seeds at one point: the second cluster is empty from the start
    z = cases[0]
    assert lloyd_labels(z, np.vstack([z[:1], z[:1], z[100:101]])) is None
    # a fit whose mesh seeds coincide (a held pose, then an empty phase slice) falls back
    held = np.vstack([np.full((250, 4), 0.5), rng.normal(size=(250, 4)) + 5.0])
    phase = np.r_[np.zeros(250), np.ones(250)]
    assert lloyd_labels((held - held.mean(0)) / held.std(0), _mesh_centres(
        (held - held.mean(0)) / held.std(0), phase, 3)) is None
    fit = fit_gmm(held, 3, init="mesh", phase=phase)
    assert np.all(np.isfinite(fit.gmm.means))
