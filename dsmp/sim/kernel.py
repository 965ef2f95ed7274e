"""The control loop's hot path, compiled with numba: one call per step from the measured pose
to the QP's data.

The same math as the NumPy reference implementation, which stays the definition (and the path
of the baselines and of the ideal end effector): :meth:`dsmp.policy.DynamicalSystem.
velocity_and_covariance` (GMR of Eq. 7 with its stability repair), the frame changes and twist
conversion of :func:`dsmp.sim.loop.run` (the QP's data: :mod:`dsmp.control.qp_kernel`).
``tests/test_kernel.py`` checks they agree to 1e-9.

A DS is handed to the kernel as one float array and one int array (:func:`pack_ds`), so a
step is a single call with a handful of arguments: numba's dispatch cost grows with their
number.  Compiled functions are cached on disk (``cache=True``): the first process compiles
(a few seconds), later ones load.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsmp.control.qp_kernel import _dot, _mm, _mtv, _mv
from dsmp.learn.coupling import OrientationCoupling, ProgressCoupling, quadratic_metric
from dsmp.learn.diffeo import diffeo_map, diffeo_velocity
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.stability import StableField
from dsmp.policy import PLANAR_RATE, DynamicalSystem
from dsmp.rotations import Array

# int layout of a packed DS
_K, _D, _E, _LOCAL, _LYAP, _L, _AXIS_ANGLE, _DIFFEO, _M = range(9)
_HEAD = 9
_N_INTS = _HEAD + 22  # then the 22 offsets of the 21 float blocks
_NO_DS = (np.zeros(1), np.zeros(_N_INTS, dtype=np.int64))


def pack_ds(ds: DynamicalSystem | None) -> tuple[Array, Array]:
    """``(floats, ints)`` of a DS: the GMR's whitening, gains, offsets, conditional
    covariances; the local fix; the Lyapunov function and the decay margin parameters."""
    if ds is None:
        return _NO_DS
    assert ds.field is not None
    return _pack(ds.gmr, ds.field, ds.representation == "axis-angle")


def pack_coupling(c: OrientationCoupling | ProgressCoupling | None
                  ) -> tuple[Array, Array, Array]:
    """``(floats, ints, params)`` of an orientation coupling: its GMR ``E[r | x]`` packed as
    a DS without repairs, and ``[offset (3), gain, max_angle, step, max_rate]``; a progress
    coupling's (:func:`progress_rate`) go on with ``[V_0, s_max, w_f, P (9), x* (3), beta,
    d_tol]``, the
    quadratic phase of a position field without a Lyapunov function or diffeomorphism (its
    other certificates are read from the packed position DS)."""
    if c is None:
        return (*_NO_DS, np.zeros(7))
    floats, ints = _pack(c.gmr, StableField(c.gmr), False)
    params = np.concatenate([c.offset, [c.gain, c.max_angle, c.step, c.max_rate]])
    if isinstance(c, ProgressCoupling):
        p, centre = quadratic_metric(c.field, 3)
        params = np.concatenate([params, [c.scale, c.top, c.floor], p.ravel(), centre,
                                 [c.pace, c.tolerance]])
    return floats, ints, params


def _pack(g: GaussianMixtureRegression, field: StableField,
          axis_angle: bool) -> tuple[Array, Array]:
    k, d, e = g.n_components, g.in_dim, g.out_dim
    parts: list[Array] = [g._whiten.ravel(), g._whiten_offset, g._log_norm, g._gain.ravel(),
                          g._offset, g._cond_flat.ravel()]
    local = field.local
    if local is not None:
        parts += [local.attractor, local.offset, local.shift.ravel(), local.radius]
    else:
        parts += [np.zeros(d), np.zeros(e), np.zeros(e * d), np.ones(d)]
    lyap = field.lyapunov
    n_terms = 0
    if lyap is not None:
        top0, top = lyap._top_eigenvalues()
        n_terms = len(lyap.p)
        parts += [lyap.p0.ravel(), lyap.p.ravel(), lyap.mu.ravel(), lyap.centre,
                  np.array([lyap.scale, top0, field.decay_rate, field.v_near,
                            field.step_margin, field.far_rate, math.sqrt(field.v_far)]),
                  np.asarray(top, float)]
    else:
        parts += [np.zeros(d * d), np.zeros(0), np.zeros(0), np.zeros(d),
                  np.array([1.0, 0.0, 0.0, np.inf, 0.0, 0.0, np.inf]), np.zeros(0)]
    diffeo = field.diffeo
    if diffeo is not None:
        parts += [diffeo.centres.ravel(), diffeo.shifts.ravel(), diffeo.rhos,
                  np.concatenate([diffeo.origin, [field.decay_rate, math.sqrt(field.v_near),
                                                  diffeo.speed_step, diffeo.speed_cap,
                                                  field.far_rate, math.sqrt(field.v_far),
                                                  diffeo.gmr_weight, diffeo.gmr_radius,
                                                  diffeo.gmr_rate, diffeo.gmr_near]]),
                  diffeo.speeds]
    else:
        parts += [np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(d + 10), np.zeros(0)]
    offsets = np.cumsum([0] + [len(p) for p in parts])
    ints = np.zeros(_N_INTS, dtype=np.int64)
    ints[:_HEAD] = (k, d, e, local is not None, lyap is not None, n_terms, axis_angle,
                    diffeo is not None, 0 if diffeo is None else diffeo.n_kernels)
    ints[_HEAD:_HEAD + len(offsets)] = offsets
    floats = np.concatenate(parts).astype(float)
    return floats, ints


@njit(cache=True)
def _weights(z: Array, log_norm: Array, k: int, d: int) -> Array:
    """GMR activations ``h_k`` from the whitened offsets ``z`` (log-sum-exp, sum to one)."""
    logw = np.empty(k)
    for i in range(k):
        s = 0.0
        for j in range(d):
            s += z[i * d + j] * z[i * d + j]
        logw[i] = log_norm[i] - 0.5 * s
    h = np.exp(logw - logw.max())
    h /= h.sum()
    return h


@njit(cache=True)
def _moments(h: Array, y: Array, cond: Array, k: int, e: int) -> tuple[Array, Array]:
    """Mean ``sum h_k y_k`` and exact mixture covariance
    ``sum h_k (C_k + y_k y_k^T) - f f^T`` (symmetrised) of the GMR's components."""
    mean = np.zeros(e)
    cov = np.zeros((e, e))
    for i in range(k):
        for a in range(e):
            ya = y[i * e + a]
            mean[a] += h[i] * ya
            for b in range(e):
                cov[a, b] += h[i] * (cond[i, a * e + b] + ya * y[i * e + b])
    for a in range(e):
        for b in range(e):
            cov[a, b] -= mean[a] * mean[b]
    return mean, 0.5 * (cov + cov.T)


