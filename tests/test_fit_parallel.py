"""The compiled fitting kernels against their definitions, and fits side by side in threads:
the same model for any number of threads."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture
from threadpoolctl import threadpool_info

from dsmp.errors import DsmpError
from dsmp.learn import lpv, lpv_kernels
from dsmp.learn.fit import fit_options, fit_policy, lyapunov_of, thin
from dsmp.learn.gmm import em_full, fit_gmm
from dsmp.learn.selection import dtw, folds, select, tally
from dsmp.metrics import dtw_distance
from tests.test_fidelity import curved_raws, dataset_of


def _mixture_data(rng: np.random.Generator, k: int, d: int, n: int) -> np.ndarray:
    centres = 3.0 * rng.normal(size=(k, d))
    z = np.concatenate([c + 0.5 * rng.normal(size=(n // k, d)) @ rng.normal(size=(d, d))
                        for c in centres])
    return (z - z.mean(axis=0)) / z.std(axis=0)


@pytest.mark.parametrize("tol", [1e-4, 0.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_em_is_scikit_learns_em(seed: int, tol: float) -> None:
    """From the same start, the compiled EM takes scikit-learn's steps (Eq. 4-6 by EM)."""
    rng = np.random.default_rng(seed)
    k, d = 3 + seed, 6
    z = _mixture_data(rng, k, d, 900)
    weights = np.full(k, 1.0 / k)
    means = z[rng.choice(len(z), k, replace=False)]
    covs = np.stack([np.cov(z.T) + 1e-3 * np.eye(d)] * k)
    sk = SkGaussianMixture(k, covariance_type="full", reg_covar=1e-3, max_iter=60, tol=tol,
                           weights_init=weights, means_init=means,
                           precisions_init=np.linalg.inv(covs))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        sk.fit(z)
    w, mu, cov, n_iter, converged, ok = em_full(np.ascontiguousarray(z.T), weights, means, covs,
                                                1e-3, 60, tol)
    assert ok and n_iter == sk.n_iter_ and converged == sk.converged_
    np.testing.assert_allclose(w, sk.weights_, rtol=0, atol=1e-10)
    np.testing.assert_allclose(mu, sk.means_, rtol=0, atol=1e-10)
    np.testing.assert_allclose(cov, sk.covariances_, rtol=0, atol=1e-10)


def test_em_reports_a_covariance_that_is_not_positive_definite() -> None:
    z = np.ascontiguousarray(np.random.default_rng(0).normal(size=(2, 50)))
    bad = np.stack([np.array([[1.0, 2.0], [2.0, 1.0]])])  # indefinite
    assert not em_full(z, np.ones(1), np.zeros((1, 2)), bad, 1e-3, 10, 1e-4)[5]
    assert np.isfinite(fit_gmm(z.T, 2, seed=0).log_likelihood)


