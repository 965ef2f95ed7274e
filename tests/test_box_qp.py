"""The compiled box-QP solver (``dsmp.control.box_qp``) against known optima and OSQP.

Problems are made with a known solution: pick ``x*``, which bounds hold it (a lower or an upper
bound, or ``lb == ub``) and strictly positive multipliers for them, then set
``q = g* - P x*`` with ``g*`` zero on the free coordinates.  Strict convexity makes ``x*`` the
only solution (up to the rounding of ``q``, which moves it by about ``eps cond(P)``).
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from numba import njit

from dsmp.control.box_qp import (
    INVALID,
    ITERATION_CAP,
    SOLVED,
    default_max_iter,
    kkt_residual,
    solve_box_qp,
)

SIZES = (1, 2, 6, 7, 12, 64)
CONDITIONS = (1.0, 1e3, 1e6, 1e8, 1e10)
ACTIVE = ("none", "some", "all")
KKT_TOL = 1e-9

Problem = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def spd(rng: np.random.Generator, n: int, cond: float, damping: float = 0.5) -> np.ndarray:
    """``P = A A^T + damping I`` with eigenvalues ``geomspace(1, cond, n)`` (random axes)."""
    u, _ = np.linalg.qr(rng.normal(size=(n, n)))
    ev = np.geomspace(1.0, cond, n) if n > 1 else np.ones(1)
    a = u * np.sqrt(ev - damping)
    p = a @ a.T + damping * np.eye(n)
    return 0.5 * (p + p.T)


def known_problem(rng: np.random.Generator, n: int, cond: float, active: str) -> Problem:
    """``(P, q, lb, ub, x*)`` whose optimum ``x*`` has the bounds named by ``active`` holding
    (``none``, ``some`` or ``all``; with ``some``/``all`` about 1 in 5 has ``lb == ub``)."""
    p = spd(rng, n, cond)
    x_star = rng.normal(size=n)
    held = {"none": np.zeros(n, bool), "some": rng.random(n) < 0.5,
            "all": np.ones(n, bool)}[active]
    fixed = rng.random(n) < 0.2 if active != "none" else np.zeros(n, bool)
    side = rng.choice([-1, 1], n)
    scale = np.sqrt(np.diag(p))
    g = np.where(held, -side * rng.uniform(0.1, 1.0, n) * scale, 0.0)
    g = np.where(fixed, rng.normal(size=n) * scale, g)  # any sign: the bound cannot move
    lb = x_star - rng.uniform(0.1, 2.0, n)
    ub = x_star + rng.uniform(0.1, 2.0, n)
    lb = np.where((held & (side < 0)) | fixed, x_star, lb)
    ub = np.where((held & (side > 0)) | fixed, x_star, ub)
    return p, g - p @ x_star, lb, ub, x_star


def objective(p: np.ndarray, q: np.ndarray, x: np.ndarray) -> float:
    return float(0.5 * x @ p @ x + q @ x)


def osqp_reference(p: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """OSQP at eps 1e-10 with polishing, clipped into the box."""
    n = len(q)
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.triu(p)), q=q, A=sp.identity(n, format="csc"), l=lb, u=ub,
                 verbose=False, eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=100000)
    with contextlib.redirect_stdout(io.StringIO()):  # "polishing not needed" notes
        result = solver.solve(raise_error=False)
    assert result.info.status_val == 1
    return np.clip(result.x, lb, ub)


def within_box(x: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(x)) and np.all(x >= lb) and np.all(x <= ub))


@pytest.mark.parametrize("cond", CONDITIONS)
def test_random_problems_match_the_known_optimum(cond: float) -> None:
    rng = np.random.default_rng(int(np.log10(cond)))
    # x* is fixed by the data to about eps cond(P) (the rounding of q)
    x_tol = 1e-6 if cond <= 1e8 else 2e-5
    for n in SIZES:
        for active in ACTIVE:
            for _ in range(8 if n < 64 else 3):
                p, q, lb, ub, x_star = known_problem(rng, n, cond, active)
                x, status, iterations = solve_box_qp(p, q, lb, ub, np.zeros(n), 0)
                assert status == SOLVED, (n, cond, active)
                assert 1 <= iterations <= default_max_iter(n)
                assert within_box(x, lb, ub)
                assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL
                err = np.max(np.abs(x - x_star)) / max(1.0, np.max(np.abs(x_star)))
                assert err <= x_tol, (n, cond, active, err)
                if active == "all":  # every coordinate on its bound: exact
                    assert np.array_equal(x, x_star)


@pytest.mark.parametrize("n", SIZES)
def test_random_boxes_match_osqp(n: int) -> None:
    """Boxes drawn without a planted optimum, checked against OSQP (polished, eps 1e-10)."""
    rng = np.random.default_rng(100 + n)
    for trial in range(12 if n < 64 else 4):
        cond = (1.0, 1e3, 1e6)[trial % 3]
        p = spd(rng, n, cond)
        q = rng.normal(size=n) * 3.0 * np.sqrt(cond)
        unconstrained = np.linalg.solve(p, -q)
        reach = np.max(np.abs(unconstrained))
        centre = unconstrained + rng.normal(size=n) * reach
        half = rng.uniform(0.05, 1.0, n) * reach
        lb, ub = centre - half, centre + half
        fixed = rng.random(n) < 0.15
        ub[fixed] = lb[fixed]
        x, status, _ = solve_box_qp(p, q, lb, ub, np.zeros(n), 0)
        assert status == SOLVED
        assert within_box(x, lb, ub)
        assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL
        ref = osqp_reference(p, q, lb, ub)
        scale = max(1.0, np.max(np.abs(ref)))
        assert np.max(np.abs(x - ref)) <= 1e-6 * scale
        # no worse than OSQP's, to the rounding of the objective's evaluation
        size = np.abs(x) @ np.abs(p) @ np.abs(x) + np.abs(q) @ np.abs(x)
        assert objective(p, q, x) <= objective(p, q, ref) + 1e-13 * size


def test_the_kkt_residual_sees_a_wrong_point() -> None:
    rng = np.random.default_rng(7)
    p, q, lb, ub, x_star = known_problem(rng, 7, 1e3, "some")
    assert kkt_residual(p, q, lb, ub, x_star) <= KKT_TOL
    moved = np.clip(x_star + 1e-4 * rng.normal(size=7), lb, ub)
    assert kkt_residual(p, q, lb, ub, moved) > 1e-6
    assert kkt_residual(p, q, lb, ub, ub + 1.0) > 0.1  # outside the box


def test_unbounded_looking_box_gives_the_unconstrained_optimum() -> None:
    rng = np.random.default_rng(3)
    for n in SIZES:
        p = spd(rng, n, 1e6)
        q = rng.normal(size=n)
        lb, ub = np.full(n, -1e30), np.full(n, 1e30)
        x, status, iterations = solve_box_qp(p, q, lb, ub, np.zeros(n), 0)
        assert status == SOLVED and iterations == 1
        expected = np.linalg.solve(p, -q)
        assert np.allclose(x, expected, rtol=1e-8, atol=1e-8 * np.max(np.abs(expected)))


def test_unequal_weights_are_solved_like_the_scaled_problem() -> None:
    """``D C D`` with ``D`` over 8 decades: the solution is ``D^{-1}`` times the scaled one
    (Cholesky does not feel the diagonal scaling, the positive-definiteness test neither)."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        n = 7
        p, q, lb, ub, x_star = known_problem(rng, n, 1e4, "some")
        d = 10.0 ** rng.uniform(-4, 4, n)
        ps, qs = d[:, None] * p * d[None, :], d * q  # x = d * y
        y, status, _ = solve_box_qp(ps, qs, lb / d, ub / d, np.zeros(n), 0)
        assert status == SOLVED
        assert kkt_residual(ps, qs, lb / d, ub / d, y) <= KKT_TOL
        assert np.allclose(d * y, x_star, rtol=1e-9, atol=1e-9)


