"""``model.h5``: the learned policy (schema: ``schemas/model.schema.json``).

Layout::

    /                 attrs: format="dsmp-model", format_version, dsmp_version, created,
                             provenance (JSON: dataset file and SHA-256, fit options, seed)
    /position         (and/or /orientation) one group per DS
        attrs: representation ("cartesian" | "rotvec" | "axis-angle"), state_dim,
               n_components, n_samples, log_likelihood, bic, init, seed, converged, n_iter,
               reg_covar (relative to per-dimension data variance), regularisation (text),
               stability ("none"), variables (JSON list)
        priors        (K,)
        means         (K, 2d)      [state; velocity]
        covariances   (K, 2d, 2d)
        reg_diagonal  (2d,)        added to every covariance's diagonal during EM
        attractor     (d,)
        bounding_box  (2, d)       min and max of the demonstrated states
        bic_curve     (n, 2)       [K, BIC] rows, when --components auto
        stability/    (stability local, global or lpv) the repair and its certificate
            attrs: mode, decay_rate (alpha, 1/s), v_near, step_margin (tau, s), far_rate
                   (beta, 1/s) and v_far (absent: no far law), lyapunov_kind,
                   lyapunov_scale, lyapunov_agreement, arrival_time_bound (s),
                   arrival_tolerance
            local_offset (d,), local_shift (d, d), local_radius (d,),
            local_eigenvalues (d, 2) [real, imag] of the Jacobian at the attractor,
            lyapunov_p0 (d, d), lyapunov_p (L, d, d), lyapunov_mu (L, d), lyapunov_centre (d,)
            lpv: attrs mode="lpv", decay_rate, step_margin, lpv_step; array lpv_p (d, d)
            diffeo: attrs mode="diffeo", decay_rate, v_near (r_near^2), step_margin,
                   far_rate, v_far, arrival_time_bound, arrival_tolerance; arrays
                   diffeo_centres (M, d), diffeo_shifts (M, d), diffeo_rhos (M,),
                   diffeo_origin (d,); the
                   demonstrated speed: attrs diffeo_speed_step (in |y|), diffeo_speed_cap
                   (kappa, 1/s), array diffeo_speeds (G,) (absent: the fixed profile);
                   the GMR's share: attrs diffeo_gmr_weight (lambda_0), diffeo_gmr_radius
                   (w_b), diffeo_gmr_rate (m), diffeo_gmr_near (r_g) (absent: none)
    /coupling         (format_version 2; orientation coupled to position, dsmp.learn.coupling)
        attrs: kind ("position"), gain (k, 1/s), max_angle (rad), step (m), max_rate (rad/s)
        priors (K,), means (K, 6), covariances (K, 6, 6)   GMM over [x; r]
        offset (3,)   E[r | x = 0], subtracted
        kind "progress" / "hybrid": conditioned on the phase s of the position DS's
        certificate (ProgressCoupling); attrs also scale (V_0), top (s_max), floor (w_f:
        0 a linear phase, else logarithmic), pace (beta), tolerance (m: the phase ramps to 0
        within it); the GMM over
        [s; r] (K, 4) or [x; s; r] (K, 7); offset E[r | target]

Loading re-checks the certificate (dsmp.learn.stability.check_field) and refuses a model whose
certificate does not hold.  Version 2 adds the lpv mode and /coupling; version 1 files load.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.files import atomic_output
from dsmp.formats.hdf5 import (
    Damaged,
    create_hdf5,
    finite_number,
    open_dsmp,
    plain_value,
    provenance_of,
    read_array,
    reader,
    stamp_root,
    typed_attr,
    typed_value,
    write_array,
)
from dsmp.learn.coupling import (
    PROGRESS_KINDS,
    OrientationCoupling,
    ProgressCoupling,
    check_coupling,
    check_progress,
)
from dsmp.learn.diffeo import Diffeomorphism
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.lpv import LpvCertificate
from dsmp.learn.lyapunov import Lyapunov
from dsmp.learn.stability import (
    ARRIVAL_REGION,
    LocalFix,
    StableField,
    arrival_end_value,
    certified_arrival_bound,
    check_field,
    region_value_bound,
)
from dsmp.policy import REPRESENTATIONS, DynamicalSystem, Policy

FORMAT = "dsmp-model"
FORMAT_VERSION = 2
GROUPS = ("position", "orientation")
REGULARISATION_TEXT = (
    "diagonal: reg_covar x per-dimension data variance added to every covariance during EM "
    "(reg_diagonal, data units)"
)

# What dsmp fit writes (dsmp.learn.fit._build_system), as ranges the reader accepts: a value
# outside them was not written by dsmp fit, and most would make a reproduction diverge or its
# arithmetic overflow.  Lengths are in the DS's units (m, or rad for orientation states).
MAX_MAGNITUDE = 1e6  # |entry| of the states, velocities, means, box, attractor and
#                      certificate arrays (covariances: hdf5.read_array's bound)
MAX_INVERSE_LENGTH = 1e12  # 1/m: diffeo_rhos, the kernels' inverse widths (a motion of a
#                            micrometre has rho ~ 1e7; invertibility is checked exactly apart)
MAX_DEMO_DURATION = 86_400.0  # s: demo_duration and demo_dt (a demonstration lasts seconds)
MIN_DEMO_DT = 1e-6  # s: demo_dt (no motion tracker samples at more than 1 MHz)
MAX_RATE_STEP = 1.0  # decay_rate x step_margin: fit writes <= 12 x 0.005 (global) or <= 1 by
#                      construction (lpv); past 1 one Euler step of the certified period
#                      overshoots the attractor (and past 2 the motion diverges)
MAX_STEP_FRACTION = 0.1  # step_margin / demo_duration: fit writes <= 0.005
STILL_V_NEAR = 1e100  # V_near of a DS whose demonstrations never move (dsmp.learn.fit)
STILL_EXTENT = 1e-6  # a box this small is a DS that never moves: its Lyapunov scale is 1
RELATIVE_SLACK = 1e-6  # rounding allowed against a bound recomputed from the file


def write_model(path: str | Path, policy: Policy, replace: bool = True) -> None:
    """Write ``policy`` atomically to ``path`` (over an existing file only if ``replace``).

    The written file is read back with every check of :func:`read_model` before it moves in:
    dsmp never writes a model it would refuse to load.
    """
    with atomic_output(path, replace) as tmp:
        _write_model_file(tmp, policy)
        try:
            read_model(tmp)
        except DsmpError as exc:
            reason = exc.message.split("; the file is damaged")[0]
            raise DsmpError(f"the fitted model fails dsmp's own load check ({reason}); "
                            "nothing was written: change the fit options (e.g. a lower "
                            "--decay-rate) or check the demonstrations", path) from None


def _write_model_file(tmp: Path, policy: Policy) -> None:
    with create_hdf5(tmp) as f:
        stamp_root(f, FORMAT, FORMAT_VERSION, policy.provenance)
        for ds in policy.systems:
            g = f.create_group(ds.name)
            g.attrs["representation"] = ds.representation
            g.attrs["state_dim"] = np.int64(ds.dim)
            g.attrs["regularisation"] = REGULARISATION_TEXT
            for key, value in ds.info.items():
                if key in ("reg_diagonal", "bic_curve", "stability"):
                    continue
                if isinstance(value, bool):
                    g.attrs[key] = value
                elif isinstance(value, int):
                    g.attrs[key] = np.int64(value)
                elif isinstance(value, float):
                    g.attrs[key] = float(value)
                elif isinstance(value, str):
                    g.attrs[key] = value
                else:
                    g.attrs[key] = json.dumps(value)
            write_array(g, "priors", ds.gmr.priors)
            write_array(g, "means", ds.gmr.means)
            write_array(g, "covariances", ds.gmr.covariances)
            write_array(g, "reg_diagonal", ds.info["reg_diagonal"])
            write_array(g, "attractor", ds.attractor)
            write_array(g, "bounding_box", ds.bounding_box)
            if ds.info.get("bic_curve"):
                write_array(g, "bic_curve", np.asarray(ds.info["bic_curve"], float))
            g.attrs["stability"] = ds.stability
            if ds.field is not None and ds.stability != "none":
                _write_stability(g.create_group("stability"), ds)
        if policy.coupling is not None:
            _write_coupling(f.create_group("coupling"), policy.coupling)


def _write_coupling(g: h5py.Group, c: OrientationCoupling | ProgressCoupling) -> None:
    g.attrs["kind"] = "position"
    if isinstance(c, ProgressCoupling):
        g.attrs["kind"] = c.kind
        g.attrs["scale"] = float(c.scale)
        g.attrs["top"] = float(c.top)
        g.attrs["floor"] = float(c.floor)
        g.attrs["pace"] = float(c.pace)
        g.attrs["tolerance"] = float(c.tolerance)
    g.attrs["gain"] = float(c.gain)
    g.attrs["max_angle"] = float(c.max_angle)
    g.attrs["step"] = float(c.step)
    g.attrs["max_rate"] = float(c.max_rate)
    write_array(g, "priors", c.gmr.priors)
    write_array(g, "means", c.gmr.means)
    write_array(g, "covariances", c.gmr.covariances)
    write_array(g, "offset", c.offset)


def _read_coupling(g: h5py.Group, path: str | Path,
                   position: DynamicalSystem) -> OrientationCoupling | ProgressCoupling:
    kind = typed_attr(g, "kind", "string", _damaged_in("/coupling", path), "")
    if kind not in ("position", *PROGRESS_KINDS):
        raise _damaged(f"'/coupling' has unknown kind {kind!r}", path)
    n = {"position": 3, "progress": 1, "hybrid": 4}[kind]
    priors, means = _array(g, "priors", path), _array(g, "means", path)
    covs = read_array(g, "covariances", path)
    k = len(priors) if priors.ndim == 1 else 0
    if not k or means.shape != (k, n + 3) or covs.shape != (k, n + 3, n + 3) \
            or np.any(priors <= 0) or abs(float(priors.sum()) - 1.0) > 1e-6:
        raise _damaged("'/coupling' mixture arrays have the wrong shape or weights", path)
    try:
        gmr = GaussianMixtureRegression(priors, means, 0.5 * (covs + covs.transpose(0, 2, 1)),
                                        in_dim=n)
    except np.linalg.LinAlgError:
        raise _damaged("'/coupling' covariances are not positive definite", path) from None
    names = ("gain", "max_angle", "step", "max_rate") + (
        ("scale", "top", "floor", "pace", "tolerance") if n != 3 else ())
    attrs = {key: g.attrs.get(key) for key in names}
    if not all(finite_number(v) for v in attrs.values()):
        raise _damaged(f"'/coupling' attributes {', '.join(names)} must be finite numbers",
                       path)
    if n != 3:
        if position.dim != 3 or position.field is None:
            raise _damaged("'/coupling' of kind progress needs a 3-D position DS", path)
        progress = ProgressCoupling(
            gmr=gmr, offset=_array(g, "offset", path), gain=float(attrs["gain"]),
            max_angle=float(attrs["max_angle"]), step=float(attrs["step"]),
            max_rate=float(attrs["max_rate"]), scale=float(attrs["scale"]),
            top=float(attrs["top"]), field=position.field, floor=float(attrs["floor"]),
            pace=float(attrs["pace"]), tolerance=float(attrs["tolerance"]))
        why = check_progress(progress)
        if why:
            raise _damaged(f"'/coupling': {why}", path)
        return progress
    coupling = OrientationCoupling(gmr=gmr, offset=_array(g, "offset", path),
                                   gain=float(attrs["gain"]), max_angle=float(attrs["max_angle"]),
                                   step=float(attrs["step"]),
                                   max_rate=float(attrs["max_rate"]))
    why = check_coupling(coupling)
    if why:
        raise _damaged(f"'/coupling': {why}", path)
    return coupling


def _write_stability(g: h5py.Group, ds: DynamicalSystem) -> None:
    field = ds.field
    assert field is not None
    g.attrs["mode"] = field.mode
    g.attrs["step_margin"] = float(field.step_margin)
    if field.lpv is not None:
        g.attrs["decay_rate"] = float(field.lpv.alpha)
        g.attrs["lpv_step"] = float(field.lpv.step)
        write_array(g, "lpv_p", field.lpv.p)
        return
    g.attrs["decay_rate"] = float(field.decay_rate)
    g.attrs["v_near"] = float(field.v_near)
    if field.far_rate > 0:
        g.attrs["far_rate"] = float(field.far_rate)
        g.attrs["v_far"] = float(field.v_far)
    if field.diffeo is not None:
        for key in ("arrival_time_bound", "arrival_tolerance"):
            if key in ds.info:
                g.attrs[key] = float(ds.info[key])
        write_array(g, "diffeo_centres", field.diffeo.centres)
        write_array(g, "diffeo_shifts", field.diffeo.shifts)
        write_array(g, "diffeo_rhos", field.diffeo.rhos)
        write_array(g, "diffeo_origin", field.diffeo.origin)
        if len(field.diffeo.speeds):
            g.attrs["diffeo_speed_step"] = float(field.diffeo.speed_step)
            g.attrs["diffeo_speed_cap"] = float(field.diffeo.speed_cap)
            write_array(g, "diffeo_speeds", field.diffeo.speeds)
        if field.diffeo.gmr_weight > 0:
            g.attrs["diffeo_gmr_weight"] = float(field.diffeo.gmr_weight)
            g.attrs["diffeo_gmr_radius"] = float(field.diffeo.gmr_radius)
            g.attrs["diffeo_gmr_rate"] = float(field.diffeo.gmr_rate)
            g.attrs["diffeo_gmr_near"] = float(field.diffeo.gmr_near)
        return
    local = field.local
    assert local is not None
    write_array(g, "local_offset", local.offset)
    write_array(g, "local_shift", local.shift)
    write_array(g, "local_radius", local.radius)
    write_array(g, "local_eigenvalues", np.stack([local.eigenvalues.real,
                                                  local.eigenvalues.imag], axis=1))
    lyap = field.lyapunov
    if lyap is not None:
        g.attrs["lyapunov_kind"] = lyap.kind
        g.attrs["lyapunov_scale"] = float(lyap.scale)
        g.attrs["lyapunov_agreement"] = float(lyap.agreement)
        for key in ("arrival_time_bound", "arrival_tolerance"):
            if key in ds.info:
                g.attrs[key] = float(ds.info[key])
        write_array(g, "lyapunov_p0", lyap.p0)
        write_array(g, "lyapunov_p", lyap.p)
        write_array(g, "lyapunov_mu", lyap.mu)
        write_array(g, "lyapunov_centre", lyap.centre)


def _read_stability(g: h5py.Group, gmr: GaussianMixtureRegression, attractor: np.ndarray,
                    box: np.ndarray, info: dict[str, Any], where: str,
                    path: str | Path) -> StableField:
    mode = typed_attr(g, "mode", "string", _damaged_in(f"{where}/stability", path), "")
    if mode not in ("local", "global", "lpv", "diffeo"):
        raise _damaged(f"'{where}/stability' has unknown mode {mode!r}", path)
    d = len(attractor)
    here = f"{where}/stability"
    if mode == "diffeo":
        alpha = _number_attr(g, "decay_rate", here, path, unit="1/s",
                             what="the decay rate alpha")
        v_near = _number_attr(g, "v_near", here, path)
        tau = _number_attr(g, "step_margin", here, path, unit="s", default=0.0, minimum=0.0)
        _check_rate_and_step(alpha, tau, info, here, path)
        centres, shifts = _array(g, "diffeo_centres", path), _array(g, "diffeo_shifts", path)
        if centres.size % d or shifts.size % d:
            raise _damaged(f"'{here}': diffeo_centres and diffeo_shifts must be (M, {d})", path)
        diffeo = Diffeomorphism(centres=centres.reshape(-1, d), shifts=shifts.reshape(-1, d),
                                rhos=_array(g, "diffeo_rhos", path,
                                            MAX_INVERSE_LENGTH).ravel(),
                                origin=_array(g, "diffeo_origin", path).ravel())
        if "diffeo_speeds" in g:  # the demonstrated speed (absent: the fixed profile)
            diffeo = diffeo.with_speeds(
                _array(g, "diffeo_speeds", path).ravel(),
                _number_attr(g, "diffeo_speed_step", here, path),
                _number_attr(g, "diffeo_speed_cap", here, path, unit="1/s"))
        if "diffeo_gmr_weight" in g.attrs:  # the GMR's share (absent: none)
            diffeo = diffeo.with_gmr(
                _number_attr(g, "diffeo_gmr_weight", here, path, minimum=0.0),
                _number_attr(g, "diffeo_gmr_radius", here, path),
                _number_attr(g, "diffeo_gmr_rate", here, path, default=1.0),
                _number_attr(g, "diffeo_gmr_near", here, path, default=0.0, minimum=0.0))
        far_rate, v_far = _far_law(g, alpha, tau, here, path)
        why = diffeo.check()
        if why is None and diffeo.origin.shape != (d,):
            why = "its origin is not a state"
        if why is None and not np.allclose(
                Diffeomorphism(diffeo.centres, diffeo.shifts, diffeo.rhos, np.zeros(d))
                .forward_batch(attractor[None])[0], diffeo.origin, rtol=1e-9, atol=1e-12):
            why = "its origin is not the attractor's image"
        if why:
            raise _damaged(f"'{here}': the diffeomorphism is invalid ({why})", path)
        return StableField(gmr, decay_rate=alpha, v_near=v_near, step_margin=tau,
                           diffeo=diffeo, far_rate=far_rate, v_far=v_far)
    if mode == "lpv":
        values = [g.attrs.get(k) for k in ("decay_rate", "lpv_step", "step_margin")]
        if not all(finite_number(v) for v in values):
            raise _damaged(f"'{where}/stability' decay_rate, lpv_step and step_margin must be "
                           "finite numbers", path)
        _check_rate_and_step(float(values[0]), float(values[2]), info, here, path)
        cert = LpvCertificate(p=_array(g, "lpv_p", path), alpha=float(values[0]),
                              step=float(values[1]), attractor=attractor)
        return StableField(gmr, lpv=cert, step_margin=float(values[2]))
    eig = _array(g, "local_eigenvalues", path)
    local = LocalFix(
        attractor=attractor,
        offset=_array(g, "local_offset", path),
        shift=_array(g, "local_shift", path),
        radius=_array(g, "local_radius", path),
        eigenvalues=eig[:, 0] + 1j * eig[:, 1] if eig.ndim == 2 and eig.shape[1] == 2 else eig,
    )
    if (local.offset.shape != (d,) or local.shift.shape != (d, d) or local.radius.shape != (d,)
            or eig.shape != (d, 2) or np.any(local.radius <= 0)):
        raise _damaged(f"'{where}/stability' arrays have the wrong shape or sign", path)
    if mode == "local":  # alpha, V_near and tau are not used: the stored 0, inf, 0
        damaged = _damaged_in(here, path)
        return StableField(gmr, local,
                           decay_rate=float(typed_attr(g, "decay_rate", "number", damaged, 0.0)),
                           v_near=_v_near_local(g, damaged),
                           step_margin=float(typed_attr(g, "step_margin", "number", damaged,
                                                        0.0)))
    alpha = _number_attr(g, "decay_rate", here, path, unit="1/s", what="the decay rate alpha")
    v_near = _number_attr(g, "v_near", here, path)
    tau = _number_attr(g, "step_margin", here, path, unit="s", default=0.0, minimum=0.0)
    scale = _number_attr(g, "lyapunov_scale", here, path, what="the Lyapunov scale")
    _check_rate_and_step(alpha, tau, info, here, path)
    _check_lyapunov_scale(scale, attractor, box, info, here, path)
    far_rate, v_far = _far_law(g, alpha, tau, here, path)
    field = StableField(gmr, local, decay_rate=alpha, v_near=v_near, step_margin=tau,
                        far_rate=far_rate, v_far=v_far)
    damaged = _damaged_in(here, path)
    field.lyapunov = Lyapunov(
        kind=typed_attr(g, "lyapunov_kind", "string", damaged, ""),
        p0=_array(g, "lyapunov_p0", path),
        p=_array(g, "lyapunov_p", path).reshape(-1, d, d),
        mu=_array(g, "lyapunov_mu", path).reshape(-1, d),
        centre=_array(g, "lyapunov_centre", path),
        scale=scale,
        agreement=float(typed_attr(g, "lyapunov_agreement", "number", damaged, float("nan"))),
    )
    if field.lyapunov.centre.shape != (d,) or not np.allclose(field.lyapunov.centre,
                                                               attractor):
        raise _damaged(f"'{where}/stability': the Lyapunov centre is not the attractor", path)
    return field


def _number_attr(g: h5py.Group, key: str, where: str, path: str | Path, unit: str = "",
                 what: str = "", default: float | None = None,
                 minimum: float | None = None) -> float:
    """Attribute ``key``: a finite number, positive (or ``>= minimum``); ``default`` if absent
    (required when None)."""
    value = g.attrs.get(key)
    value = value.item() if isinstance(value, np.generic) else value
    if value is None and default is not None:
        return default
    label = f"'{where}' attribute {key!r}" + (f" ({what})" if what else "")
    if not finite_number(value):
        raise _damaged(f"{label} is {'missing' if value is None else 'not a finite number'}",
                       path)
    ok = value >= minimum if minimum is not None else value > 0
    if not ok:
        need = f">= {minimum:g}" if minimum is not None else "positive"
        raise _damaged(f"{label} is {value:g}{' ' + unit if unit else ''}; it must be {need}",
                       path)
    return float(value)


def _check_rate_and_step(alpha: float, tau: float, info: dict[str, Any], where: str,
                         path: str | Path) -> None:
    """``step_margin <= MAX_STEP_FRACTION x demo_duration`` and ``decay_rate x step_margin <=
    MAX_RATE_STEP``: the certified Euler step is short against the motion and against the
    decay's time constant (fit writes ``tau = min(0.01 s, 0.005 T)``, ``alpha = 12 / T``)."""
    duration = info.get("demo_duration")
    if finite_number(duration) and tau > MAX_STEP_FRACTION * duration:
        raise _damaged(f"'{where}' attribute 'step_margin' is {tau:.6g} s, more than "
                       f"{MAX_STEP_FRACTION:g} x demo_duration ({duration:.6g} s; dsmp fit "
                       "writes at most 0.005 x)", path)
    if alpha * tau > MAX_RATE_STEP:
        raise _damaged(f"'{where}' attribute 'decay_rate' is {alpha:.6g} 1/s, more than "
                       f"{MAX_RATE_STEP:g} / step_margin ({MAX_RATE_STEP / tau:.6g} 1/s): the "
                       "certified step would overshoot the attractor", path)


