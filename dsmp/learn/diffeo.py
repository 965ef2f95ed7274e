r"""A learned diffeomorphism that straightens the demonstrations (``dsmp fit --stability
diffeo``), after fast diffeomorphic matching (Perrin & Schlehuber-Caissier 2016) and the
pull-back of a simple stable DS through it (Euclideanizing Flows, Rana et al. 2020).

``phi`` is a composition of ``M`` Gaussian-kernel translations::

    psi_j(x) = x + exp(-rho_j^2 |x - c_j|^2) v_j,     phi = psi_M o ... o psi_1

Each ``psi_j`` is a diffeomorphism of R^d when ``rho_j |v_j| < sqrt(e / 2)``: its Jacobian
``I - 2 rho_j^2 k_j(x) v_j (x - c_j)^T`` has determinant ``1 - 2 rho_j^2 k_j v_j . (x - c_j)
>= 1 - rho_j |v_j| sqrt(2 / e) > 0``, and ``psi_j - id`` is bounded.  Kernels are added
greedily (:func:`fit_diffeomorphism`): each moves the worst-matched point of the demonstrations'
mean path toward its place on the straight line from the path's start to the attractor, with
the width that lowers the mismatch most, ``rho_j |v_j| <= safety sqrt(e / 2)`` (``safety`` 0.5:
each kernel stretches space at most 1.5x, so the map stays well conditioned).

In ``y = phi(x) - phi(x*)`` the DS is a straight approach at a speed that falls to zero
exponentially at the target, and the field is pulled back::

    y_dot = -alpha y / (1 + |y| / r_near),       f(x) = J_phi(x)^{-1} y_dot

so with ``V(x) = |phi(x) - phi(x*)|^2`` (radially unbounded, zero only at ``x*``)::

    dV/dt = 2 y . y_dot = -2 alpha V / (1 + sqrt(V) / r_near)

exactly, everywhere: the global repair's rate ``rho(V)`` with ``V_near = r_near^2``, the same
arrival-time bound, and no on-line repair at all.  The certificate does not constrain the
path's shape (the map may bend it as the demonstrations bend), only the speed along it.

The demonstrated speed (:func:`speed_profile`): a table ``s(w)`` of the demonstrations'
speed ``|x_dot|`` against their progress ``w = |y|``; the direction stays the straight
approach's, ``q = J_phi^{-1} y / |y|`` (so ``J_phi q = y / |y|``), and its rate in ``y`` is::

    sigma(x) = max(min(s(|y|) / |q|, kappa |y|), alpha |y| / (1 + |y| / r_near)),
    f(x) = -sigma q,      y_dot = -sigma y / |y|,      dV/dt = -2 |y| sigma <= -rho(V)

``|f| = s(|y|)`` wherever neither clamp is active: the demonstrated speed at that progress;
``kappa`` (the exponential approach's rate) bounds it close in, the old law (with a smaller
``alpha``) is its floor away from the target, so the decrease ``rho(V)`` and its arrival-time
bound stay certified.  Without a table (``speeds`` empty) ``sigma`` is the floor alone: the
fixed-profile approach above.

Beyond ``w_far`` (a margin past the demonstrations' farthest progress) the floor also gains
``beta (|y| - w_far)`` (the global repair's far law, :mod:`dsmp.learn.stability`): there the
table holds
the demonstrations' start speed, often near rest, and the floor alone is slow.  The
arrival-time bound needs ``|y|`` over the region: ``phi = id + sum_j k_j v_j`` with kernels
``0 <= k_j <= 1`` gives ``|y(x)| <= |x - x*| + sum_j |v_j| max(k_j(x*), 1 - k_j(x*))`` for
every state, loose (the kernels' shifts partly cancel) but entering the bound only through a
logarithm beyond ``w_far``.

The GMR's share (``gmr_weight`` ``lambda_0 > 0``): the pulled-back direction is exact only
where the map straightens the demonstrations, and on strongly curved paths the stretch guard
stops it short (its field then runs across them).  There the field blends in the GMR's
``f_g(x)``, repaired as the global repair does but against this ``V``::

    f_r = f_g - max(0, grad V . f_g + rho_g(V)) / |grad V|^2 grad V,   grad V = 2 J_phi^T y
    rho_g = 2 |y|^2 max(r(|y|), m alpha / (1 + |y| / r_g)),
    lambda = lambda_0 |y|^2 / (|y|^2 + w_b^2),   f = (1 - lambda) f_d + lambda f_r

(``f_d`` the pulled-back field above, ``r(|y|)`` its floor's rate in ``|y|``, so
``rho_g >= rho``; within ``r_g`` the GMR part approaches at the fixed profile's rate ``m
alpha``, so it does not crawl at the floor where the GMR slows short of the target).  Both
parts descend ``V`` at least at ``rho(V)`` and ``dV/dt`` is linear in ``f``, so ``dV/dt <=
-rho(V)`` still holds everywhere, with the same arrival-time bound; ``lambda -> 0`` at the
target keeps ``f`` continuous with ``f(x*) = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from dsmp.rotations import Array

# rho |v| below this keeps a kernel translation invertible: max_r r exp(-r^2) = 1/sqrt(2e)
INVERTIBLE = math.sqrt(math.e / 2.0)
SAFETY = 0.5  # of INVERTIBLE: each kernel's Jacobian has singular values within [0.5, 1.5]
MAX_KERNELS = 150
PATH_POINTS = 100  # the mean path's samples
WIDTHS = 25  # candidate kernel widths per step, log-spaced over two decades
# the map's stretch at the demonstrations stays within [1 / CONDITION, CONDITION] in every
# direction: where it compounds beyond (strongly curved paths), the field's speed does too
CONDITION = 10.0
SPEED_NODES = 50  # the speed table's nodes, equally spaced in |y| from 0 to the farthest sample
SPEED_BANDWIDTH = 1.0  # the table's Gaussian smoothing, in node steps


@dataclass
class Diffeomorphism:
    """``phi(x) - phi(x*)``: the kernel translations (module doc) and the attractor's image."""

    centres: Array  # (M, d) c_j
    shifts: Array  # (M, d) v_j
    rhos: Array  # (M,) rho_j (inverse widths)
    origin: Array  # (d,) phi(x*)
    # the demonstrated speed s(w) at w = 0, step, 2 step, ... (constant beyond), its cap's
    # rate kappa (1/s); empty: the fixed-profile approach (module doc)
    speeds: Array = field(default_factory=lambda: np.zeros(0))
    speed_step: float = 0.0
    speed_cap: float = 0.0
    # the GMR's share lambda_0 in [0, 1] and its radius w_b in |y| (module doc); 0: none
    gmr_weight: float = 0.0
    gmr_radius: float = 0.0
    gmr_rate: float = 1.0  # m >= 1: the GMR part descends V at m rho(V)
    gmr_near: float = 0.0  # r_g: the GMR part's rate m alpha / (1 + |y| / r_g) (0: m alpha)

    @property
    def n_kernels(self) -> int:
        return len(self.rhos)

    def forward_batch(self, x: Array) -> Array:
        """``y = phi(x) - phi(x*)`` at rows of ``x``."""
        y = np.array(np.atleast_2d(x), float)
        for c, v, r in zip(self.centres, self.shifts, self.rhos, strict=True):
            d = y - c
            y = y + np.exp(-r * r * np.einsum("ni,ni->n", d, d))[:, None] * v
        return y - self.origin

    def activations(self, x: Array) -> Array:
        """The kernels ``k_j = exp(-rho_j^2 |y_{j-1} - c_j|^2)`` (M,) along the chain at one
        state ``x`` (``y_0 = x``, ``y_j = y_{j-1} + k_j v_j``)."""
        y = np.array(x, float)
        out = np.empty(self.n_kernels)
        for j, (c, v, r) in enumerate(zip(self.centres, self.shifts, self.rhos, strict=True)):
            out[j] = math.exp(-r * r * float((y - c) @ (y - c)))
            y = y + out[j] * v
        return out

    def forward_and_jacobian_batch(self, x: Array) -> tuple[Array, Array]:
        """``y`` and ``J_phi`` at rows of ``x`` (the chain rule over the kernels):
        ``(n, d)`` and ``(n, d, d)``."""
        y = np.array(np.atleast_2d(x), float)
        n, dim = y.shape
        jac = np.broadcast_to(np.eye(dim), (n, dim, dim)).copy()
        for c, v, r in zip(self.centres, self.shifts, self.rhos, strict=True):
            d = y - c
            k = np.exp(-r * r * np.einsum("ni,ni->n", d, d))
            g = np.einsum("na,nab->nb", d, jac)
            jac = jac - (2.0 * r * r * k)[:, None, None] * v[None, :, None] * g[:, None, :]
            y = y + k[:, None] * v
        return y - self.origin, jac

    def with_speeds(self, speeds: Array, step: float, cap: float) -> Diffeomorphism:
        """The same map with the speed table ``speeds`` (nodes ``step`` apart) and cap
        ``kappa``."""
        return Diffeomorphism(self.centres, self.shifts, self.rhos, self.origin,
                              np.asarray(speeds, float), float(step), float(cap),
                              self.gmr_weight, self.gmr_radius, self.gmr_rate, self.gmr_near)

    def with_gmr(self, weight: float, radius: float, rate: float = 1.0,
                 near: float = 0.0) -> Diffeomorphism:
        """The same map and table with the GMR's share ``lambda_0``, its radius ``w_b``, and
        the GMR part's rate ``m`` and ``r_g``."""
        return Diffeomorphism(self.centres, self.shifts, self.rhos, self.origin, self.speeds,
                              self.speed_step, self.speed_cap, float(weight), float(radius),
                              float(rate), float(near))

    def speed(self, w: Array) -> Array:
        """``s(w)``: the table interpolated linearly, its last node's value beyond it."""
        return np.interp(w, self.speed_step * np.arange(len(self.speeds)), self.speeds)

    def velocity_batch(self, x: Array, alpha: float, r_near: float, far_rate: float = 0.0,
                       w_far: float = math.inf, gmr: Array | None = None) -> Array:
        """The pulled-back field: ``J_phi^{-1} (-alpha y / (1 + |y| / r_near))`` without a
        speed table, ``-sigma J_phi^{-1} y / |y|`` with one (module doc); beyond ``w_far``
        the approach's rate in ``|y|`` gains ``beta (|y| - w_far)``.  With a GMR share, the
        blend with the GMR's field ``gmr`` (rows at ``x``) descending ``V`` (module doc)."""
        y, jac = self.forward_and_jacobian_batch(x)
        w = np.linalg.norm(y, axis=1)
        safe_w = np.where(w > 0, w, 1.0)
        rate = alpha / (1.0 + w / r_near) + far_rate * np.maximum(w - w_far, 0.0) / safe_w
        if not len(self.speeds):
            f = np.linalg.solve(jac, -(rate[:, None] * y)[..., None])[..., 0]
        else:
            q = np.linalg.solve(jac, (y / safe_w[:, None])[..., None])[..., 0]
            qn = np.linalg.norm(q, axis=1)
            sigma = np.minimum(self.speed(w) / np.where(qn > 0, qn, 1.0), self.speed_cap * w)
            sigma = np.maximum(sigma, rate * w)
            f = -sigma[:, None] * q
        if self.gmr_weight <= 0 or gmr is None:
            return f
        g = 2.0 * np.einsum("nij,ni->nj", jac, y)  # grad V
        norm2 = np.einsum("ni,ni->n", g, g)
        if self.gmr_near > 0:
            boost = self.gmr_rate * alpha / (1.0 + w / self.gmr_near)
        else:
            boost = self.gmr_rate * rate
        need = np.einsum("ni,ni->n", g, gmr) + 2.0 * np.maximum(rate, boost) * w * w
        lift = np.where(need > 0, need / np.where(norm2 > 0, norm2, 1.0), 0.0)
        repaired = gmr - lift[:, None] * g
        share = self.gmr_weight * w * w / (w * w + self.gmr_radius**2)
        return f + share[:, None] * (repaired - f)

    def check(self) -> str | None:
        """Why this is not a diffeomorphism fixing the certificate, or None."""
        m = self.n_kernels
        d = self.origin.shape[0] if self.origin.ndim == 1 else -1
        if (d < 1 or self.centres.shape != (m, d) or self.shifts.shape != (m, d)
                or self.rhos.shape != (m,)):
            return "the kernel arrays have inconsistent shapes"
        if not all(np.all(np.isfinite(a)) for a in (self.centres, self.shifts, self.rhos,
                                                     self.origin)):
            return "the kernel arrays are not finite"
        if np.any(self.rhos <= 0):
            return "a kernel width is not positive"
        worst = float(np.max(self.rhos * np.linalg.norm(self.shifts, axis=1), initial=0.0))
        if worst >= INVERTIBLE:
            return (f"a kernel translation is not invertible (rho |v| = {worst:.4g} >= "
                    f"sqrt(e/2) = {INVERTIBLE:.4g})")
        if len(self.speeds) and not (
                self.speeds.ndim == 1 and len(self.speeds) >= 2
                and np.all(np.isfinite(self.speeds)) and np.all(self.speeds >= 0)
                and math.isfinite(self.speed_step) and self.speed_step > 0
                and math.isfinite(self.speed_cap) and self.speed_cap > 0):
            return ("the speed table is not at least two finite non-negative speeds with a "
                    "positive step and cap")
        if not (0.0 <= self.gmr_weight <= 1.0 and (
                self.gmr_weight == 0.0 or (0.0 < self.gmr_radius < math.inf
                                           and 1.0 <= self.gmr_rate < math.inf))):
            return ("the GMR's share is not in [0, 1] with a positive finite radius and a "
                    "rate factor of at least 1")
        return None