def test_degenerate_boxes() -> None:
    n = 6
    p = spd(np.random.default_rng(5), n, 10.0)
    q = np.arange(n, dtype=float) - 2.5
    # every coordinate fixed
    lb = np.linspace(-1.0, 1.0, n)
    x, status, _ = solve_box_qp(p, q, lb, lb.copy(), np.zeros(n), 0)
    assert status == SOLVED and np.array_equal(x, lb)
    # all bounds hit at the same step length: added together, then the optimum
    x, status, iterations = solve_box_qp(np.eye(n), -2.0 * np.ones(n), -np.ones(n), np.ones(n),
                                         np.zeros(n), 0)
    assert status == SOLVED and np.array_equal(x, np.ones(n)) and iterations == 2
    # bounds hit within rounding of the same step length count as hit together
    rng = np.random.default_rng(6)
    target = 2.0 + 1e-13 * rng.random(n)
    x, status, iterations = solve_box_qp(np.eye(n), -target, -np.ones(n), np.ones(n),
                                         np.zeros(n), 0)
    assert status == SOLVED and np.array_equal(x, np.ones(n)) and iterations == 2
    # the unconstrained optimum exactly on the bounds (zero multipliers)
    x, status, _ = solve_box_qp(np.eye(n), -np.ones(n), -np.ones(n), np.ones(n), np.zeros(n), 0)
    assert status == SOLVED and np.array_equal(x, np.ones(n))
    # a box of zero width at zero
    x, status, _ = solve_box_qp(p, q, np.zeros(n), np.zeros(n), np.ones(n), 0)
    assert status == SOLVED and np.array_equal(x, np.zeros(n))