@njit(cache=True)
def _ds_query(x: Array, fl: Array, it: Array) -> tuple[Array, Array]:
    """``f(x)`` (GMR, local fix, global repair) and ``Cov[y | x]`` of a packed DS."""
    k, d, e = it[_K], it[_D], it[_E]
    o = it[_HEAD:]
    whiten = fl[o[0]:o[1]].reshape(k * d, d)
    whiten_offset = fl[o[1]:o[2]]
    log_norm = fl[o[2]:o[3]]
    gain = fl[o[3]:o[4]].reshape(k * e, d)
    offset = fl[o[4]:o[5]]
    cond = fl[o[5]:o[6]].reshape(k, e * e)
    # --- GMR (Eq. 7): weights by log-sum-exp, mean, exact mixture covariance
    z = _mv(whiten, x) - whiten_offset
    h = _weights(z, log_norm, k, d)
    y = _mv(gain, x) + offset
    mean, cov = _moments(h, y, cond, k, e)
    f = mean.copy()
    # --- diffeo: the pulled-back straight approach replaces the GMR's mean (no repairs)
    if it[_DIFFEO]:
        m = it[_M]
        params = fl[o[19]:o[20]]
        f = diffeo_velocity(x, fl[o[16]:o[17]].reshape(m, d), fl[o[17]:o[18]].reshape(m, d),
                            fl[o[18]:o[19]], params[:d], params[d], params[d + 1],
                            fl[o[20]:o[21]], params[d + 2], params[d + 3], params[d + 4],
                            params[d + 5], mean, params[d + 6], params[d + 7],
                            params[d + 8], params[d + 9])
        return f, cov
    # --- local fix: f -= w(x) (f(x*) + D (x - x*))
    if it[_LOCAL]:
        att = fl[o[6]:o[7]]
        off = fl[o[7]:o[8]]
        shift = fl[o[8]:o[9]].reshape(e, d)
        radius = fl[o[9]:o[10]]
        dx = x - att
        zz = 0.0
        for j in range(d):
            zz += (dx[j] / radius[j]) ** 2
        f -= math.exp(-0.5 * zz) * (off + _mv(shift, dx))
    # --- global: the smallest change of f descending V at least at rho(V) (+ Euler margin)
    if it[_LYAP]:
        n_terms = it[_L]
        p0 = fl[o[10]:o[11]].reshape(d, d)
        pl = fl[o[11]:o[12]].reshape(n_terms, d, d)
        mu = fl[o[12]:o[13]].reshape(n_terms, d)
        centre = fl[o[13]:o[14]]
        params = fl[o[14]:o[15]]
        scale, top0, decay, v_near, tau = params[0], params[1], params[2], params[3], params[4]
        far_rate, w_far = params[5], params[6]
        top = fl[o[15]:o[16]]
        u = (x - centre) / scale
        pu = _mv(p0, u)
        value = _dot(u, pu)
        grad = 2.0 * pu
        bound = 2.0 * top0
        for t in range(n_terms):
            s = _dot(u, _mv(pl[t], u - mu[t]))
            if s > 0.0:
                gs = _mv(pl[t], 2.0 * u - mu[t])
                value += s * s
                grad += 2.0 * s * gs
                bound += 2.0 * _dot(gs, gs) + 4.0 * s * top[t]
        grad /= scale
        bound /= scale * scale
        norm2 = _dot(grad, grad)
        slope = _dot(grad, f)
        root = math.sqrt(value)
        need = slope + 2.0 * decay * value / (1.0 + math.sqrt(value / v_near))
        if root > w_far:
            need += 2.0 * root * far_rate * (root - w_far)
        if tau > 0.0 and norm2 > 0.0:
            tangential = f - (slope / norm2) * grad
            need += tau * bound * _dot(tangential, tangential)
        if need > 0.0:
            f -= (need / norm2) * grad
    return f, cov


