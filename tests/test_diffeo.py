"""The straightening diffeomorphism (``--stability diffeo``): the map, its certificate, the
compiled field, the model file, and that it keeps a demonstrated detour."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from dsmp.demonstrations import Demonstration
from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.formats.hdf5 import describe
from dsmp.formats.model import read_model, write_model
from dsmp.learn.diffeo import (
    CONDITION,
    INVERTIBLE,
    SPEED_NODES,
    Diffeomorphism,
    diffeo_velocity,
    fit_diffeomorphism,
    mean_path,
    straight_line,
)
from dsmp.learn.fit import FitOptions, fit_policy
from dsmp.learn.stability import StableField, check_field
from dsmp.metrics import resample
from dsmp.sim.kernel import _ds_query, heun_rollout, pack_ds
from dsmp.validate import check


def detour_dataset(demos: int = 4, dim: int = 3, seed: int = 0) -> Dataset:
    """Demonstrations that first move *away* from the target, round a bend, then come in:
    a path no quadratic Lyapunov function descends."""
    rng = np.random.default_rng(seed)
    items = []
    for i in range(demos):
        t = np.linspace(0.0, 4.0, 400)
        s = t / t[-1]
        ease = 10 * s**3 - 15 * s**4 + 6 * s**5
        start = np.zeros(dim)
        start[0] = 0.3 + 0.02 * rng.normal()
        start[1] = 0.02 * rng.normal()
        bend = np.zeros(dim)
        bend[0] = 0.25
        bend[1] = 0.3
        pos = (1 - ease)[:, None] * start + (np.sin(np.pi * ease) ** 2)[:, None] * bend
        vel = np.gradient(pos, t, axis=0)
        items.append(Demonstration(name=f"d{i}", source="detour", source_demo_id=str(i), t=t,
                                   position=pos, velocity=vel))
    return Dataset(demos=items, position_dim=dim, has_orientation=False, provenance={},
                   path="detour")


@pytest.fixture(scope="module")
def policy():
    return fit_policy(detour_dataset(), FitOptions(components=4, stability="diffeo", seed=0))


def test_the_map_straightens_the_mean_path_and_every_kernel_is_invertible() -> None:
    data = detour_dataset()
    states = [d.position for d in data.demos]
    phases = [d.t / d.t[-1] for d in data.demos]
    path = mean_path(states, phases)
    phi = fit_diffeomorphism(path, np.zeros(3))
    assert phi.check() is None
    assert np.all(phi.rhos * np.linalg.norm(phi.shifts, axis=1) < 0.51 * INVERTIBLE)
    line = straight_line(path, np.zeros(3))
    before = np.abs(path - line).max()
    after = np.abs(phi.forward_batch(path) + phi.origin - line).max()
    assert after < 0.05 * before
    assert np.allclose(phi.forward_batch(np.zeros((1, 3))), 0.0, atol=1e-15)
    # a diffeomorphism: the Jacobian's determinant is positive everywhere sampled
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (2000, 3))
    _, jac = phi.forward_and_jacobian_batch(x)
    assert np.all(np.linalg.det(jac) > 0)


def test_the_map_keeps_its_stretch_bounded_on_a_winding_path() -> None:
    """A path winding twice round the target cannot be straightened by bounded kernels
    without compounding compression: the fit stops short of it instead, every singular value
    of ``J_phi`` at the path within [1 / CONDITION, CONDITION]; unguarded (an infinite bound)
    the same greedy fit compresses space there far beyond it."""
    s = np.linspace(0.0, 1.0, 100)
    angle = 4.0 * np.pi * s
    radius = 0.3 * (1.0 - s)
    path = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    guarded = fit_diffeomorphism(path, np.zeros(2))
    sv = np.linalg.svd(guarded.forward_and_jacobian_batch(path)[1], compute_uv=False)
    assert sv.min() >= 1.0 / CONDITION * (1 - 1e-9) and sv.max() <= CONDITION * (1 + 1e-9)
    assert guarded.check() is None and guarded.n_kernels > 0
    free = fit_diffeomorphism(path, np.zeros(2), condition=math.inf)
    sv_free = np.linalg.svd(free.forward_and_jacobian_batch(path)[1], compute_uv=False)
    assert sv_free.min() < 1.0 / CONDITION or sv_free.max() > CONDITION


def brute_force_guard_fit(path: np.ndarray, attractor: np.ndarray) -> tuple[np.ndarray, ...]:
    """The greedy fit with the stretch bound checked by decomposing every point's Jacobian
    for every candidate width (no Weyl bound): the kernels' centres, shifts and widths."""
    from dsmp.learn.diffeo import SAFETY, WIDTHS

    points = np.array(path, float)
    target = straight_line(points, attractor)
    extent = float(np.max(np.linalg.norm(points - attractor, axis=1)))
    watched, jac = points.copy(), np.broadcast_to(np.eye(points.shape[1]),
                                                  (len(points),) + (points.shape[1],) * 2).copy()
    out: list[tuple[np.ndarray, np.ndarray, float]] = []
    for _ in range(150):
        error = target - points
        sq = np.einsum("ni,ni->n", error, error)
        i = int(np.argmax(sq))
        if sq[i] <= (1e-3 * extent) ** 2:
            break
        c, v = points[i].copy(), error[i].copy()
        rho = SAFETY * INVERTIBLE / math.sqrt(float(sq[i])) * np.logspace(-2.0, 0.0, WIDTHS)
        k = np.exp(-np.outer(rho * rho, np.einsum("ni,ni->n", points - c, points - c)))
        cost = -2.0 * k @ (error @ v) + float(v @ v) * np.einsum("wn,wn->w", k, k)
        offset = watched - c
        g = np.einsum("na,nab->nb", offset, jac)
        for best in np.argsort(cost, kind="stable"):
            r2 = float(rho[best]) ** 2
            kw = np.exp(-r2 * np.einsum("ni,ni->n", offset, offset))
            new = jac - (2.0 * r2 * kw)[:, None, None] * v[None, :, None] * g[:, None, :]
            sv = np.linalg.svd(new, compute_uv=False)
            if sv.min() >= 1.0 / CONDITION and sv.max() <= CONDITION:
                break
        else:
            break
        points, watched, jac = points + k[best][:, None] * v, watched + kw[:, None] * v, new
        out.append((c, v, float(rho[best])))
    return tuple(np.array([o[j] for o in out]) for j in range(3))