def test_many_exact_ties() -> None:
    """Small-integer data: exactly simultaneous bound hits and zero multipliers abound."""
    rng = np.random.default_rng(9)
    for _ in range(400):
        n = int(rng.choice([2, 3, 6, 7, 12]))
        a = rng.integers(-2, 3, size=(n, n)).astype(float)
        p = a @ a.T + np.eye(n)
        q = rng.integers(-3, 4, n).astype(float)
        lb = rng.integers(-2, 1, n).astype(float)
        ub = lb + rng.integers(0, 3, n)
        x0 = rng.integers(-3, 4, n).astype(float)
        x, status, _ = solve_box_qp(p, q, lb, ub, x0, 0)
        assert status == SOLVED
        assert within_box(x, lb, ub)
        assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL


def test_ill_conditioned_problems_do_not_cycle() -> None:
    """Up to cond 1e12 (and very unequal scaling): KKT to rounding, well inside the cap."""
    rng = np.random.default_rng(13)
    for trial in range(300):
        n = int(rng.choice([6, 7, 12]))
        p = spd(rng, n, 10.0 ** rng.uniform(8, 12))
        d = 10.0 ** rng.uniform(-3, 3, n) if trial % 2 else np.ones(n)
        p = d[:, None] * p * d[None, :]
        q = d * rng.normal(size=n) * 1e5
        lb, ub = -rng.uniform(0.0, 2.0, n), rng.uniform(0.0, 2.0, n)
        x, status, iterations = solve_box_qp(p, q, lb, ub, rng.normal(size=n), 0)
        assert status == SOLVED and iterations < default_max_iter(n)
        assert within_box(x, lb, ub)
        assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL


def test_zero_multipliers_on_ill_conditioned_problems() -> None:
    """Optima on bounds whose multipliers are exactly zero, cond up to 1e14, unequal scaling:
    where rounding decides the multipliers' signs, the method must still stop, at the KKT
    point."""
    rng = np.random.default_rng(37)
    for trial in range(400):
        n = int(rng.choice([6, 7, 12]))
        p = spd(rng, n, 10.0 ** rng.choice([4, 8, 12, 14]))
        d = 10.0 ** rng.uniform(-3, 3, n) if trial % 2 else np.ones(n)
        p = d[:, None] * p * d[None, :]
        x_star = rng.normal(size=n)
        held = rng.random(n) < 0.6
        side = rng.choice([-1, 1], n)
        lam = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.1, 1.0, n))
        g = np.where(held, -side * lam * np.sqrt(np.diag(p)), 0.0)
        lb = np.where(held & (side < 0), x_star, x_star - rng.uniform(0.1, 2.0, n))
        ub = np.where(held & (side > 0), x_star, x_star + rng.uniform(0.1, 2.0, n))
        x0 = rng.normal(size=n) if trial % 3 else np.zeros(n)
        q = g - p @ x_star
        x, status, iterations = solve_box_qp(p, q, lb, ub, x0, 0)
        assert status == SOLVED and iterations < default_max_iter(n)
        assert within_box(x, lb, ub)
        assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL


def test_singular_p_is_invalid() -> None:
    """Two equal rows (and columns) in ``P``: singular however scaled, at any size."""
    rng = np.random.default_rng(41)
    for _ in range(200):
        n = int(rng.choice([2, 3, 6, 7, 12, 64]))
        b = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3)
        i = int(rng.integers(0, n - 1))
        b[i + 1] = b[i]
        p = b @ b.T
        x, status, _ = solve_box_qp(p, rng.normal(size=n), -np.ones(n), np.ones(n),
                                    np.zeros(n), 0)
        assert status == INVALID and np.array_equal(x, np.zeros(n))


