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

# name -> (module, attribute, the declared arguments of its options): imported on first use,
# so the command line reads the declarations (dsmp.pipeline.parameters) without the library
_FUNCTIONS = {
    "ingest": ("learning", "ingest", "INGEST"), "fit": ("learning", "fit", "FIT"),
    "reproduce": ("reproduction", "reproduce", "REPRODUCE"),
    "evaluate": ("assessment", "evaluate", "EVALUATE"),
    "region": ("assessment", "region", None),
    "draw_figures": ("assessment", "draw_figures", "PLOT"),
    "report_page": ("assessment", "report_page", None),
    "replay_page": ("assessment", "replay_page", "REPLAY"),
    "load": ("loading", "load", None),
}
_CLASSES = {"Model": "learning", "Rollout": "reproduction", "Sweep": "reproduction",
            "Metrics": "assessment", "Region": "assessment"}
_TAKEN = {"reproduce": ("robot",)}  # declared arguments the function takes by position

__all__ = ["Dataset", *sorted(_CLASSES), *sorted(_FUNCTIONS)]


def declared(fn: Callable[..., Any], spec: Any, *taken: str) -> Callable[..., Any]:
    """``fn`` in the Python API's words, its ``**options`` shown as the declared arguments
    (so ``help()`` and a notebook's completion list them with their defaults)."""
    from dsmp.validation import python_words

    wrapped = python_words(fn)
    if spec is None:
        return wrapped
    sig = inspect.signature(fn)
    fixed = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    keywords = [inspect.Parameter(p.name, inspect.Parameter.KEYWORD_ONLY, default=p.default)
                for p in spec.params if p.name not in taken]
    wrapped.__signature__ = sig.replace(parameters=[*fixed, *keywords])  # type: ignore[attr-defined]
    return wrapped


def __getattr__(name: str) -> Any:
    """The pipeline's functions and result classes, imported on first use."""
    import importlib

    if name in _CLASSES:
        return getattr(importlib.import_module(f"dsmp.pipeline.{_CLASSES[name]}"), name)
    if name not in _FUNCTIONS:
        raise AttributeError(f"module 'dsmp.pipeline' has no attribute {name!r}")
    module, attribute, spec_name = _FUNCTIONS[name]
    from dsmp.pipeline import parameters

    fn = getattr(importlib.import_module(f"dsmp.pipeline.{module}"), attribute)
    value = declared(fn, getattr(parameters, spec_name) if spec_name else None,
                     *_TAKEN.get(name, ()))
    globals()[name] = value  # once
    return value
