"""The pipeline as Python functions, each the one implementation its command calls.

.. code-block:: python

    import dsmp

    dataset = dsmp.ingest(["demo1.csv", "demo2.csv"])            # dsmp ingest
    model = dsmp.fit(dataset, seed=1)                             # dsmp fit
    rollout = dsmp.reproduce(model, "katana", scenario="push")    # dsmp reproduce
    sweep = dsmp.reproduce(model, "katana", starts=20)            # ... --starts 20
    metrics = dsmp.evaluate(sweep, dataset=dataset)               # dsmp evaluate
    print(metrics.table())
    region = dsmp.evaluate(model)                                 # ... --model: the region
    dsmp.draw_figures("figures", rollout, dataset=dataset, model=model)  # dsmp plot
    model.save("model.h5")                                        # the file dsmp fit writes
    model = dsmp.load("model.h5")                                 # any file dsmp writes

The arguments and defaults are the commands' (the flag's name with underscores:
``--min-components`` is ``min_components``; :mod:`dsmp.pipeline.parameters` declares them
once for both), checked the same way: a value the command refuses raises
:class:`~dsmp.validation.InvalidArgument` (a :class:`ValueError`) naming the argument.  The
same inputs and seeds give the same results as the commands, to the bit.
"""

import inspect
from collections.abc import Callable
from typing import Any

from dsmp.formats.dataset import Dataset
from dsmp.pipeline import assessment, learning, loading, reproduction
from dsmp.pipeline.parameters import EVALUATE, FIT, INGEST, PLOT, REPRODUCE, Spec
from dsmp.validation import python_words


def declared(fn: Callable[..., Any], spec: Spec, *taken: str) -> Callable[..., Any]:
    """``fn`` in the Python API's words, its ``**options`` shown as the declared arguments
    (so ``help()`` and a notebook's completion list them with their defaults)."""
    wrapped = python_words(fn)
    sig = inspect.signature(fn)
    fixed = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    keywords = [inspect.Parameter(p.name, inspect.Parameter.KEYWORD_ONLY, default=p.default)
                for p in spec.params if p.name not in taken]
    wrapped.__signature__ = sig.replace(parameters=[*fixed, *keywords])  # type: ignore[attr-defined]
    return wrapped


ingest = declared(learning.ingest, INGEST)
fit = declared(learning.fit, FIT)
reproduce = declared(reproduction.reproduce, REPRODUCE, "robot")
evaluate = declared(assessment.evaluate, EVALUATE)
region = python_words(assessment.region)
draw_figures = declared(assessment.draw_figures, PLOT)
report_page = python_words(assessment.report_page)
load = python_words(loading.load)
Model = learning.Model
Rollout = reproduction.Rollout
Sweep = reproduction.Sweep
Metrics = assessment.Metrics
Region = assessment.Region

__all__ = ["Dataset", "Metrics", "Model", "Region", "Rollout", "Sweep", "draw_figures",
           "evaluate", "fit", "ingest", "load", "region", "report_page", "reproduce"]