def _far_law(g: h5py.Group, alpha: float, tau: float, where: str,
             path: str | Path) -> tuple[float, float]:
    """``(beta, V_far)`` of the rate law beyond the demonstrations (absent: none, ``(0,
    inf)``): ``beta >= 0`` at most ``alpha`` (fit writes ``1 / duration <= alpha``), and
    ``V_far`` positive when ``beta`` is."""
    far_rate = _number_attr(g, "far_rate", where, path, unit="1/s", default=0.0, minimum=0.0)
    if far_rate == 0.0:
        return 0.0, math.inf
    v_far = _number_attr(g, "v_far", where, path)
    if far_rate > alpha * (1 + RELATIVE_SLACK):
        raise _damaged(f"'{where}' attribute 'far_rate' is {far_rate:.6g} 1/s, more than the "
                       f"decay rate alpha ({alpha:.6g} 1/s; dsmp fit writes at most alpha)",
                       path)
    return far_rate, v_far


def _check_lyapunov_scale(scale: float, attractor: np.ndarray, box: np.ndarray,
                          info: dict[str, Any], where: str, path: str | Path) -> None:
    """fit's scale is the RMS distance of the ``n_samples`` states from the attractor (1 if
    they never leave it): at most the farthest corner of the box, at least half the box's
    largest extent over ``sqrt(n_samples)``."""
    far = float(np.linalg.norm(np.maximum(np.abs(box[0] - attractor),
                                          np.abs(box[1] - attractor))))
    extent = float(np.max(box[1] - box[0]))
    n = info.get("n_samples")
    if far <= STILL_EXTENT and scale == 1.0:
        return
    low = 0.5 * extent / math.sqrt(n) if isinstance(n, int) and n > 0 else 0.0
    if not low * (1 - RELATIVE_SLACK) <= scale <= far * (1 + RELATIVE_SLACK):
        raise _damaged(f"'{where}' attribute 'lyapunov_scale' is {scale:.6g}, outside "
                       f"[{low:.3g}, {far:.3g}] (the RMS distance of the demonstrated states "
                       "from the attractor, by their bounding_box)", path)