def test_nearly_singular_p_never_gives_nan() -> None:
    """Rank-deficient ``A A^T``: rounding leaves it singular or barely definite (cond 1e13 and
    beyond); either way a finite point within the box, and KKT when it is solved."""
    rng = np.random.default_rng(47)
    for _ in range(200):
        n = int(rng.choice([3, 6, 7, 12]))
        a = rng.normal(size=(n, n - 1 - int(rng.integers(0, 2)))) * 10.0 ** rng.uniform(-3, 3)
        p = a @ a.T
        q = rng.normal(size=n) * np.sqrt(np.max(np.diag(p)))
        lb, ub = -np.ones(n), np.ones(n)
        x, status, _ = solve_box_qp(p, q, lb, ub, np.zeros(n), 0)
        assert status in (SOLVED, INVALID) and within_box(x, lb, ub)
        if status == SOLVED:
            assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL


def test_the_symmetric_part_of_p_is_used() -> None:
    rng = np.random.default_rng(43)
    p, q, lb, ub, x_star = known_problem(rng, 7, 1e3, "some")
    skew = rng.normal(size=(7, 7))
    x, status, _ = solve_box_qp(p + skew - skew.T, q, lb, ub, np.zeros(7), 0)
    assert status == SOLVED and np.allclose(x, x_star, rtol=1e-10, atol=1e-10)


