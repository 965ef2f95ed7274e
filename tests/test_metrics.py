"""Metrics (dsmp.metrics) against hand-computed values and properties of DTW."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dsmp.metrics import (
    convergence,
    direction_error,
    dtw_distance,
    dtw_pairs,
    imitation_distance,
    swept_area,
    velocity_rmse,
)


def naive_dtw(a: np.ndarray, b: np.ndarray, band: int | None = None) -> float:
    """The textbook double loop, with the band rule documented in dtw_distance."""
    a = np.asarray(a, float).reshape(len(a), -1)
    b = np.asarray(b, float).reshape(len(b), -1)
    if len(a) > len(b):
        a, b = b, a
    n, m = len(a), len(b)
    slope = (m - 1) / (n - 1) if n > 1 else math.inf
    width = math.inf if band is None or n == 1 else max(band, slope / 2) + 1e-9
    d = np.full((n, m), math.inf)
    for i in range(n):
        for j in range(m):
            if abs(j - i * slope if n > 1 else 0.0) > width:
                continue
            cost = float(np.linalg.norm(a[i] - b[j]))
            if i == 0 and j == 0:
                d[i, j] = cost
                continue
            best = min(
                d[i - 1, j - 1] if i and j else math.inf,
                d[i - 1, j] if i else math.inf,
                d[i, j - 1] if j else math.inf,
            )
            d[i, j] = cost + best
    return float(d[-1, -1])


# ---- DTW, by hand -------------------------------------------------------------------------

def test_dtw_repeated_sample_is_free() -> None:
    # b repeats a's first sample: path (0,0) (0,1) (1,2) (2,3), every cost 0
    assert dtw_distance([0, 1, 2], [0, 0, 1, 2]) == 0.0


def test_dtw_nonzero_by_hand() -> None:
    # a = [0, 1, 2], b = [0, 2]; costs |a_i - b_j|: rows [0, 2], [1, 1], [2, 0]
    # D: row 0 [0, 2]; row 1 [1, 1 + min(0, 2, 1) = 1]; row 2 [3, 0 + min(1, 1, 3) = 1]
    assert dtw_distance([0, 1, 2], [0, 2]) == pytest.approx(1.0)
    assert dtw_distance([0, 2], [0, 1, 2]) == pytest.approx(1.0)
    # a = [0, 3], b = [1, 2]: costs [[1, 2], [2, 1]]; D11 = 1 + min(1, 3, 3) = 2
    assert dtw_distance([0, 3], [1, 2]) == pytest.approx(2.0)


def test_dtw_planar_euclidean_cost() -> None:
    # two parallel unit segments one apart: costs [[1, sqrt 2], [sqrt 2, 1]] -> 1 + 1
    a = [(0, 0), (1, 0)]
    b = [(0, 1), (1, 1)]
    assert dtw_distance(a, b) == pytest.approx(2.0)
    # a 3-4-5 offset: |(3, 4)| = 5 per matched pair, single-sample b: 5 + 5
    assert dtw_distance([(0, 0), (0, 0)], [(3, 4)]) == pytest.approx(10.0)


def test_dtw_band_forces_a_worse_path() -> None:
    # a = [0,0,0,1,2], b = [0,1,2,2,2]; unbanded: a0..a2 -> b0, a3 -> b1, a4 -> b2..b4, cost 0
    a = [0, 0, 0, 1, 2]
    b = [0, 1, 2, 2, 2]
    assert dtw_distance(a, b) == 0.0
    # band 0: only the diagonal, 0 + 1 + 2 + 1 + 0 = 4
    assert dtw_distance(a, b, band=0) == pytest.approx(4.0)
    # band 1 (|i - j| <= 1), row by row (cells outside the band are infinite):
    #   row 0: D00 = 0, D01 = 1
    #   row 1: D10 = 0, D11 = 1 + min(0, 1, 0) = 1, D12 = 2 + min(1, 1) = 3
    #   row 2: D21 = 1 + min(0, 1) = 1, D22 = 2 + min(1, 3, 1) = 3, D23 = 2 + 3 = 5
    #   row 3: D32 = 1 + min(1, 3) = 2, D33 = 1 + min(3, 5, 2) = 3, D34 = 1 + min(5, 3) = 4
    #   row 4: D43 = 0 + min(2, 3) = 2, D44 = 0 + min(3, 4, 2) = 2
    assert dtw_distance(a, b, band=1) == pytest.approx(2.0)
    assert dtw_distance(a, b, band=2) == pytest.approx(naive_dtw(np.array(a), np.array(b), 2))


def test_dtw_band_is_widened_for_unequal_lengths() -> None:
    # N = 3, M = 4: slope 3/2, band 0 widened to 3/4 around j = 1.5 i:
    #   i = 0 -> j = 0; i = 1 -> j in {1, 2}; i = 2 -> j = 3
    # path (0,0) (1,1) (1,2) (2,3): |0-0| + |1-0| + |1-1| + |2-2| = 1 (unbanded: 0)
    assert dtw_distance([0, 1, 2], [0, 0, 1, 2], band=0) == pytest.approx(1.0)
    assert dtw_distance([0, 0, 1, 2], [0, 1, 2], band=0) == pytest.approx(1.0)
    # very different lengths still have a path
    assert math.isfinite(dtw_distance(np.arange(3.0), np.linspace(0, 2, 50), band=0))


def test_dtw_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        dtw_distance(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError):
        dtw_distance(np.zeros((0, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError):
        dtw_distance([0, 1], [0, 1], band=-1)


# ---- DTW, properties ----------------------------------------------------------------------

finite = st.floats(-100, 100, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def trajectory_pairs(draw: st.DrawFn, same_length: bool = False) -> tuple[np.ndarray, ...]:
    d = draw(st.integers(1, 3))
    n = draw(st.integers(1, 12))
    m = n if same_length else draw(st.integers(1, 12))
    a = draw(arrays(np.float64, (n, d), elements=finite))
    b = draw(arrays(np.float64, (m, d), elements=finite))
    return a, b


@settings(max_examples=60, deadline=None)
@given(trajectory_pairs())
def test_dtw_of_a_trajectory_with_itself_is_zero(pair: tuple[np.ndarray, ...]) -> None:
    a, _ = pair
    assert dtw_distance(a, a) == 0.0
    assert dtw_distance(a, a, band=0) == 0.0


@settings(max_examples=60, deadline=None)
@given(trajectory_pairs())
def test_dtw_is_symmetric(pair: tuple[np.ndarray, ...]) -> None:
    a, b = pair
    assert dtw_distance(a, b) == dtw_distance(b, a)
    assert dtw_distance(a, b, band=1) == dtw_distance(b, a, band=1)


@settings(max_examples=60, deadline=None)
@given(trajectory_pairs(same_length=True), st.integers(0, 4))
def test_dtw_at_most_pointwise_sum(pair: tuple[np.ndarray, ...], band: int) -> None:
    a, b = pair
    pointwise = float(np.linalg.norm(a - b, axis=1).sum())
    tol = 1e-9 * (1.0 + pointwise)
    assert dtw_distance(a, b) <= pointwise + tol
    assert dtw_distance(a, b, band=band) <= pointwise + tol
    assert dtw_distance(a, b, band=0) == pytest.approx(pointwise, rel=1e-12, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(trajectory_pairs(), st.one_of(st.none(), st.integers(0, 4)))
def test_dtw_matches_the_double_loop(pair: tuple[np.ndarray, ...], band: int | None) -> None:
    a, b = pair
    expected = naive_dtw(a, b, band)
    assert dtw_distance(a, b, band) == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # a band never helps
    assert dtw_distance(a, b, band) >= dtw_distance(a, b) - 1e-9 * (1.0 + expected)


# ---- velocity RMSE and e_dot --------------------------------------------------------------

def test_velocity_rmse_by_hand() -> None:
    # point 0: sqrt((1^2 + 0^2)/2) = sqrt(1/2); point 1: sqrt((0^2 + 2^2)/2) = sqrt(2)
    predicted = [[1.0, 0.0], [0.0, 0.0]]
    reference = [[0.0, 0.0], [0.0, 2.0]]
    expected = (math.sqrt(0.5) + math.sqrt(2.0)) / 2  # = 3 / (2 sqrt 2)
    assert velocity_rmse(predicted, reference) == pytest.approx(expected)
    assert velocity_rmse(reference, reference) == 0.0
    with pytest.raises(ValueError):
        velocity_rmse(np.zeros((2, 2)), np.zeros((3, 2)))


def test_direction_error_by_hand() -> None:
    r = [[1.0, 0.0]]
    assert direction_error([[5.0, 0.0]], r) == pytest.approx(0.0)  # same direction
    assert direction_error([[0.0, 3.0]], r) == pytest.approx(1.0)  # orthogonal
    assert direction_error([[-2.0, 0.0]], r) == pytest.approx(2.0)  # opposite
    # mean over points: (0 + 2) / 2
    assert direction_error([[1.0, 1.0], [-1.0, 0.0]], [[2.0, 2.0], [4.0, 0.0]]) == (
        pytest.approx(1.0)
    )
    # 45 degrees: 1 - cos(pi/4)
    assert direction_error([[1.0, 1.0]], r) == pytest.approx(1 - math.sqrt(0.5))


def test_direction_error_zero_vectors() -> None:
    # a zero prediction where the reference moves: cos taken as 0, error 1
    assert direction_error([[0.0, 0.0]], [[1.0, 0.0]]) == 1.0
    # a zero reference has no direction: the point is left out
    assert direction_error([[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 0.0]]) == 0.0
    # nothing to compare: 0, never NaN
    assert direction_error([[1.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]) == 0.0
    values = direction_error(np.zeros((4, 3)), np.zeros((4, 3)))
    assert values == 0.0 and not math.isnan(values)


# ---- swept area ---------------------------------------------------------------------------

def test_swept_area_unit_square() -> None:
    a = [(0.0, 0.0), (1.0, 0.0)]
    b = [(0.0, 1.0), (1.0, 1.0)]
    assert swept_area(a, b) == pytest.approx(1.0)
    assert swept_area(b, a) == pytest.approx(1.0)  # orientation does not matter
    assert swept_area(a, a) == 0.0


def test_swept_area_resamples_to_the_same_number_of_points() -> None:
    # a is resampled to (0,0) (0.5,0) (1,0): two half squares
    a = [(0.0, 0.0), (1.0, 0.0)]
    b = [(0.0, 1.0), (0.5, 1.0), (1.0, 1.0)]
    assert swept_area(a, b) == pytest.approx(1.0)
    # a 2 x 3 rectangle cut into three strips
    a3 = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    b3 = [(0.0, 2.0), (3.0, 2.0)]
    assert swept_area(a3, b3) == pytest.approx(6.0)


def test_swept_area_of_crossing_curves_counts_both_lobes() -> None:
    # the curves cross at (0.5, 0.5): triangles (0,0) (0.5,0.5) (0,1) and
    # (0.5,0.5) (1,1) (1,0), 1/4 each (the plain shoelace formula would give 0)
    a = [(0.0, 0.0), (1.0, 1.0)]
    b = [(0.0, 1.0), (1.0, 0.0)]
    assert swept_area(a, b) == pytest.approx(0.5)
    # the rungs cross instead (time misalignment): a = (0,0)->(1,0), b = (1,1)->(0,1);
    # quadrilateral (0,0) (1,0) (0,1) (1,1), rungs meet at (0.5, 0.5): two triangles of 1/4
    assert swept_area([(0.0, 0.0), (1.0, 0.0)], [(1.0, 1.0), (0.0, 1.0)]) == pytest.approx(0.5)


def test_swept_area_needs_planar_curves() -> None:
    with pytest.raises(ValueError):
        swept_area(np.zeros((3, 3)), np.zeros((3, 3)))


# ---- convergence --------------------------------------------------------------------------

def test_convergence_fraction() -> None:
    finals = [[0.0, 0.0], [0.5, 0.0], [2.0, 0.0], [np.nan, np.nan]]
    assert convergence(finals, [0.0, 0.0], tol=1.0) == 0.5
    assert convergence([[1.0, 0.0]], [0.0, 0.0], tol=1.0) == 1.0  # on the boundary
    assert convergence([3.0, 4.0], [3.0, 4.0], tol=0.0) == 1.0  # a single point
    assert convergence([[np.inf, 0.0]], [0.0, 0.0], tol=1e9) == 0.0
    with pytest.raises(ValueError):
        convergence(np.zeros((2, 3)), np.zeros(2), tol=1.0)


# ---- the imitation measure: mean distance between DTW-paired points -----------------------

def independent_imitation(t_a: np.ndarray, p_a: np.ndarray, t_b: np.ndarray,
                          p_b: np.ndarray, samples: int) -> float:
    """The definition written again: scipy's interpolation, a DTW with back-pointers."""
    from scipy.interpolate import interp1d

    h = max(t_a[-1] - t_a[0], t_b[-1] - t_b[0]) / (samples - 1)

    def grid(t: np.ndarray) -> np.ndarray:
        g = list(np.arange(t[0], t[-1], h))
        if t[-1] - g[-1] > 1e-9 * h:
            g.append(t[-1])
        return np.array(g)

    a = interp1d(t_a, p_a, axis=0)(grid(t_a))
    b = interp1d(t_b, p_b, axis=0)(grid(t_b))
    n, m = len(a), len(b)
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    acc = np.full((n, m), math.inf)
    back = {}
    for i in range(n):
        for j in range(m):
            if i == 0 and j == 0:
                acc[0, 0] = cost[0, 0]
                continue
            options = [(acc[i - 1, j - 1], (i - 1, j - 1)) if i and j else (math.inf, None),
                       (acc[i - 1, j], (i - 1, j)) if i else (math.inf, None),
                       (acc[i, j - 1], (i, j - 1)) if j else (math.inf, None)]
            best = min(options, key=lambda o: o[0])  # first on ties: the diagonal
            acc[i, j] = cost[i, j] + best[0]
            back[i, j] = best[1]
    pairs, cell = [], (n - 1, m - 1)
    while cell is not None:
        pairs.append(cell)
        cell = back.get(cell)
    return float(np.mean([cost[c] for c in pairs]))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.5, 2.0), st.integers(8, 60))