def _check_certificate_bounds(field: StableField, g: h5py.Group, attractor: np.ndarray,
                              box: np.ndarray, info: dict[str, Any], where: str,
                              path: str | Path) -> None:
    """A certificate's ``V_near`` and arrival-time bound within what fit computes from it.
    global: ``V_end = lambda_min(P0) (tolerance / scale)^2 <= V_near <= max(V_max, V_end)``
    (or the never-moving :data:`STILL_V_NEAR`), ``V_max`` the largest ``V`` over the
    :data:`ARRIVAL_REGION` box (:func:`dsmp.learn.stability.region_value_bound`).  Every
    certified mode: ``0 <= bound <= T`` with ``T`` the bound the checked rate law gives from
    every state of that box (:func:`dsmp.learn.stability.certified_arrival_bound`; a bound
    written before it was exact, from sampled states, is below it)."""
    stab = g["stability"].attrs
    tolerance = info.get("arrival_tolerance", stab.get("arrival_tolerance"))
    v_end = None
    if finite_number(tolerance) and tolerance > 0:
        v_end = arrival_end_value(field, attractor, float(tolerance))
    if field.lyapunov is not None:
        v_max = region_value_bound(field, attractor, box, ARRIVAL_REGION)
        low = v_end if v_end is not None else 0.0
        high = max(v_max, low)
        if field.v_near != STILL_V_NEAR and not (
                low * (1 - RELATIVE_SLACK) <= field.v_near <= high * (1 + RELATIVE_SLACK)):
            raise _damaged(f"'{where}/stability' attribute 'v_near' is {field.v_near:.6g}, "
                           f"outside [{low:.3g}, {high:.3g}] (V at the arrival tolerance, and "
                           f"at most V over the {ARRIVAL_REGION:g}x bounding_box)", path)
    stored = {}
    for label, attrs in ((where, g.attrs), (f"{where}/stability", stab)):
        value = attrs.get("arrival_time_bound")
        if value is None:
            continue
        value = value.item() if isinstance(value, np.generic) else value
        if not finite_number(value):
            raise _damaged(f"'{label}' attribute 'arrival_time_bound' is not a finite number",
                           path)
        stored[label] = float(value)
        limit = 0.0 if tolerance is None or v_end is None else certified_arrival_bound(
            field, attractor, box, ARRIVAL_REGION, float(tolerance))
        if value < 0 or (v_end is not None and value > limit * (1 + RELATIVE_SLACK) + 1e-9):
            raise _damaged(f"'{label}' attribute 'arrival_time_bound' is {value:.6g} s, outside "
                           f"[0, {limit:.6g}] s (the arrival time its certificate bounds from "
                           f"the {ARRIVAL_REGION:g}x bounding_box)", path)
    if len(stored) == 2 and not math.isclose(*stored.values(), rel_tol=RELATIVE_SLACK):
        a, b = stored.values()
        raise _damaged(f"'{where}/stability' attribute 'arrival_time_bound' ({b:.6g} s) differs "
                       f"from that of '{where}' ({a:.6g} s)", path)