@njit(cache=True)
def _gmr_all(x: Array, fl: Array, it: Array) -> tuple[Array, Array, Array]:
    """``E[y | x]``, ``Cov[y | x]`` and ``d E[y | x] / dx`` of a packed GMR (no repairs), in
    one pass: ``J = sum_k h_k A_k + sum_k h_k y_k (g_k - sum_j h_j g_j)^T``,
    ``g_k = -W_k^T z_k``."""
    k, d, e = it[_K], it[_D], it[_E]
    o = it[_HEAD:]
    whiten = fl[o[0]:o[1]].reshape(k * d, d)
    gain = fl[o[3]:o[4]].reshape(k * e, d)
    cond = fl[o[5]:o[6]].reshape(k, e * e)
    z = _mv(whiten, x) - fl[o[1]:o[2]]
    h = _weights(z, fl[o[2]:o[3]], k, d)
    y = _mv(gain, x) + fl[o[4]:o[5]]
    mean, cov = _moments(h, y, cond, k, e)
    g = np.zeros((k, d))
    g_mean = np.zeros(d)
    for i in range(k):
        for b in range(d):
            acc = 0.0
            for a in range(d):
                acc -= whiten[i * d + a, b] * z[i * d + a]
            g[i, b] = acc
            g_mean[b] += h[i] * acc
    jac = np.zeros((e, d))
    for i in range(k):
        for a in range(e):
            for b in range(d):
                jac[a, b] += h[i] * (gain[i * e + a, b] + y[i * e + a] * (g[i, b] - g_mean[b]))
    return mean, cov, jac


