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

from dsmp.formats.dataset import Dataset
from dsmp.pipeline import assessment, learning, loading, reproduction
from dsmp.validation import python_words

ingest = python_words(learning.ingest)
fit = python_words(learning.fit)
reproduce = python_words(reproduction.reproduce)
evaluate = python_words(assessment.evaluate)
region = python_words(assessment.region)
draw_figures = python_words(assessment.draw_figures)
report_page = python_words(assessment.report_page)
load = python_words(loading.load)
Model = learning.Model
Rollout = reproduction.Rollout
Sweep = reproduction.Sweep
Metrics = assessment.Metrics
Region = assessment.Region

__all__ = ["Dataset", "Metrics", "Model", "Region", "Rollout", "Sweep", "draw_figures",
           "evaluate", "fit", "ingest", "load", "region", "report_page", "reproduce"]