# The fit's record in a system's attributes that later steps compute with: what each must be.
_INFO_INTEGERS = ("n_components", "n_samples", "seed", "n_iter", "state_dim")
_INFO_COUNTS = ("n_components", "n_samples", "state_dim")  # at least 1
_INFO_FINITE = ("log_likelihood", "bic", "reg_covar", "arrival_tolerance", "arrival_time_bound")
_INFO_POSITIVE = ("demo_duration", "demo_dt")
_INFO_TYPED = {"converged": "boolean", "init": "string", "regularisation": "string"}


def _check_info(info: dict[str, Any], box: np.ndarray, where: str, path: str | Path) -> None:
    d = box.shape[1]
    for key, kind in _INFO_TYPED.items():
        if key in info:
            typed_value(info[key], key, kind, _damaged_in(where, path))
    if "variables" in info and not (isinstance(info["variables"], list)
                                    and all(isinstance(v, str) for v in info["variables"])):
        raise _damaged(f"'{where}' attribute 'variables' is not a JSON list of names", path)
    for key in _INFO_INTEGERS:
        if key in info and not (isinstance(info[key], int) and not isinstance(info[key], bool)):
            raise _damaged(f"'{where}' attribute {key!r} is not an integer", path)
        if key in info and key in _INFO_COUNTS and info[key] < 1:
            raise _damaged(f"'{where}' attribute {key!r} is {info[key]}; it must be >= 1", path)
    for key in _INFO_FINITE + _INFO_POSITIVE:
        if key in info and not (finite_number(info[key]) and (key not in _INFO_POSITIVE
                                                       or info[key] > 0)):
            raise _damaged(f"'{where}' attribute {key!r} is not a finite"
                           f"{' positive' if key in _INFO_POSITIVE else ''} number", path)
    for key in _INFO_POSITIVE:
        low = MIN_DEMO_DT if key == "demo_dt" else 0.0
        if key in info and not low <= info[key] <= MAX_DEMO_DURATION:
            span = f"[{low:g}, " if low else "(0, "
            raise _damaged(f"'{where}' attribute {key!r} is {info[key]:g} s, outside "
                           f"{span}{MAX_DEMO_DURATION:g}] s: not a demonstration dsmp fit "
                           "learns from", path)
    if "arrival_tolerance" in info and not info["arrival_tolerance"] > 0:
        raise _damaged(f"'{where}' attribute 'arrival_tolerance' is "
                       f"{info['arrival_tolerance']:g}; it must be positive", path)
    start = info.get("demo_start")
    if start is not None and not (isinstance(start, list) and len(start) == d
                                  and all(finite_number(v) for v in start)):
        raise _damaged(f"'{where}' attribute 'demo_start' is not a list of {d} finite numbers",
                       path)
    if start is not None:  # the mean of the demonstrations' first states: inside their box
        slack = RELATIVE_SLACK * (1.0 + float(np.abs(box).max()))
        if np.any(np.asarray(start) < box[0] - slack) or np.any(np.asarray(start) > box[1] + slack):
            shown = ", ".join(f"{v:.6g}" for v in start)
            raise _damaged(f"'{where}' attribute 'demo_start' [{shown}] is outside the "
                           "bounding_box of the demonstrations", path)