@njit(cache=True, inline="always")
def _desired(x: Array, fl: Array, it: Array, params: Array) -> Array:
    r, _ = _ds_query(x, fl, it)
    return _capped_offset(r, params)


@njit(cache=True)
def _capped_offset(r: Array, params: Array) -> Array:
    """``r_d = E[r | .] - offset``, scaled down to the largest demonstrated angle."""
    r = r - params[:3]
    angle = math.sqrt(_dot(r, r))
    if angle > params[4]:
        r = r * (params[4] / angle)
    return r


@njit(cache=True)
def coupled_rate(x: Array, x_dot: Array, r: Array, cov_x: Array, fl: Array, it: Array,
                 params: Array) -> tuple[Array, Array]:
    """:meth:`dsmp.learn.coupling.OrientationCoupling.rate` of a packed coupling."""
    gain, step = params[3], params[5]
    mean, cond, jac = _gmr_all(x, fl, it)
    r_d = mean - params[:3]
    angle = math.sqrt(_dot(r_d, r_d))
    if angle > params[4]:  # capped: the rate of the capped r_d, by a central difference
        r_d = r_d * (params[4] / angle)
        speed = math.sqrt(_dot(x_dot, x_dot))
        feed = np.zeros(3)
        if speed > 0.0:
            u = (step / speed) * x_dot
            feed = (_desired(x + u, fl, it, params) - _desired(x - u, fl, it, params)) * (
                speed / (2.0 * step))
    else:
        feed = _mv(jac, x_dot)
    cov = _mm(_mm(jac, cov_x), jac.T) + gain * gain * cond
    r_dot = feed - gain * (r - r_d)
    rate = math.sqrt(_dot(r_dot, r_dot))
    if rate > params[6]:
        r_dot = r_dot * (params[6] / rate)
    return r_dot, 0.5 * (cov + cov.T)


@njit(cache=True)
def _certificate(x: Array, fl: Array, it: Array, params: Array) -> tuple[float, Array]:
    """:func:`dsmp.learn.coupling.certificate` of the packed position DS: ``V`` and
    ``grad V`` of its diffeomorphism, its Lyapunov function, or the quadratic of ``params``
    (``P`` at ``params[10:19]``, ``x*`` at ``params[19:22]``)."""
    d = it[_D]
    o = it[_HEAD:]
    if it[_DIFFEO]:
        m = it[_M]
        centres = fl[o[16]:o[17]].reshape(m, d)
        shifts = fl[o[17]:o[18]].reshape(m, d)
        rhos = fl[o[18]:o[19]]
        origin = fl[o[19]:o[20]][:d]
        y, jac = diffeo_map(x, centres, shifts, rhos)
        y = y - origin
        return _dot(y, y), 2.0 * _mtv(jac, y)
    if it[_LYAP]:
        n_terms = it[_L]
        p0 = fl[o[10]:o[11]].reshape(d, d)
        pl = fl[o[11]:o[12]].reshape(n_terms, d, d)
        mu = fl[o[12]:o[13]].reshape(n_terms, d)
        scale = fl[o[14]:o[15]][0]
        u = (x - fl[o[13]:o[14]]) / scale
        pu = _mv(p0, u)
        value = _dot(u, pu)
        grad = 2.0 * pu
        for t in range(n_terms):
            s = _dot(u, _mv(pl[t], u - mu[t]))
            if s > 0.0:
                value += s * s
                grad += 2.0 * s * _mv(pl[t], 2.0 * u - mu[t])
        return value, grad / scale
    p = params[10:19].reshape(3, 3)
    dx = x - params[19:22]
    return _dot(dx, _mv(p, dx)), _mv(p + p.T, dx)


@njit(cache=True)
def _progress_inputs(x: Array, s: float, in_dim: int) -> Array:
    u = np.empty(in_dim)
    if in_dim == 4:
        u[:3] = x
    u[in_dim - 1] = s
    return u


