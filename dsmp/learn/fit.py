"""Fit the two DS of a task (Eq. 8) from a data set: position ``[x; x_dot]`` and orientation.

Each DS is an independent GMM over its ``[state; velocity]`` samples from all
demonstrations, read out by GMR.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.learn.gmm import FitResult, fit_gmm, fit_gmm_bic
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.policy import VARIABLES, DynamicalSystem, Policy

ORIENTATIONS = ("rotvec", "axis-angle")
WHICH = ("both", "position", "orientation")


@dataclass(frozen=True)
class FitOptions:
    """Everything that decides a fit; recorded in the model file's provenance."""

    components: int | None = None  # None: choose by BIC
    min_components: int = 1
    max_components: int = 10
    init: str = "mesh"
    seed: int = 0
    reg_covar: float = 1e-3
    orientation: str = "rotvec"
    which: str = "both"
    max_iter: int = 500
    tol: float = 1e-6
    stability: str = "none"  # none | local | global (dsmp.learn.stability)
    lyapunov: str = "wsaqf"  # for global: identity | quadratic | wsaqf


def _phase(dataset: Dataset) -> np.ndarray:
    """Normalised time in [0, 1] of every sample, demonstrations stacked."""
    return np.concatenate([d.t / d.t[-1] for d in dataset.demos])


def _fit_one(data: np.ndarray, phase: np.ndarray, options: FitOptions, label: str,
             path: str) -> FitResult:
    kwargs: dict[str, Any] = dict(
        phase=phase, init=options.init, seed=options.seed, reg_covar=options.reg_covar,
        max_iter=options.max_iter, tol=options.tol,
    )
    try:
        if options.components is None:
            return fit_gmm_bic(
                data, range(options.min_components, options.max_components + 1), **kwargs
            )
        return fit_gmm(data, options.components, **kwargs)
    except DsmpError as exc:
        raise DsmpError(f"{label} model: {exc.message}", exc.path or path or None) from None


def _system(name: str, representation: str, variables: tuple[list[str], list[str]],
            states: np.ndarray, data: np.ndarray, result: FitResult,
            attractor: np.ndarray) -> DynamicalSystem:
    d = states.shape[1]
    gmm = result.gmm
    info: dict[str, Any] = {
        "n_components": gmm.n_components,
        "n_samples": result.n_samples,
        "log_likelihood": result.log_likelihood,
        "bic": result.bic,
        "init": result.init,
        "seed": result.seed,
        "converged": result.converged,
        "n_iter": result.n_iter,
        "reg_covar": result.reg_covar,
        "reg_diagonal": result.reg_diagonal,
        "stability": "none",
        "variables": variables[0] + variables[1],
        "bic_curve": result.bic_curve,
    }
    del data
    return DynamicalSystem(
        name=name,
        representation=representation,
        gmr=GaussianMixtureRegression(gmm.priors, gmm.means, gmm.covariances, in_dim=d),
        attractor=attractor,
        bounding_box=np.stack([states.min(axis=0), states.max(axis=0)]),
        info=info,
    )


def fit_policy(dataset: Dataset, options: FitOptions) -> Policy:
    """Learn the position and/or orientation DS of ``dataset``."""
    if options.orientation not in ORIENTATIONS:
        raise DsmpError(
            f"unknown --orientation '{options.orientation}'; use one of {', '.join(ORIENTATIONS)}"
        )
    phase = _phase(dataset)
    position = orientation = None
    want_pos = options.which in ("both", "position")
    want_ori = options.which in ("both", "orientation")
    if options.which == "position" and not dataset.position_dim:
        raise DsmpError("has no position data; fit --only orientation", dataset.path)
    if options.which == "orientation" and not dataset.has_orientation:
        raise DsmpError("has no orientation data; fit --only position", dataset.path)
    if want_pos and dataset.position_dim:
        data = dataset.stacked("position", "velocity")
        d = dataset.position_dim
        result = _fit_one(data, phase, options, "position", dataset.path)
        names = VARIABLES["cartesian" if d == 3 else "cartesian2"]
        position = _system("position", "cartesian", names, data[:, :d], data, result,
                           np.zeros(d))
    if want_ori and dataset.has_orientation:
        if options.orientation == "rotvec":
            data = dataset.stacked("rotvec", "rotvec_velocity")
            attractor = np.zeros(3)
        else:
            data = dataset.stacked("axis_angle", "axis_angle_velocity")
            final_axes = np.stack([demo.axis_angle[-1, :3] for demo in dataset.demos])
            mean_axis = final_axes.mean(axis=0)
            norm = np.linalg.norm(mean_axis)
            axis = mean_axis / norm if norm > 1e-9 else final_axes[0]
            attractor = np.concatenate([axis, [0.0]])
        result = _fit_one(data, phase, options, "orientation", dataset.path)
        d = data.shape[1] // 2
        orientation = _system("orientation", options.orientation,
                              VARIABLES[options.orientation], data[:, :d], data, result,
                              attractor)
    provenance = {
        "dataset": dataset.provenance.get("output", ""),
        "fit_options": asdict(options),
    }
    return Policy(position=position, orientation=orientation, provenance=provenance)
