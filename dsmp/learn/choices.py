"""The choices and the command's defaults of a fit, as plain data (a leaf module: the
argument declarations of :mod:`dsmp.pipeline.parameters` read them without importing the
learners)."""

from __future__ import annotations

from typing import Any

ORIENTATIONS = ("rotvec", "axis-angle")
SELECTIONS = ("rollout", "bic")
WHICH = ("both", "position", "orientation")
LYAPUNOV_KINDS = ("identity", "quadratic", "wsaqf")

# dsmp fit's defaults where they differ from FitOptions' (the library's are the paper's plain
# fit; the command's are what measures best, see the README's benchmark section)
CLI_DEFAULTS: dict[str, Any] = {
    "stability": "auto", "lyapunov": "quadratic", "selection": "rollout",
    "samples_per_demo": 200, "orientation_coupling": "progress", "background": 1e-3,
    "tol": 1e-4, "auto_modes": ("global", "lpv", "diffeo"),
}
REG_COVAR = 1e-3  # FitOptions' and the command's
COUPLING_GAIN = 10.0