def test_imitation_distance_matches_an_independent_computation(seed: int, speed: float,
                                                                samples: int) -> None:
    rng = np.random.default_rng(seed)
    t_a = np.sort(np.r_[0.0, rng.uniform(0, 1.0, 30), 1.0])
    t_b = np.linspace(0.0, speed, 45)
    p_a = np.cumsum(rng.normal(size=(len(t_a), 3)), axis=0) * 0.01
    p_b = np.cumsum(rng.normal(size=(len(t_b), 3)), axis=0) * 0.01
    got = imitation_distance(t_a, p_a, t_b, p_b, samples=samples)
    assert got.path_distance == pytest.approx(
        independent_imitation(t_a, p_a, t_b, p_b, samples), rel=1e-9, abs=1e-12)


def test_dtw_pairs_sum_to_the_dtw_distance_and_run_corner_to_corner() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(40, 2)), rng.normal(size=(25, 2))
    pairs = dtw_pairs(a, b)
    assert tuple(pairs[0]) == (0, 0) and tuple(pairs[-1]) == (39, 24)
    steps = np.diff(pairs, axis=0)
    assert ((steps >= 0) & (steps <= 1)).all() and (steps.sum(axis=1) >= 1).all()
    total = np.linalg.norm(a[pairs[:, 0]] - b[pairs[:, 1]], axis=1).sum()
    assert total == pytest.approx(dtw_distance(a, b), rel=1e-12)
    with pytest.raises(ValueError, match="non-finite"):
        dtw_pairs([[0.0], [np.nan]], [[0.0]])


def test_imitation_distance_reads_in_the_positions_unit() -> None:
    t = np.linspace(0.0, 2.0, 201)
    line = np.column_stack([0.25 * t, np.zeros_like(t), np.zeros_like(t)])
    beside = line + np.array([0.0, 0.003, 0.004])  # 5 mm to the side all along
    assert imitation_distance(t, beside, t, line).path_distance == pytest.approx(0.005)
    # the same path at another pace: DTW pairs it up, the distance stays small
    slow_t = np.linspace(0.0, 5.0, 501)
    s = slow_t / 5.0
    slow = np.column_stack([0.5 * (3 * s**2 - 2 * s**3), 0 * s, 0 * s])
    assert imitation_distance(slow_t, slow, t, line).path_distance < 0.5e-3
    # the orientation: a constant 10 degree turn about z, paired in time
    half = math.radians(10.0) / 2
    q_a = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    q_b = np.tile([math.cos(half), 0.0, 0.0, math.sin(half)], (len(t), 1))
    q_b[::2] *= -1.0  # the sign of a quaternion is not the rotation
    got = imitation_distance(t, line, t, line, q_a, q_b)
    assert math.degrees(got.orientation_distance) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="samples"):
        imitation_distance(t, line, t, line, samples=1)