def _array(group: h5py.Group, name: str, path: str | Path,
           bound: float = MAX_MAGNITUDE) -> np.ndarray:
    """:func:`read_array`, refusing entries beyond ``bound`` (:data:`MAX_MAGNITUDE`: no
    demonstration in SI units comes near it; covariances: :func:`read_array`'s bound)."""
    value = read_array(group, name, path)
    top = float(np.abs(value).max(initial=0.0))
    if top > bound:
        raise _damaged(f"dataset '{group.name.rstrip('/')}/{name}' holds {top:.3g}, beyond "
                       f"+-{bound:g}: not a value dsmp fit writes", path)
    return value


def _damaged_in(where: str, path: str | Path) -> Damaged:
    """:func:`_damaged` for an attribute of the group ``where``."""
    return lambda what: _damaged(f"'{where}' attribute {what}", path)


def _v_near_local(g: h5py.Group, damaged: Damaged) -> float:
    """A local fix's stored ``v_near``: unused, written as inf (the one non-finite number a
    model file holds)."""
    value = plain_value(g.attrs.get("v_near", math.inf))
    if value == math.inf and not isinstance(value, bool):
        return math.inf
    return float(typed_value(value, "v_near", "number", damaged))


def _damaged(message: str, path: str | Path) -> DsmpError:
    """A model that is damaged on disk (or was edited): the fix is to fit it again."""
    return DsmpError(f"{message}; the file is damaged: refit with dsmp fit", path)


