"""dsmp: learn robot motions from demonstrations as dynamical systems.

Implements Gribovskaya & Billard, "Learning Nonlinear Multi-Variate Motion Dynamics for
Real-Time Position and Orientation Control of Robotic Manipulators": a Gaussian Mixture Model
over ``[state; velocity]`` read out by Gaussian Mixture Regression (Eq. 4-7), one dynamical
system for the end-effector's position and one for its orientation (Eq. 8).
"""

from typing import Any

from dsmp import numba_cache as _numba_cache

_numba_cache.configure()  # before any compiled kernel is declared (numba reads it then)

__version__ = "0.2.0"
# (not "plot", "report", "region", "replay": the names of modules of this package)
_PIPELINE = ("Dataset", "Metrics", "Model", "Region", "Rollout", "Sweep", "draw_figures",
             "evaluate", "fit", "ingest", "load", "replay_page", "report_page", "reproduce")
__all__ = ["Controller", "MotionLearner", "Policy", "Twist", "load_policy", *_PIPELINE]


def __getattr__(name: str) -> Any:
    """The Python API (:mod:`dsmp.pipeline`, :mod:`dsmp.api`), imported on first use so
    ``import dsmp`` stays light."""
    if name in _PIPELINE:
        from dsmp import pipeline

        return getattr(pipeline, name)
    if name == "MotionLearner":
        from dsmp.estimator import MotionLearner

        return MotionLearner
    if name in __all__:
        from dsmp import api

        return getattr(api, name)
    raise AttributeError(f"module 'dsmp' has no attribute {name!r}")