def test_the_stretch_guard_skips_only_what_it_may() -> None:
    """The guard decomposes only the Jacobians whose Weyl bounds leave the range: the same
    kernels as decomposing every point for every candidate, on a path the guard stops and
    on one it does not."""
    s = np.linspace(0.0, 1.0, 100)
    winding = np.stack([0.3 * (1 - s) * np.cos(4 * np.pi * s),
                        0.3 * (1 - s) * np.sin(4 * np.pi * s)], axis=1)
    data = detour_dataset()
    detour = mean_path([d.position for d in data.demos], [d.t / d.t[-1] for d in data.demos])
    for path in (winding, detour):
        attractor = np.zeros(path.shape[1])
        phi = fit_diffeomorphism(path, attractor)
        centres, shifts, rhos = brute_force_guard_fit(path, attractor)
        assert phi.n_kernels == len(rhos) > 0
        np.testing.assert_array_equal(phi.centres, centres)
        np.testing.assert_array_equal(phi.shifts, shifts)
        np.testing.assert_array_equal(phi.rhos, rhos)


def random_states(seed: int) -> np.ndarray:
    """Near, inside and far from the detour's data."""
    rng = np.random.default_rng(seed)
    return np.vstack([rng.uniform(-1, 1, (2000, 3)), 1e-5 * rng.normal(size=(200, 3)),
                      50 * rng.normal(size=(200, 3))])