@reader
def read_model(path: str | Path) -> Policy:
    """Load and check a model file; raise :class:`DsmpError` naming what is wrong."""
    with open_dsmp(path, FORMAT, FORMAT_VERSION) as f:
        systems: dict[str, DynamicalSystem] = {}
        for name in GROUPS:
            if name in f:
                systems[name] = _read_system(f[name], name, path)
        if not systems:
            raise DsmpError("holds neither a 'position' nor an 'orientation' model", path)
        coupling = None
        if "coupling" in f:
            if "position" not in systems or "orientation" not in systems:
                raise _damaged("'/coupling' needs both a position and an orientation DS", path)
            coupling = _read_coupling(f["coupling"], path, systems["position"])
        return Policy(
            position=systems.get("position"),
            orientation=systems.get("orientation"),
            provenance=provenance_of(f, lambda what: _damaged(f"its attribute {what}", path)),
            coupling=coupling,
        )


def _read_system(g: h5py.Group, name: str, path: str | Path) -> DynamicalSystem:
    where = f"/{name}"
    damaged = _damaged_in(where, path)
    representation = typed_attr(g, "representation", "string", damaged, "")
    if representation not in REPRESENTATIONS:
        raise _damaged(f"'{where}' has unknown representation {representation!r}", path)
    priors = _array(g, "priors", path)
    means = _array(g, "means", path)
    covs = read_array(g, "covariances", path)
    if priors.ndim != 1 or len(priors) == 0:
        raise _damaged(f"'{where}/priors' must be a non-empty vector, shape {priors.shape}", path)
    k = len(priors)
    if means.ndim != 2 or means.shape[0] != k or means.shape[1] % 2 or means.shape[1] < 2:
        raise _damaged(
            f"'{where}/means' has shape {means.shape}, expected ({k}, 2d) for {k} priors", path
        )
    dim = means.shape[1]
    if covs.shape != (k, dim, dim):
        raise _damaged(
            f"'{where}/covariances' has shape {covs.shape}, expected ({k}, {dim}, {dim})", path
        )
    if np.any(priors <= 0) or abs(priors.sum() - 1.0) > 1e-6:
        raise _damaged(
            f"'{where}/priors' must be positive and sum to one (sum {priors.sum():.9g})", path
        )
    for i, cov in enumerate(covs):
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(cov).max())):
            raise _damaged(f"'{where}/covariances[{i}]' is not symmetric", path)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise _damaged(f"'{where}/covariances[{i}]' is not positive definite", path) from None
    d = dim // 2
    state_dim = typed_attr(g, "state_dim", "integer", damaged, d)
    if state_dim != d:
        raise _damaged(f"'{where}' state_dim {state_dim} does not match means ({d})", path)
    attractor = _array(g, "attractor", path) if "attractor" in g else np.zeros(d)
    box = _array(g, "bounding_box", path)
    if attractor.shape != (d,) or box.shape != (2, d):
        raise _damaged(f"'{where}' attractor or bounding_box has the wrong shape", path)
    if np.any(box[0] > box[1]):
        raise _damaged(f"'{where}/bounding_box' has a minimum above its maximum", path)
    slack = RELATIVE_SLACK * (1.0 + float(np.abs(box).max()))
    outside = np.any((means[:, :d] < box[0] - slack) | (means[:, :d] > box[1] + slack), axis=1)
    if outside.any():  # a mixture of the demonstrated states lies within their box
        raise _damaged(f"'{where}/means[{int(np.argmax(outside))}]' lies outside the "
                       "bounding_box of the demonstrated states", path)
    info: dict[str, Any] = {}
    for key, value in g.attrs.items():
        value = value.item() if isinstance(value, np.generic) else value
        if isinstance(value, bytes):
            value = value.decode(errors="replace")
        if isinstance(value, str) and value[:1] in "[{":  # lists and dicts are stored as JSON
            try:
                value = json.loads(value)
            except (ValueError, RecursionError):
                raise _damaged(f"'{where}' attribute {key!r} is not valid JSON", path) from None
        info[key] = value
    _check_info(info, box, where, path)
    if info.get("n_components", 1) > k:  # K, the broad background component aside
        raise _damaged(f"'{where}' attribute 'n_components' is {info['n_components']}, more than "
                       f"the {k} components its priors hold", path)
    gmr = GaussianMixtureRegression(priors, means, covs, in_dim=d)
    stability = typed_attr(g, "stability", "string", damaged, "none")
    field = StableField(gmr)
    if stability != "none":
        if "stability" not in g:
            raise _damaged(f"'{where}' says stability {stability!r} but has no certificate", path)
        field = _read_stability(g["stability"], gmr, attractor, box, info, where, path)
        if field.mode != stability:
            raise _damaged(f"'{where}' stability {stability!r} does not match its certificate",
                            path)
        why = check_field(field, box)
        if why:
            raise DsmpError(
                f"'{where}': the {stability} stability certificate does not hold ({why}); "
                "the file was altered or damaged: refit with dsmp fit",
                path,
            )
        if field.mode in ("global", "lpv", "diffeo"):
            _check_certificate_bounds(field, g, attractor, box, info, where, path)
    if "reg_diagonal" in g:
        info["reg_diagonal"] = read_array(g, "reg_diagonal", path)
        if info["reg_diagonal"].shape != (dim,) or np.any(info["reg_diagonal"] < 0):
            raise _damaged(f"'{where}/reg_diagonal' is not {dim} numbers >= 0 (what was added "
                           "to each covariance's diagonal)", path)
    if "bic_curve" in g:
        info["bic_curve"] = [(int(k_), float(b)) for k_, b in read_array(g, "bic_curve", path)]
    return DynamicalSystem(
        name=name,
        representation=representation,
        gmr=gmr,
        attractor=attractor,
        bounding_box=box,
        info=info,
        field=field,
    )