@njit(cache=True)
def _progress_phase(x: Array, pos_f: Array, pos_i: Array,
                    params: Array) -> tuple[float, Array, Array]:
    """:meth:`dsmp.learn.coupling.ProgressCoupling._phase`: ``s``, ``grad s`` and
    ``grad V / (2 V)``."""
    v, grad = _certificate(x, pos_f, pos_i, params)
    rel = grad / (2.0 * v) if v > 0.0 else np.zeros(3)
    scale, top, floor = params[7], params[8], params[9]
    w = math.sqrt(max(v, 0.0) / scale)
    if not (v > 0.0 and w > floor):
        return 0.0, np.zeros(3), rel
    if floor > 0.0:
        s = math.log(w / floor)
        grad = rel
    else:
        s = w
        grad = grad / (2.0 * math.sqrt(v * scale))
    if s >= top:
        s = top
        grad = np.zeros(3)
    d = math.sqrt(_dot(x, x))
    if not d > 0.0:
        return 0.0, np.zeros(3), rel
    tol = params[23]
    if d < tol:  # s |x| / d_tol
        grad = (d / tol) * grad + (s / tol) * (x / d)
        s *= d / tol
    return s, grad, rel


@njit(cache=True, inline="always")
def _progress_desired(x: Array, fl: Array, it: Array, params: Array, pos_f: Array,
                      pos_i: Array) -> Array:
    s, _, _ = _progress_phase(x, pos_f, pos_i, params)
    r, _ = _ds_query(_progress_inputs(x, s, it[_D]), fl, it)
    return _capped_offset(r, params)


@njit(cache=True)
def progress_rate(x: Array, x_dot: Array, r: Array, cov_x: Array, fl: Array, it: Array,
                  params: Array, pos_f: Array, pos_i: Array) -> tuple[Array, Array]:
    """:meth:`dsmp.learn.coupling.ProgressCoupling.rate` of a packed coupling, its phase the
    certificate of the packed position DS ``pos_f, pos_i``."""
    gain, step = params[3], params[5]
    n = it[_D]
    s, grad_s, rel = _progress_phase(x, pos_f, pos_i, params)
    mean, cond, jac_u = _gmr_all(_progress_inputs(x, s, n), fl, it)
    jac = np.zeros((3, 3))
    for a in range(3):
        for b in range(3):
            jac[a, b] = jac_u[a, n - 1] * grad_s[b]
            if n == 4:
                jac[a, b] += jac_u[a, b]
    r_d = mean - params[:3]
    angle = math.sqrt(_dot(r_d, r_d))
    if angle > params[4]:
        r_d = r_d * (params[4] / angle)
        speed = math.sqrt(_dot(x_dot, x_dot))
        feed = np.zeros(3)
        if speed > 0.0:
            h = (step / speed) * x_dot
            feed = (_progress_desired(x + h, fl, it, params, pos_f, pos_i)
                    - _progress_desired(x - h, fl, it, params, pos_f, pos_i)) * (
                speed / (2.0 * step))
    else:
        feed = _mv(jac, x_dot)
    gain = gain + params[22] * max(0.0, -_dot(rel, x_dot))
    cov = _mm(_mm(jac, cov_x), jac.T) + gain * gain * cond
    r_dot = feed - gain * (r - r_d)
    rate = math.sqrt(_dot(r_dot, r_dot))
    if rate > params[6]:
        r_dot = r_dot * (params[6] / rate)
    return r_dot, 0.5 * (cov + cov.T)