def test_the_certificate_holds_everywhere(policy) -> None:
    """dV/dt = -2 |y| sigma <= -rho(V) with V = |phi(x) - phi(x*)|^2, near, inside and far
    from the data; and dV/dt is exactly -2 |y| sigma: the y-speed sigma computed apart."""
    field = policy.position.field
    phi = field.diffeo
    assert len(phi.speeds) == SPEED_NODES  # the demonstrated speed is on
    states = random_states(2)
    rate, required = field.lyapunov_rates(states)
    assert np.all(required < 0)
    assert np.all(rate <= required * (1 - 1e-9))
    y, jac = phi.forward_and_jacobian_batch(states)
    w = np.linalg.norm(y, axis=1)
    q = np.linalg.solve(jac, (y / w[:, None])[..., None])[..., 0]
    sigma = np.clip(phi.speed(w) / np.linalg.norm(q, axis=1), None, phi.speed_cap * w)
    # the floor: the near law, and beyond the farthest demonstrated progress the far law
    floor = field.decay_rate * w / (1 + w / math.sqrt(field.v_near))
    beyond = field.far_rate * np.maximum(w - math.sqrt(field.v_far), 0.0)
    sigma = np.maximum(sigma, floor + beyond)
    assert np.allclose(rate, -2.0 * w * sigma, rtol=1e-7, atol=1e-300)
    # the floor (far out: with the far law) and the cap are both active somewhere: the test
    # exercises every branch
    assert field.far_rate > 0 and np.any(np.isclose(sigma, floor + beyond) & (beyond > 0))
    assert np.any(np.isclose(sigma, phi.speed_cap * w))
    assert check_field(field, policy.position.bounding_box) is None
    assert np.allclose(field.velocity(np.zeros(3)), 0.0)


def test_without_a_speed_table_the_certificate_is_exact(policy) -> None:
    """The fixed-profile approach (models written before the speed table): dV/dt = -rho(V)."""
    field = policy.position.field
    phi = field.diffeo
    fixed = StableField(field.gmr, decay_rate=field.decay_rate, v_near=field.v_near,
                        diffeo=Diffeomorphism(phi.centres, phi.shifts, phi.rhos, phi.origin))
    rate, required = fixed.lyapunov_rates(random_states(5))
    assert np.allclose(rate, required, rtol=1e-7, atol=1e-300)
    assert check_field(fixed, policy.position.bounding_box) is None


def test_the_speed_follows_the_demonstration() -> None:
    """Straight demonstrations that accelerate and brake (a bell-shaped speed): on the
    demonstrated path the field's speed is the demonstrated speed at that progress, within
    10 % of the peak, and the rollout from the start takes the demonstrated time within 15 %;
    the fixed-profile approach is much further from both."""
    t = np.linspace(0.0, 3.0, 300)
    s = t / t[-1]
    ease = 10 * s**3 - 15 * s**4 + 6 * s**5
    items = []
    for i in range(3):
        start = np.array([0.4 + 0.01 * i, 0.1, -0.05 * i])
        pos = (1 - ease)[:, None] * start
        items.append(Demonstration(name=f"d{i}", source="bell", source_demo_id=str(i), t=t,
                                   position=pos, velocity=np.gradient(pos, t, axis=0)))
    data = Dataset(demos=items, position_dim=3, has_orientation=False, provenance={},
                   path="bell")
    ds = fit_policy(data, FitOptions(components=3, stability="diffeo")).position
    demo = items[1]
    inner = slice(90, 240)  # not the start (three starts share one table) nor the braking
    speed = np.linalg.norm(ds.velocity_batch(demo.position[inner]), axis=1)
    shown = np.linalg.norm(demo.velocity[inner], axis=1)
    peak = shown.max()
    assert np.abs(speed - shown).max() < 0.1 * peak
    field = ds.field
    phi = field.diffeo
    fixed = StableField(field.gmr, decay_rate=phi.speed_cap, v_near=field.v_near,
                        diffeo=Diffeomorphism(phi.centres, phi.shifts, phi.rhos, phi.origin))
    old = np.linalg.norm(fixed.velocity_batch(demo.position[inner]), axis=1)
    assert np.abs(old - shown).max() > 2 * np.abs(speed - shown).max()

    def arrival(f: StableField) -> float:
        x, dt = demo.position[0].copy(), 1e-3
        for i in range(20000):
            if np.linalg.norm(x) < 0.02 * np.linalg.norm(demo.position[0]):
                return i * dt
            x = x + dt * f.velocity(x)
        return math.inf
    shown_time = float(t[np.argmax(np.linalg.norm(demo.position, axis=1)
                                   < 0.02 * np.linalg.norm(demo.position[0]))])
    assert abs(arrival(field) - shown_time) < 0.15 * shown_time


