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
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.hdf5 import (
    atomic_output,
    open_dsmp,
    provenance_of,
    read_array,
    stamp_root,
    write_array,
)
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.policy import REPRESENTATIONS, DynamicalSystem, Policy

FORMAT = "dsmp-model"
FORMAT_VERSION = 1
GROUPS = ("position", "orientation")
REGULARISATION_TEXT = (
    "diagonal: reg_covar x per-dimension data variance added to every covariance during EM "
    "(reg_diagonal, data units)"
)


def write_model(path: str | Path, policy: Policy) -> None:
    """Write ``policy`` atomically to ``path``."""
    with atomic_output(path) as tmp, h5py.File(tmp, "w") as f:
        stamp_root(f, FORMAT, FORMAT_VERSION, policy.provenance)
        for ds in policy.systems:
            g = f.create_group(ds.name)
            g.attrs["representation"] = ds.representation
            g.attrs["state_dim"] = np.int64(ds.dim)
            g.attrs["regularisation"] = REGULARISATION_TEXT
            for key, value in ds.info.items():
                if key in ("reg_diagonal", "bic_curve"):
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


def read_model(path: str | Path) -> Policy:
    """Load and check a model file; raise :class:`DsmpError` naming what is wrong."""
    with open_dsmp(path, FORMAT, FORMAT_VERSION) as f:
        systems: dict[str, DynamicalSystem] = {}
        for name in GROUPS:
            if name in f:
                systems[name] = _read_system(f[name], name, path)
        if not systems:
            raise DsmpError("holds neither a 'position' nor an 'orientation' model", path)
        return Policy(
            position=systems.get("position"),
            orientation=systems.get("orientation"),
            provenance=provenance_of(f),
        )


def _read_system(g: h5py.Group, name: str, path: str | Path) -> DynamicalSystem:
    where = f"'/{name}'"
    representation = g.attrs.get("representation")
    if isinstance(representation, bytes):
        representation = representation.decode()
    if representation not in REPRESENTATIONS:
        raise DsmpError(f"{where} has unknown representation {representation!r}", path)
    priors = read_array(g, "priors", path)
    means = read_array(g, "means", path)
    covs = read_array(g, "covariances", path)
    if priors.ndim != 1 or len(priors) == 0:
        raise DsmpError(f"{where}/priors must be a non-empty vector, shape {priors.shape}", path)
    k = len(priors)
    if means.ndim != 2 or means.shape[0] != k or means.shape[1] % 2 or means.shape[1] < 2:
        raise DsmpError(
            f"{where}/means has shape {means.shape}, expected ({k}, 2d) for {k} priors", path
        )
    dim = means.shape[1]
    if covs.shape != (k, dim, dim):
        raise DsmpError(
            f"{where}/covariances has shape {covs.shape}, expected ({k}, {dim}, {dim})", path
        )
    if np.any(priors <= 0) or abs(priors.sum() - 1.0) > 1e-6:
        raise DsmpError(
            f"{where}/priors must be positive and sum to one (sum {priors.sum():.9g})", path
        )
    for i, cov in enumerate(covs):
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(cov).max())):
            raise DsmpError(f"{where}/covariances[{i}] is not symmetric", path)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise DsmpError(f"{where}/covariances[{i}] is not positive definite", path) from None
    d = dim // 2
    state_dim = int(g.attrs.get("state_dim", d))
    if state_dim != d:
        raise DsmpError(f"{where} state_dim {state_dim} does not match means ({d})", path)
    attractor = read_array(g, "attractor", path) if "attractor" in g else np.zeros(d)
    box = read_array(g, "bounding_box", path)
    if attractor.shape != (d,) or box.shape != (2, d):
        raise DsmpError(f"{where} attractor or bounding_box has the wrong shape", path)
    info: dict[str, Any] = {}
    for key, value in g.attrs.items():
        info[key] = value.item() if isinstance(value, np.generic) else value
    if "reg_diagonal" in g:
        info["reg_diagonal"] = read_array(g, "reg_diagonal", path)
    if "bic_curve" in g:
        info["bic_curve"] = [(int(k_), float(b)) for k_, b in read_array(g, "bic_curve", path)]
    return DynamicalSystem(
        name=name,
        representation=representation,
        gmr=GaussianMixtureRegression(priors, means, covs, in_dim=d),
        attractor=attractor,
        bounding_box=box,
        info=info,
    )