def test_lpv_objective_is_the_residual_and_its_gradient() -> None:
    """``|W M - V|^2`` from the precomputed Gram matrix equals the residual summed over the
    samples, and the analytic gradient matches central differences."""
    rng = np.random.default_rng(3)
    n, d, k = 300, 3, 4
    x = rng.normal(size=(n, d))
    v = -x @ rng.normal(size=(d, d)) + 0.1 * rng.normal(size=(n, d))
    h = rng.dirichlet(np.ones(k), size=n)
    a = rng.normal(size=(d, d))
    p = a @ a.T + np.eye(d)
    p_inv = np.linalg.inv(p)
    alpha, norm = 0.4, float(n * np.mean(np.sum(v**2, axis=1)))
    w_all = (h[:, :, None] * x[:, None, :]).reshape(n, k * d)
    gram, cross, vv = w_all.T @ w_all, w_all.T @ v, float(np.sum(v * v))
    theta = 0.5 * rng.normal(size=k * (d * (d + 1) // 2 + d * (d - 1) // 2))
    value, grad = lpv_kernels.objective(theta, gram, cross, vv, p, p_inv, alpha, k, d,
                                        norm)
    gains, ls, b = lpv_kernels.gains(theta, p, p_inv, alpha, k, d)
    for i in range(k):  # A_k = (S_k - L_k L_k^T - alpha P^-1) P with S_k skew
        skew = b[i] + ls[i] @ ls[i].T + alpha * p_inv
        np.testing.assert_allclose(skew, -skew.T, atol=1e-12)
        np.testing.assert_allclose(gains[i], b[i] @ p, atol=1e-12)
    residual = np.einsum("nk,kij,nj->ni", h, gains, x) - v
    direct = float(np.sum(residual**2)) / norm + lpv_kernels.RIDGE * float(theta @ theta)
    assert value == pytest.approx(direct, rel=1e-12)
    step = 1e-6
    def j(t: np.ndarray) -> float:
        return lpv_kernels.objective(t, gram, cross, vv, p, p_inv, alpha, k, d, norm)[0]

    numeric = np.array([(j(theta + step * e) - j(theta - step * e)) / (2 * step)
                        for e in np.eye(len(theta))])
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8)


def test_the_compiled_euler_step_is_the_certificates() -> None:
    """The bisection of :func:`lpv.slow_down` runs compiled; its contraction and norm are the
    certificate's (NumPy), and the slowed systems keep the required step and rate."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 3))
    p = a @ a.T + 0.5 * np.eye(3)
    gains = lpv_kernels.gains(rng.normal(size=4 * 9), p, np.linalg.inv(p), 0.5, 4, 3)[0]
    sigma, norm = lpv.contractions(gains, p)
    w, vecs = np.linalg.eigh(p)
    root, inv_root = (vecs * np.sqrt(w)) @ vecs.T, (vecs / np.sqrt(w)) @ vecs.T
    for i, gain in enumerate(gains):
        compiled = lpv_kernels.contraction_of(gain, root, inv_root)
        np.testing.assert_allclose(compiled, (sigma[i], norm[i]), rtol=1e-12)
    alpha = 0.5
    assert lpv.contraction(gains, p)[0] >= alpha * (1 - 1e-9)  # A = (S - L L^T - a P^-1) P
    step = 0.5 * lpv.euler_step(gains, p) + 0.5 / alpha  # forces blending toward -alpha I
    slowed = lpv.slow_down(gains, p, alpha, step)
    assert lpv.euler_step(slowed, p) >= step * (1 - 1e-12)  # bisected in compiled code
    assert lpv.contraction(slowed, p)[0] >= alpha * (1 - 1e-9)


def test_dtw_is_the_metric() -> None:
    rng = np.random.default_rng(5)
    for n, m in ((100, 100), (37, 80), (80, 37), (1, 6)):
        a = np.cumsum(rng.normal(size=(n, 3)), axis=0)
        b = np.cumsum(rng.normal(size=(m, 3)), axis=0)
        assert dtw(a, b) == pytest.approx(dtw_distance(a, b), rel=1e-14)


def test_tally_is_select_from_precomputed_folds() -> None:
    """The choice from results computed in any order is :func:`select`'s: the lowest mean
    score, a failing fit takes its candidate out."""
    candidates = [(3, "global"), (5, "global"), (3, "lpv")]

    def fit(train: list[int], k: int, mode: str) -> tuple[int, str, int]:
        if (k, mode) == (5, "global") and 4 in train:
            raise ValueError("does not fit")
        return k, mode, sum(train)

    def score(model: tuple[int, str, int], demo: int) -> float:
        k, mode, total = model
        return 0.1 * k + (0.0 if mode == "lpv" else 0.05) + 0.01 * total + 0.001 * demo

    chosen, record = select(candidates, 6, fit, score)
    splits = folds(6)
    results = {}
    for k, mode in reversed(candidates):  # computed in another order
        for f in reversed(range(len(splits))):
            try:
                model = fit(splits[f][0], k, mode)
            except ValueError as exc:
                results[(k, mode, f)] = exc
                continue
            results[(k, mode, f)] = [score(model, i) for i in splits[f][1]]
    assert tally(candidates, len(splits), lambda k, m, f: results[(k, m, f)]) == (chosen,
                                                                                 record)
    assert chosen == (3, "lpv") and record[1]["score"] is None
    assert record[1]["error"] == "does not fit"


def _assert_same_policy(a: object, b: object) -> None:
    for ds_a, ds_b in zip(a.systems, b.systems, strict=True):  # type: ignore[attr-defined]
        assert ds_a.stability == ds_b.stability
        assert ds_a.info["selection"] == ds_b.info["selection"]
        for name in ("priors", "means", "covariances"):
            np.testing.assert_array_equal(getattr(ds_a.gmr, name), getattr(ds_b.gmr, name))
    np.testing.assert_array_equal(a.coupling.gmr.means, b.coupling.gmr.means)  # type: ignore


def test_the_model_does_not_depend_on_the_number_of_threads() -> None:
    """dsmp fit's defaults (held-out selection of K and mode for both DS, the coupling's K):
    the fits run side by side, combined in a fixed order, bit for bit the serial model."""
    dataset = dataset_of(curved_raws(n_demos=4))
    options = fit_options(seed=2, samples_per_demo=60)
    serial = fit_policy(dataset, options, jobs=1)
    _assert_same_policy(serial, fit_policy(dataset, options, jobs=2))
    _assert_same_policy(serial, fit_policy(dataset, options, jobs=3))
    assert serial.position.info["selection"]["candidates"]


def test_every_fold_shares_one_lyapunov_candidate() -> None:
    """V depends on the demonstrations only: learned once per fold and kind, it is the one
    :func:`lyapunov_of` learns for the model's demonstrations."""
    dataset = dataset_of(curved_raws(n_demos=3))
    options = fit_options(seed=1, samples_per_demo=60, stability="global",
                          orientation_coupling="none")
    policy = fit_policy(dataset, options, jobs=2)
    dataset = thin(dataset, options.samples_per_demo)
    ds = policy.position
    states = np.vstack([d.position for d in dataset.demos])
    velocities = np.vstack([d.velocity for d in dataset.demos])
    phase = np.concatenate([d.t / d.t[-1] for d in dataset.demos])
    alone = lyapunov_of(states[:, :3], velocities, np.zeros(3), phase, options.lyapunov,
                        options)
    np.testing.assert_array_equal(ds.field.lyapunov.p0, alone.p0)


def test_the_fit_leaves_the_thread_limits_as_it_found_them() -> None:
    """BLAS and OpenMP run one thread during a fit (no threads spinning against a busy
    machine), and the caller's limits are back afterwards."""
    dataset = dataset_of(curved_raws(n_demos=2))
    before = [lib["num_threads"] for lib in threadpool_info()]
    fit_policy(dataset, fit_options(components=2, selection="bic", stability="global"))
    assert [lib["num_threads"] for lib in threadpool_info()] == before
    with pytest.raises(DsmpError, match="at least 1"):
        fit_policy(dataset, fit_options(), jobs=0)


def test_a_failing_fit_is_reported_as_before() -> None:
    """An error in one model is the error of the first model in the serial order."""
    dataset = dataset_of(curved_raws(n_demos=2, n=12))
    with pytest.raises(DsmpError, match="position model") as excinfo:
        fit_policy(dataset, fit_options(components=9, samples_per_demo=0, selection="bic",
                                        stability="global"), jobs=2)
    assert "more than the data allow" in str(excinfo.value)