def test_the_compiled_field_equals_the_numpy_definition(policy) -> None:
    ds = policy.position
    phi = ds.field.diffeo
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.5, 0.5, (50, 3))
    x = np.vstack([x, 20 * x, 1e-4 * x])  # inside, beyond the table (far law), close in (cap)
    ref = phi.velocity_batch(x, ds.field.decay_rate, math.sqrt(ds.field.v_near),
                             ds.field.far_rate, math.sqrt(ds.field.v_far))
    assert len(phi.speeds) and np.all(np.isfinite(ref))
    assert np.allclose(ds.velocity_batch(x), ref, rtol=1e-10, atol=1e-13)
    floats, ints = pack_ds(ds)
    for xi, fi in zip(x, ref, strict=True):
        direct = diffeo_velocity(xi, phi.centres, phi.shifts, phi.rhos, phi.origin,
                                 ds.field.decay_rate, math.sqrt(ds.field.v_near), phi.speeds,
                                 phi.speed_step, phi.speed_cap, ds.field.far_rate,
                                 math.sqrt(ds.field.v_far), ds.gmr.predict(xi),
                                 phi.gmr_weight, phi.gmr_radius, phi.gmr_rate, phi.gmr_near)
        packed, cov = _ds_query(xi, floats, ints)
        assert np.allclose(direct, fi, rtol=1e-10, atol=1e-13)
        assert np.allclose(packed, fi, rtol=1e-10, atol=1e-13)
        assert np.allclose(cov, ds.velocity_and_covariance(xi)[1], rtol=1e-9, atol=1e-15)


def test_it_keeps_the_demonstrated_detour(policy) -> None:
    """From the demonstrations' start the DS moves away from the target round the bend, as
    shown, and arrives, at less than half the certified quadratic-V repair's distance (here
    1.5 mm against 3.7 mm)."""
    data = detour_dataset()
    demo = data.demos[0].position
    other = fit_policy(data, FitOptions(components=4, stability="global", lyapunov="quadratic",
                                        seed=0))

    def mean_gap(ds) -> tuple[float, bool]:
        floats, ints = pack_ds(ds)
        out, n, finite = heun_rollout(demo[0].copy(), np.zeros(3), 0.01, 3000, 1e-3, floats,
                                      ints)
        path = out[:n]
        near = np.linalg.norm(path[-1]) < 2e-3
        a, b = resample(path, 200), resample(demo, 200)
        gap = np.linalg.norm(a[:, None] - b[None], axis=2).min(axis=1).mean()
        return float(gap), bool(finite and near)

    gap, arrived = mean_gap(policy.position)
    assert arrived
    assert gap < 0.01  # within 1 cm of the demonstration all along (the bend is 30 cm out)
    gap_global, _ = mean_gap(other.position)
    assert gap < 0.5 * gap_global


def test_model_file_round_trip_and_tampering(policy, tmp_path: Path) -> None:
    path = tmp_path / "model.h5"
    write_model(path, policy)
    back = read_model(path)
    assert back.position.stability == "diffeo"
    x = np.random.default_rng(4).uniform(-0.4, 0.4, (20, 3))
    assert np.array_equal(back.position.velocity_batch(x), policy.position.velocity_batch(x))
    assert np.array_equal(back.position.field.diffeo.speeds, policy.position.field.diffeo.speeds)
    check(describe(path), "model.schema.json", path)
    with h5py.File(path, "r+") as f:  # a negative speed
        speeds = f["position/stability/diffeo_speeds"][...]
        speeds[3] = -1.0
        f["position/stability/diffeo_speeds"][...] = speeds
    with pytest.raises(DsmpError, match="speed table"):
        read_model(path)
    with h5py.File(path, "r+") as f:  # restored, then one kernel made non-invertible
        f["position/stability/diffeo_speeds"][3] = policy.position.field.diffeo.speeds[3]
        shifts = f["position/stability/diffeo_shifts"][...]
        rhos = f["position/stability/diffeo_rhos"][...]
        shifts[0] *= 1.1 * INVERTIBLE / (rhos[0] * np.linalg.norm(shifts[0]))
        f["position/stability/diffeo_shifts"][...] = shifts
    with pytest.raises(DsmpError, match="not invertible"):
        read_model(path)