def mean_path(states: list[Array], phases: list[Array], n: int = PATH_POINTS) -> Array:
    """The demonstrations' mean path: each resampled at ``n`` equal steps of its phase
    (normalised time), then averaged sample by sample."""
    grid = np.linspace(0.0, 1.0, n)
    paths = []
    for x, p in zip(states, phases, strict=True):
        span = float(p[-1] - p[0])
        u = (p - p[0]) / span if span > 0 else np.linspace(0.0, 1.0, len(p))
        paths.append(np.stack([np.interp(grid, u, x[:, i]) for i in range(x.shape[1])], axis=1))
    return np.mean(paths, axis=0)


def straight_line(path: Array, attractor: Array) -> Array:
    """The path's image under a perfect ``phi``: the segment from its start to the attractor,
    each point placed at the fraction of the path's length travelled."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    u = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(path))
    return attractor + (1.0 - u)[:, None] * (path[0] - attractor)


def fit_diffeomorphism(path: Array, attractor: Array, max_kernels: int = MAX_KERNELS,
                       safety: float = SAFETY, tol: float = 1e-3,
                       guard: Array | None = None,
                       condition: float = CONDITION) -> Diffeomorphism:
    """Greedy matching of ``path`` onto :func:`straight_line` (module doc): at step ``j`` the
    point ``p_i`` farthest from its target ``t_i`` gives ``c_j = p_i``, ``v_j = t_i - p_i``,
    and ``rho_j`` is the candidate (``WIDTHS`` log-spaced up to ``safety sqrt(e/2) / |v_j|``)
    that minimises ``sum_i |t_i - psi_j(p_i)|^2`` among those that keep every singular value
    of ``J_phi`` at the points ``guard`` (the path's own when None) within ``[1 / condition,
    condition]``; every point then moves by ``psi_j``.  Stops after ``max_kernels``, when
    every point is within ``tol`` of the path's extent, or when no width keeps the bound.

    The bound is checked only where it may fail: a kernel changes ``J_i`` by the rank-one
    ``E_i = -2 rho^2 k_i v g_i^T``, whose norm is ``|E_i|_2 = 2 rho^2 k_i |v| |g_i|``, and by
    Weyl's inequality every singular value moves by at most that; each guard point keeps a
    lower bound of its smallest singular value and an upper bound of its largest (exact where
    it was last computed, as the square roots of the eigenvalues of ``J_i^T J_i``), so a
    point whose bounds stay within the range after the move needs no computation (most
    points: the kernels are local)."""
    attractor = np.asarray(attractor, float)
    points = np.array(path, float)
    target = straight_line(points, attractor)
    extent = float(np.max(np.linalg.norm(points - attractor, axis=1), initial=0.0))
    watched = np.array(points if guard is None else guard, float)  # phi(guard) so far
    jac = np.broadcast_to(np.eye(points.shape[1]), (len(watched),) + (points.shape[1],) * 2
                          ).copy()
    lo, hi = 1.0 / condition, condition
    sv_low = np.ones(len(watched))  # bounds of each J_i's smallest and largest singular value
    sv_high = np.ones(len(watched))
    centres, shifts, rhos = [], [], []
    for _ in range(max_kernels if extent > 0 else 0):
        error = target - points
        sq = np.einsum("ni,ni->n", error, error)
        i = int(np.argmax(sq))
        if sq[i] <= (tol * extent) ** 2:
            break
        c, v = points[i].copy(), error[i].copy()
        top = safety * INVERTIBLE / math.sqrt(float(sq[i]))
        rho = top * np.logspace(-2.0, 0.0, WIDTHS)
        dist2 = np.einsum("ni,ni->n", points - c, points - c)
        k = np.exp(-np.outer(rho * rho, dist2))  # (WIDTHS, n)
        # sum_i |e_i - k_i v|^2 = sum |e|^2 - 2 k . (e v) + |v|^2 sum k^2
        cost = -2.0 * k @ (error @ v) + float(v @ v) * np.einsum("wn,wn->w", k, k)
        offset = watched - c
        g = np.einsum("na,nab->nb", offset, jac)
        g_norm = np.linalg.norm(g, axis=1) * math.sqrt(float(v @ v))
        chosen = None
        for best in np.argsort(cost, kind="stable"):
            r2 = float(rho[best]) ** 2
            kw = np.exp(-r2 * np.einsum("ni,ni->n", offset, offset))
            move = 2.0 * r2 * kw * g_norm  # |E_i|_2, Weyl's bound on each singular value's move
            low, high = sv_low - move, sv_high + move
            doubt = np.flatnonzero((low < lo) | (high > hi))
            if len(doubt):
                new = (jac[doubt] - (2.0 * r2 * kw[doubt])[:, None, None] * v[None, :, None]
                       * g[doubt, None, :])
                # the singular values squared: the eigenvalues of J^T J (ascending)
                sq = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", new, new))
                if sq[:, 0].min() < lo * lo or sq[:, -1].max() > hi * hi:
                    continue
                low[doubt] = np.sqrt(np.maximum(sq[:, 0], 0.0))
                high[doubt] = np.sqrt(sq[:, -1])
            chosen = int(best)
            break
        if chosen is None:
            break
        points = points + k[chosen][:, None] * v
        watched = watched + kw[:, None] * v
        jac = jac - (2.0 * r2 * kw)[:, None, None] * v[None, :, None] * g[:, None, :]
        sv_low, sv_high = low, high
        centres.append(c)
        shifts.append(v)
        rhos.append(float(rho[chosen]))
    d = len(attractor)
    raw = Diffeomorphism(np.reshape(centres, (-1, d)), np.reshape(shifts, (-1, d)),
                         np.asarray(rhos, float), np.zeros(d))
    return Diffeomorphism(raw.centres, raw.shifts, raw.rhos,
                          raw.forward_batch(attractor[None])[0])


def speed_profile(diffeo: Diffeomorphism, states: Array, velocities: Array,
                  nodes: int = SPEED_NODES) -> tuple[Array, float]:
    """The demonstrated speed against progress: ``w_i = |phi(x_i) - phi(x*)|`` of every
    sample, and at ``nodes`` equally spaced ``w_g`` from 0 to ``max w_i`` the Gaussian-weighted
    mean ``s_g = sum_i k_gi |x_dot_i| / sum_i k_gi`` (bandwidth ``SPEED_BANDWIDTH`` steps),
    ``s_0 = 0``.  Returns ``(speeds, step)``; no table (empty) for motionless data."""
    w = np.linalg.norm(diffeo.forward_batch(states), axis=1)
    speed = np.linalg.norm(velocities, axis=1)
    top = float(w.max(initial=0.0))
    if not (top > 0 and math.isfinite(top) and float(speed.max(initial=0.0)) > 0):
        return np.zeros(0), 0.0
    step = top / (nodes - 1)
    z = (step * np.arange(nodes)[:, None] - w[None]) / (SPEED_BANDWIDTH * step)
    k = np.exp(-0.5 * z * z)
    table = (k @ speed) / np.maximum(k.sum(axis=1), 1e-300)
    table[0] = 0.0
    return table, step


def speed_scale(starts: Array, attractor: Array, duration: float, alpha: float,
                tolerance: float) -> float:
    """``r_near`` such that the straight approach of the module doc, from the median start
    distance ``w_0``, reaches ``tolerance`` in ``duration``:
    ``(ln(w_0 / tol) + (w_0 - tol) / r_near) / alpha = duration`` (at least ``w_0``'s
    exponential approach, when that alone takes longer)."""
    w0 = float(np.median(np.linalg.norm(np.atleast_2d(starts) - attractor, axis=1)))
    if w0 <= tolerance:
        return math.inf
    room = alpha * duration - math.log(w0 / tolerance)
    return (w0 - tolerance) / room if room > 0 else math.inf


FAR = 60.0  # r^2 |y - c|^2 beyond which the compiled field skips a kernel (exp(-60) = 9e-27)


@njit(cache=True)
def diffeo_map(x: Array, centres: Array, shifts: Array, rhos: Array) -> tuple[Array, Array]:
    """``phi(x)`` and its Jacobian, compiled: the kernels ``y <- y + k_j v_j`` with
    ``k_j = exp(-r_j^2 |y - c_j|^2)`` applied in order, ``J <- (I - 2 r_j^2 k_j v_j (y -
    c_j)^T) J``; a kernel farther than :data:`FAR` is skipped (it moves ``y`` and ``J`` by
    less than their rounding)."""
    d = x.shape[0]
    y = x.copy()
    jac = np.eye(d)
    g = np.empty(d)  # one buffer: an allocation per kernel cost more than its arithmetic
    for j in range(rhos.shape[0]):
        r2 = rhos[j] * rhos[j]
        s = 0.0
        for a in range(d):
            s += (y[a] - centres[j, a]) ** 2
        if r2 * s > FAR:
            continue
        k = math.exp(-r2 * s)
        # J <- (I - 2 r^2 k v (y - c)^T) J: a rank-one update, row by row
        for b in range(d):
            acc = 0.0
            for a in range(d):
                acc += (y[a] - centres[j, a]) * jac[a, b]
            g[b] = acc
        for a in range(d):
            for b in range(d):
                jac[a, b] -= 2.0 * r2 * k * shifts[j, a] * g[b]
        for a in range(d):
            y[a] += k * shifts[j, a]
    return y, jac


@njit(cache=True)
def diffeo_velocity(x: Array, centres: Array, shifts: Array, rhos: Array, origin: Array,
                    alpha: float, r_near: float, speeds: Array, step: float,
                    cap: float, far_rate: float, w_far: float, gmr: Array,
                    weight: float, radius: float, factor: float, near: float) -> Array:
    """:meth:`Diffeomorphism.velocity_batch` at one state, compiled (``gmr`` the GMR's
    field there, used when ``weight > 0``); the map is evaluated once."""
    d = x.shape[0]
    y, jac = diffeo_map(x, centres, shifts, rhos)
    w2 = 0.0
    for a in range(d):
        y[a] -= origin[a]
        w2 += y[a] * y[a]
    w = math.sqrt(w2)
    rate = alpha / (1.0 + w / r_near)
    if w > w_far:
        rate += far_rate * (w - w_far) / w
    f = _pulled_back(y, jac, w, rate, speeds, step, cap)
    if weight <= 0.0 or w2 <= 0.0:
        return f
    g = 2.0 * (jac.T @ y)
    boost = factor * alpha / (1.0 + w / near) if near > 0.0 else factor * rate
    need = 2.0 * max(rate, boost) * w2
    norm2 = 0.0
    for a in range(d):
        need += g[a] * gmr[a]
        norm2 += g[a] * g[a]
    lift = need / norm2 if need > 0.0 and norm2 > 0.0 else 0.0
    share = weight * w2 / (w2 + radius * radius)
    for a in range(d):
        f[a] += share * (gmr[a] - lift * g[a] - f[a])
    return f


@njit(cache=True)
def _pulled_back(y: Array, jac: Array, w: float, rate: float, speeds: Array, step: float,
                 cap: float) -> Array:
    """The pulled-back straight approach of :func:`diffeo_velocity` (no GMR share) at the
    latent ``y = phi(x) - phi(x*)``, ``w = |y|``, the map's Jacobian ``jac`` and the
    approach's rate."""
    n = speeds.shape[0]
    if n == 0:
        return np.linalg.solve(jac, -rate * y)
    q = np.linalg.solve(jac, y / w) if w > 0.0 else np.zeros(y.shape[0])
    qn = math.sqrt(np.sum(q * q))
    g = w / step
    if g >= n - 1:
        s = speeds[n - 1]
    else:
        i = int(g)
        s = speeds[i] + (g - i) * (speeds[i + 1] - speeds[i])
    sigma = min(s / (qn if qn > 0.0 else 1.0), cap * w)
    sigma = max(sigma, rate * w)
    return -sigma * q


@njit(cache=True)
def diffeo_velocity_batch(x: Array, centres: Array, shifts: Array, rhos: Array,
                          origin: Array, alpha: float, r_near: float, speeds: Array,
                          step: float, cap: float, far_rate: float, w_far: float,
                          gmr: Array, weight: float, radius: float, factor: float,
                          near: float) -> Array:
    """:func:`diffeo_velocity` at every row of ``x`` (``gmr`` the GMR's field at them)."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = diffeo_velocity(x[i].copy(), centres, shifts, rhos, origin, alpha, r_near,
                                 speeds, step, cap, far_rate, w_far, gmr[i], weight, radius,
                                 factor, near)
    return out