@njit(cache=True)
def heun_rollout(x0: Array, attractor: Array, dt: float, steps: int, reach: float,
                 fl: Array, it: Array) -> tuple[Array, int, bool]:
    """Rollout of a packed DS from ``x0`` by Heun's method (explicit trapezoidal, second
    order): ``(states, n, finite)``, stopped once within ``reach`` of the attractor
    (``states[:n]`` are the visited states)."""
    out = np.empty((steps + 1, x0.shape[0]))
    x = x0.copy()
    out[0] = x
    for i in range(steps):
        f, _ = _ds_query(x, fl, it)
        g, _ = _ds_query(x + dt * f, fl, it)
        x = x + 0.5 * dt * (f + g)
        for j in range(x.shape[0]):
            if not math.isfinite(x[j]):
                return out, i + 1, False
        out[i + 1] = x
        d = x - attractor
        if math.sqrt(_dot(d, d)) <= reach:
            return out, i + 2, True
    return out, steps + 1, True


@njit(cache=True)
def _qmul(a: Array, b: Array) -> Array:
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit(cache=True)
def _qmatrix(q: Array) -> Array:
    n = math.sqrt(_dot(q, q))
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def _rotvec(q: Array) -> Array:
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-8:
        return q[1:] * (2.0 / q[0])
    return q[1:] * (2.0 * math.atan2(n, q[0]) / n)


@njit(cache=True)
def _skew(r: Array) -> Array:
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2] = -r[2], r[1]
    k[1, 0], k[1, 2] = r[2], -r[0]
    k[2, 0], k[2, 1] = -r[1], r[0]
    return k


@njit(cache=True)
def _left_jacobian(r: Array) -> Array:
    t = math.sqrt(_dot(r, r))
    k = _skew(r)
    if t < 1e-6:
        return np.eye(3) + 0.5 * k + (1.0 / 6.0) * _mm(k, k)
    return np.eye(3) + (1 - math.cos(t)) / t**2 * k + (t - math.sin(t)) / t**3 * _mm(k, k)


# Each task's covariance gets RELATIVE_FLOOR x its trace added before inversion, so a weight's
# condition number stays below (1 + RELATIVE_FLOOR) / RELATIVE_FLOOR: demonstrations that never
# vary in some direction (straight lines, a fixed rotation axis) give near-zero variances there,
# whose huge precisions would otherwise swamp the motion itself (through the IK's damping).
RELATIVE_FLOOR = 1e-2


@njit(cache=True)
def _weight(cov: Array, floor: float) -> Array:
    """``(sym(cov) + (floor + RELATIVE_FLOOR tr cov) I)^-1`` of a 3 x 3 covariance, by
    cofactors."""
    c = 0.5 * (cov + cov.T) + (floor + RELATIVE_FLOOR * np.trace(cov)) * np.eye(3)
    inv = np.empty((3, 3))
    inv[0, 0] = c[1, 1] * c[2, 2] - c[1, 2] * c[2, 1]
    inv[0, 1] = c[0, 2] * c[2, 1] - c[0, 1] * c[2, 2]
    inv[0, 2] = c[0, 1] * c[1, 2] - c[0, 2] * c[1, 1]
    inv[1, 0] = c[1, 2] * c[2, 0] - c[1, 0] * c[2, 2]
    inv[1, 1] = c[0, 0] * c[2, 2] - c[0, 2] * c[2, 0]
    inv[1, 2] = c[0, 2] * c[1, 0] - c[0, 0] * c[1, 2]
    inv[2, 0] = c[1, 0] * c[2, 1] - c[1, 1] * c[2, 0]
    inv[2, 1] = c[0, 1] * c[2, 0] - c[0, 0] * c[2, 1]
    inv[2, 2] = c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0]
    det = c[0, 0] * inv[0, 0] + c[0, 1] * inv[1, 0] + c[0, 2] * inv[2, 0]
    return inv / det


@njit(cache=True)
def _cross(a: Array, b: Array) -> Array:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@njit(cache=True, inline="always")
def _position_query(x: Array, fl: Array, it: Array) -> tuple[Array, Array]:
    """:func:`_ds_query` at the 3-D position ``x``; a planar DS lifted as
    :meth:`dsmp.policy.DynamicalSystem.task_velocity_and_covariance`."""
    if it[_D] != 2:
        return _ds_query(x, fl, it)
    f2, c2 = _ds_query(x[:2].copy(), fl, it)
    f = np.array([f2[0], f2[1], -PLANAR_RATE * x[2]])
    cov = np.zeros((3, 3))
    cov[:2, :2] = c2
    cov[2, 2] = 0.5 * (c2[0, 0] + c2[1, 1])
    return f, cov