def test_axis_angle_is_refused(sample_files) -> None:
    from dsmp.formats.dataset import read_dataset

    dataset = read_dataset(sample_files["katana_brick"]["dataset"])
    with pytest.raises(DsmpError, match="rotvec"):
        fit_policy(dataset, FitOptions(components=2, stability="diffeo",
                                       orientation="axis-angle", which="orientation"))


def test_the_cli_refuses_axis_angle_in_one_line_and_writes_nothing(sample_files, tmp_path,
                                                                   capsys) -> None:
    from tests.conftest import run_captured

    out = tmp_path / "model.h5"
    code, _, stderr = run_captured(
        ["fit", sample_files["katana_brick"]["dataset"], "--stability", "diffeo",
         "--orientation", "axis-angle", "-o", out], capsys)
    assert code != 0
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "rotvec" in lines[0]
    assert "Traceback" not in stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_demonstrations_that_never_move_fit_and_load(tmp_path: Path) -> None:
    """A held orientation (or position): no kernels, an exponential approach, a model that
    loads (its V_near the global repair's 'still' value, not infinity)."""
    t = np.linspace(0.0, 2.0, 100)
    items = [Demonstration(name=f"d{i}", source="still", source_demo_id=str(i), t=t,
                           position=np.zeros((100, 3)), velocity=np.zeros((100, 3)))
             for i in range(3)]
    data = Dataset(demos=items, position_dim=3, has_orientation=False, provenance={},
                   path="still")
    held = fit_policy(data, FitOptions(components=2, stability="diffeo"))
    assert held.position.field.diffeo.n_kernels == 0
    write_model(tmp_path / "m.h5", held)
    back = read_model(tmp_path / "m.h5")
    x = np.array([0.1, -0.2, 0.05])
    assert np.allclose(back.position.velocity(x), -back.position.field.decay_rate * x)


def test_a_model_with_misshapen_kernels_is_refused_in_one_line(policy, tmp_path: Path) -> None:
    path = tmp_path / "model.h5"
    write_model(path, policy)
    with h5py.File(path, "r+") as f:
        shifts = f["position/stability/diffeo_shifts"][...]
        del f["position/stability/diffeo_shifts"]
        f["position/stability/diffeo_shifts"] = shifts.ravel()[:-1]
    with pytest.raises(DsmpError, match=r"\(M, 3\)"):
        read_model(path)


def spiral_dataset(demos: int = 4, seed: int = 0) -> Dataset:
    """Planar demonstrations winding three quarters of a turn into the target (a curved
    handwriting-like shape): the bounded map cannot straighten their mean path."""
    rng = np.random.default_rng(seed)
    items = []
    for i in range(demos):
        t = np.linspace(0.0, 3.0, 300)
        s = t / t[-1]
        ease = 10 * s**3 - 15 * s**4 + 6 * s**5
        radius = (0.3 + 0.01 * rng.normal()) * (1 - ease)
        angle = -0.5 * np.pi + 0.05 * rng.normal() + 1.5 * np.pi * ease
        pos = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        items.append(Demonstration(name=f"d{i}", source="spiral", source_demo_id=str(i), t=t,
                                   position=pos, velocity=np.gradient(pos, t, axis=0)))
    return Dataset(demos=items, position_dim=2, has_orientation=False, provenance={},
                   path="spiral")


@pytest.fixture(scope="module")
def spiral():
    data = spiral_dataset()
    return data, fit_policy(data, FitOptions(components=6, stability="diffeo", seed=0))