def drifting_sequence(seed: int, n: int = 7, steps: int = 600, dt: float = 0.01
                      ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Consecutive control steps of a toy arm: ``P = J^T W J`` + damping + centering, ``q``
    from a turning task velocity, the box from velocity limits and joint limits one step
    ahead; the joints integrate the solution (so some run into their limits)."""
    rng = np.random.default_rng(seed)
    j0, j1 = rng.normal(size=(6, n)), rng.normal(size=(6, n))
    w = np.diag([1e4, 1e4, 1e4, 1.0, 1.0, 1.0])
    theta = rng.uniform(-0.5, 0.5, n)
    out = []
    warm = np.zeros(n)
    for k in range(steps):
        jac = j0 + 0.3 * np.sin(theta)[None, :] * j1
        t = k * dt
        want = 1.5 * np.array([np.cos(0.5 * t), np.sin(0.7 * t), 0.3, np.sin(0.3 * t), 0.2,
                               np.cos(0.4 * t)])
        p = jac.T @ w @ jac
        p += 1e-3 * np.trace(p) / n * np.eye(n) + np.diag(1e-2 * (1e-3 + theta**8))
        q = -jac.T @ w @ want + 1e-2 * theta
        lb = np.maximum(-1.0, (-1.0 - theta) / dt)
        ub = np.minimum(1.0, (1.0 - theta) / dt)
        out.append((p, q, lb, ub))
        warm, _, _ = solve_box_qp(p, q, lb, ub, warm, 0)
        theta = theta + warm * dt
    return out


def test_warm_start_on_a_drifting_sequence_takes_few_iterations() -> None:
    warm_counts, cold_counts, constrained = [], [], 0
    for seed in range(3):
        sequence = drifting_sequence(seed)
        n = len(sequence[0][1])
        warm = np.zeros(n)
        for p, q, lb, ub in sequence:
            x, status, iterations = solve_box_qp(p, q, lb, ub, warm, 0)
            cold, cold_status, cold_iterations = solve_box_qp(p, q, lb, ub, np.zeros(n), 0)
            assert status == SOLVED and cold_status == SOLVED
            assert kkt_residual(p, q, lb, ub, x) <= KKT_TOL
            assert np.allclose(x, cold, rtol=1e-12, atol=1e-12)
            unconstrained = np.linalg.solve(p, -q)
            constrained += bool(np.any((unconstrained < lb) | (unconstrained > ub)))
            warm_counts.append(iterations)
            cold_counts.append(cold_iterations)
            warm = x
    # the sequence has bounds to find: half the steps or more are constrained
    assert constrained >= len(warm_counts) // 2
    # measured: 1.01-1.03 warm against 1.3-1.7 cold
    assert np.mean(warm_counts) <= 1.2
    assert np.mean(warm_counts) < np.mean(cold_counts)


def test_warm_start_may_be_anything() -> None:
    rng = np.random.default_rng(17)
    p, q, lb, ub, x_star = known_problem(rng, 7, 1e3, "some")
    starts = [np.zeros(7), 1e6 * rng.normal(size=7), np.full(7, np.nan),
              np.array([np.inf, -np.inf, np.nan, 0.0, 1.0, -1.0, 0.5]), x_star, np.zeros(3)]
    for x0 in starts:
        before = x0.copy()
        x, status, _ = solve_box_qp(p, q, lb, ub, x0, 0)
        assert status == SOLVED and np.allclose(x, x_star, rtol=1e-10, atol=1e-10)
        assert np.array_equal(before, x0, equal_nan=True)  # not modified
        assert x is not x0
    _, _, iterations = solve_box_qp(p, q, lb, ub, x_star, 0)
    assert iterations == 1  # the optimum itself: one solve confirms it


def test_iteration_cap_returns_the_best_feasible_point() -> None:
    rng = np.random.default_rng(19)
    p = spd(rng, 12, 1e3)
    q = rng.normal(size=12) * 30.0
    lb, ub = -np.ones(12), np.ones(12)
    x_full, status, needed = solve_box_qp(p, q, lb, ub, np.zeros(12), 0)
    assert status == SOLVED and needed >= 3
    start = objective(p, q, np.zeros(12))
    previous = start
    for cap in range(1, needed):
        x, status, iterations = solve_box_qp(p, q, lb, ub, np.zeros(12), cap)
        assert status == ITERATION_CAP and iterations == cap
        assert within_box(x, lb, ub)
        value = objective(p, q, x)
        assert value <= previous + 1e-12  # the objective never rises
        previous = value
    assert objective(p, q, x_full) <= previous
    x, status, iterations = solve_box_qp(p, q, lb, ub, np.zeros(12), needed)
    assert status == SOLVED and np.array_equal(x, x_full)


def invalid_cases() -> list[tuple[str, Problem]]:
    n = 4
    p = spd(np.random.default_rng(23), n, 10.0)
    q = np.ones(n)
    lb, ub = np.array([-1.0, 0.5, -2.0, -1.0]), np.array([1.0, 2.0, -0.5, 1.0])
    cases = []
    for where in ("p", "q", "lb", "ub"):
        for bad in (np.nan, np.inf, -np.inf):
            data = {"p": p.copy(), "q": q.copy(), "lb": lb.copy(), "ub": ub.copy()}
            if where == "p":
                data["p"][1, 2] = data["p"][2, 1] = bad
            else:
                data[where][1] = bad
            cases.append((f"{where} {bad}", (data["p"], data["q"], data["lb"], data["ub"], lb)))
    crossed = ub.copy()
    crossed[3] = -2.0  # lb > ub
    cases.append(("lb > ub", (p, q, lb, crossed, lb)))
    indefinite = p.copy()
    indefinite[0, 0] = -1.0
    cases.append(("indefinite", (indefinite, q, lb, ub, lb)))
    a = np.random.default_rng(29).normal(size=(n, 2))
    cases.append(("singular", (a @ a.T, q, lb, ub, lb)))
    cases.append(("zero", (np.zeros((n, n)), q, lb, ub, lb)))
    cases.append(("shape", (p[:3, :3].copy(), q, lb, ub, lb)))
    return cases


@pytest.mark.parametrize(("name", "case"), invalid_cases(), ids=[c[0] for c in invalid_cases()])
def test_invalid_data_is_reported(name: str, case: Problem) -> None:
    p, q, lb, ub, _ = case
    x, status, iterations = solve_box_qp(p, q, lb, ub, np.ones(len(q)), 0)
    assert status == INVALID and iterations == 0
    assert x.shape == q.shape and np.all(np.isfinite(x))
    valid_box = np.all(np.isfinite(lb) & np.isfinite(ub) & (lb <= ub))
    if valid_box:  # zeros clipped into the box
        assert np.array_equal(x, np.clip(np.zeros(len(q)), lb, ub))


def test_empty_problem() -> None:
    x, status, _ = solve_box_qp(np.zeros((0, 0)), np.zeros(0), np.zeros(0), np.zeros(0),
                                np.zeros(0), 0)
    assert status == SOLVED and x.shape == (0,)


@njit(cache=True)
def _solve_inside_numba(p: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray
                        ) -> tuple[np.ndarray, int, int]:
    return solve_box_qp(p, q, lb, ub, np.zeros(q.shape[0]), 10 * q.shape[0] + 20)


def test_callable_from_compiled_code() -> None:
    p, q, lb, ub, x_star = known_problem(np.random.default_rng(31), 7, 1e3, "some")
    x, status, _ = _solve_inside_numba(p, q, lb, ub)
    assert status == SOLVED and np.allclose(x, x_star, rtol=1e-10, atol=1e-10)