@njit(cache=True)
def task(p: Array, meas_p: Array, meas_q: Array, tp: Array, tq: Array, target_v: Array,
         target_w: Array,
         prev_rel_q: Array, pos_f: Array, pos_i: Array, ori_f: Array, ori_i: Array,
         use_orientation: bool, orientation_on: bool, sequential: bool, switch: float,
         hysteresis: float, floor: float, attractor_axis: Array, coup_f: Array,
         coup_i: Array, coup_params: Array, coupled: bool) -> tuple:
    """Steps 2-4 of Table I from the measured pose (``p`` the true position, for the target's
    own motion): the pose in the target frame, both DS, the world-frame twist and the weights
    of Eq. 9.  Returns ``(p_dot, omega, W_x, W_w, rel_q, orientation_on)``."""
    rot_t = _qmatrix(tq)
    x = _mtv(rot_t, meas_p - tp)
    tq_inv = np.array([tq[0], -tq[1], -tq[2], -tq[3]])
    rel_q = _qmul(tq_inv, meas_q)
    if _dot(rel_q, prev_rel_q) < 0.0:
        rel_q = -rel_q
    if rel_q[0] < -hysteresis:
        rel_q = -rel_q
    x_dot, cov_x = _position_query(x, pos_f, pos_i)
    p_dot = target_v + _cross(target_w, p - tp) + _mv(rot_t, x_dot)
    w_x = _weight(_mm(_mm(rot_t, cov_x), rot_t.T), floor)
    omega = np.zeros(3)
    w_w = np.zeros((3, 3))
    if coupled:  # the orientation in step with the position (dsmp.learn.coupling)
        r = _rotvec(rel_q)
        if coup_params.shape[0] > 7:  # ... with its progress
            r_dot, cov_r = progress_rate(x, x_dot, r, cov_x, coup_f, coup_i, coup_params,
                                         pos_f, pos_i)
        else:
            r_dot, cov_r = coupled_rate(x, x_dot, r, cov_x, coup_f, coup_i, coup_params)
        jl = _mm(rot_t, _left_jacobian(r))
        omega = target_w + _mv(jl, r_dot)
        w_w = _weight(_mm(_mm(jl, cov_r), jl.T), floor)
    elif use_orientation:
        r = _rotvec(rel_q)
        if ori_i[_AXIS_ANGLE]:
            phi = math.sqrt(_dot(r, r))
            axis = r / phi if phi > 1e-9 else attractor_axis
            state = np.empty(4)
            state[:3] = axis
            state[3] = phi
            rate, cov = _ds_query(state, ori_f, ori_i)
            m = np.zeros((3, 4))
            for a in range(3):
                m[a, a] = phi
                m[a, 3] = axis[a]
            r_dot = _mv(m, rate)
            cov_r = _mm(_mm(m, cov), m.T)
        else:
            r_dot, cov_r = _ds_query(r, ori_f, ori_i)
        jl = _mm(rot_t, _left_jacobian(r))
        if sequential and not orientation_on:
            orientation_on = math.sqrt(_dot(x, x)) < switch
        omega = target_w + _mv(jl, r_dot) if orientation_on else target_w.copy()
        w_w = _weight(_mm(_mm(jl, cov_r), jl.T), floor)
    return p_dot, omega, w_x, w_w, rel_q, orientation_on


@njit(cache=True)
def relative_pose(p: Array, quat: Array, tp: Array, tq: Array) -> tuple[Array, Array]:
    """The end effector in the target's frame: position and rotation vector (angle <= pi)."""
    rel_q = _qmul(np.array([tq[0], -tq[1], -tq[2], -tq[3]]), quat)
    if rel_q[0] < 0.0:
        rel_q = -rel_q
    return _mtv(_qmatrix(tq), p - tp), _rotvec(rel_q)