def test_where_the_map_cannot_straighten_the_path_the_field_follows_the_gmr(spiral) -> None:
    """On the spiral the pulled-back approach runs across the demonstrations (its direction
    is exact only where the map straightens the mean path); the fit then gives the GMR the
    whole share: at the demonstrated states the field's direction error is below 0.1 (mean
    |1 - cos|) and under a third of the pulled-back approach's, its velocity RMSE under half
    of it (measured 0.04 against 0.21, 0.08 against 0.32 m/s)."""
    data, policy = spiral
    field = policy.position.field
    phi = field.diffeo
    assert phi.gmr_weight == 1.0 and phi.gmr_radius > 0 and phi.gmr_rate > 1
    pulled = StableField(field.gmr, decay_rate=field.decay_rate, v_near=field.v_near,
                         far_rate=field.far_rate, v_far=field.v_far,
                         diffeo=phi.with_gmr(0.0, 0.0))
    x = np.vstack([d.position for d in data.demos])
    v = np.vstack([d.velocity for d in data.demos])

    def errors(f: np.ndarray) -> tuple[float, float]:
        cos = np.einsum("ni,ni->n", f, v) / np.maximum(
            np.linalg.norm(f, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
        return float(np.mean(np.abs(1 - cos))), float(np.sqrt(np.mean(np.sum((f - v) ** 2,
                                                                              axis=1))))
    e_blend, rmse_blend = errors(field.velocity_batch(x))
    e_pull, rmse_pull = errors(pulled.velocity_batch(x))
    assert e_blend < 0.1 and e_blend < e_pull / 3
    assert rmse_blend < 0.5 * rmse_pull


def test_the_detour_keeps_the_pulled_back_approach(policy) -> None:
    """Where the map straightens the demonstrations (the detour) the GMR gets no share."""
    assert policy.position.field.diffeo.gmr_weight == 0.0


def test_with_the_gmr_share_the_certificate_and_compiled_field_hold(spiral) -> None:
    """dV/dt <= -rho(V) near, inside and far from the data with the GMR's share (each part
    descends V at least at the floor); the field is zero at the target; the compiled field and
    the packed one equal the NumPy definition."""
    _, policy = spiral
    ds = policy.position
    field = ds.field
    rng = np.random.default_rng(6)
    states = np.vstack([rng.uniform(-0.5, 0.5, (2000, 2)), 1e-5 * rng.normal(size=(200, 2)),
                        50 * rng.normal(size=(200, 2))])
    rate, required = field.lyapunov_rates(states)
    assert np.all(required < 0) and np.all(rate <= required * (1 - 1e-9))
    assert check_field(field, ds.bounding_box) is None
    assert np.allclose(field.velocity(np.zeros(2)), 0.0)
    x = states[::20]
    ref = field.diffeo.velocity_batch(x, field.decay_rate, math.sqrt(field.v_near),
                                      field.far_rate, math.sqrt(field.v_far),
                                      ds.gmr.predict_batch(x))
    assert np.allclose(ds.velocity_batch(x), ref, rtol=1e-10, atol=1e-13)
    floats, ints = pack_ds(ds)
    for xi, fi in zip(x, ref, strict=True):
        assert np.allclose(_ds_query(xi, floats, ints)[0], fi, rtol=1e-10, atol=1e-13)


def test_the_gmr_share_round_trips_and_a_bad_one_is_refused(spiral, tmp_path: Path) -> None:
    _, policy = spiral
    path = tmp_path / "model.h5"
    write_model(path, policy)
    back = read_model(path)
    x = np.random.default_rng(7).uniform(-0.3, 0.3, (20, 2))
    assert np.array_equal(back.position.velocity_batch(x), policy.position.velocity_batch(x))
    assert back.position.field.diffeo.gmr_weight == 1.0
    check(describe(path), "model.schema.json", path)
    with h5py.File(path, "r+") as f:
        f["position/stability"].attrs["diffeo_gmr_weight"] = 1.5
    with pytest.raises(DsmpError, match="GMR's share"):
        read_model(path)
