"""``evaluate``, ``region``, ``plot`` and ``report`` as Python functions: metrics of rollouts
against the demonstrations, a model's region of applicability, the paper's figures and the
HTML page.  The commands of the same names are these plus parsing, printing and files."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.jsontext import dumps
from dsmp.pipeline.learning import Model, as_dataset, as_model
from dsmp.pipeline.parameters import EVALUATE, PLOT, REPLAY
from dsmp.pipeline.reproduction import Rollout, Sweep
from dsmp.policy import Policy
from dsmp.validation import InvalidArgument, arg, check_paths, python_words

Rollouts = Sweep | Rollout | str | Path | Sequence[Rollout | str | Path]


@dataclass(repr=False)
class Report:
    """A JSON report (metrics of rollouts, or a region study) with its table and CSV."""

    data: dict[str, Any]
    path: str = ""

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    def json(self) -> str:
        """Byte-stable JSON: sorted keys, 2-space indent, no NaN, final newline."""
        return dumps(self.data) + "\n"

    @python_words
    def save(self, path: str | Path, force: bool = False) -> None:
        """Write the JSON file the command writes with ``-o`` (an existing one only with
        ``force``)."""
        from dsmp.formats.files import atomic_output, check_save_path, write_bytes

        check_save_path(path, force)
        with atomic_output(path, replace=force) as tmp:
            write_bytes(tmp, self.json().encode("utf-8"))
        self.path = str(path)

    def _repr_html_(self) -> str:  # a notebook shows the table
        import html

        return f"<pre>{html.escape(self.table())}</pre>"

    def table(self) -> str:
        raise NotImplementedError

    def csv(self) -> str:
        raise NotImplementedError

    def failure(self) -> str | None:
        """What missed, in one line, or None when everything passed."""
        raise NotImplementedError

    def count(self) -> str:
        """What the report holds, e.g. ``3 rollouts``."""
        raise NotImplementedError


class Metrics(Report):
    """``dsmp evaluate``'s report of rollouts (schemas/metrics.schema.json)."""

    @property
    def failed(self) -> int:
        return int(self.data["aggregate"]["count"] - self.data["aggregate"]["successes"])

    def table(self) -> str:
        from dsmp.evaluation import format_table
        from dsmp.validation import printable_strings

        return format_table(printable_strings(self.data)).rstrip("\n")

    def csv(self) -> str:
        from dsmp.evaluation import format_csv

        return format_csv(self.data).rstrip("\n")

    def failure(self) -> str | None:
        tol = self.data["tolerances"]
        return None if not self.failed else (
            f"{self.failed} of {self.data['aggregate']['count']} rollouts missed "
            f"{tol['position_m'] * 1000:g} mm / {tol['orientation_deg']:g} deg")

    def count(self) -> str:
        n = self.data["aggregate"]["count"]
        return f"{n} rollout{'s' if n != 1 else ''}"

    def __repr__(self) -> str:
        a = self.data["aggregate"]
        return f"Metrics({a['successes']} of {a['count']} rollouts within the tolerances)"


class Region(Report):
    """``dsmp evaluate --model``'s region of applicability (schemas/region.schema.json)."""

    @property
    def failed(self) -> int:
        return sum(r["reached_fraction"] < 1.0 for r in self.data["region"])

    def table(self) -> str:
        from dsmp.region import format_table

        return format_table(self.data["region"])

    def csv(self) -> str:
        from dsmp.region import format_csv

        return format_csv(self.data["region"])

    def failure(self) -> str | None:
        missed = [r["system"] for r in self.data["region"] if r["reached_fraction"] < 1.0]
        return None if not missed else (
            f"not every start reaches the attractor ({', '.join(missed)})")

    def count(self) -> str:
        n = len(self.data["region"])
        return f"{n} region stud{'ies' if n != 1 else 'y'}"

    def __repr__(self) -> str:
        parts = [f"{r['system']} {r['reached_fraction']:.1%}" for r in self.data["region"]]
        return f"Region({', '.join(parts)} reach the attractor)"


def _listed(rollouts: Rollouts | None) -> list[Any]:
    """The rollouts as a list (a sweep's, one alone, none)."""
    if rollouts is None:
        return []
    if isinstance(rollouts, Sweep):
        return list(rollouts.rollouts)
    if isinstance(rollouts, Rollout | str | Path):
        return [rollouts]
    if not isinstance(rollouts, list | tuple):
        raise InvalidArgument(f"{arg('rollouts')}: {type(rollouts).__name__}; give dsmp.Rollout "
                              "objects, a dsmp.Sweep or rollout file paths")
    return list(rollouts)


def _items(rollouts: Rollouts) -> list[Any]:
    """Rollout files as given, rollouts in memory as ``(name, arrays, attrs)``."""
    items: list[Any] = []
    for i, r in enumerate(_listed(rollouts)):
        if isinstance(r, Rollout):
            items.append((r.path or f"rollout_{i:03d}", r.arrays, r.attrs))
        elif isinstance(r, str | Path):
            items.append(str(r))
        else:
            raise InvalidArgument(f"{arg('rollouts')}: {type(r).__name__}; give dsmp.Rollout "
                                  "objects, a dsmp.Sweep or rollout file paths")
    if not items:
        raise InvalidArgument(f"{arg('rollouts')}: none given")
    return items


def evaluate(rollouts: Rollouts | Model | Policy | None = None, **options: Any
             ) -> Metrics | Region:
    """Metrics of rollouts (objects or files): convergence, errors, joint margins, QP cost;
    with ``dataset`` the imitation measures (mean distance in mm and degrees from the
    nearest demonstration, time over its duration, velocity RMSE, e_dot), with ``held_out``
    the ratios to the demo-to-demo floor.  ``ori_tol`` in degrees.  Given a model (or
    ``model=``) instead: its region of applicability (:func:`region`).  The options and
    defaults are ``dsmp evaluate``'s (:data:`dsmp.pipeline.parameters.EVALUATE`)."""
    from dsmp.evaluation import evaluate_rollouts
    from dsmp.sweep import check_dask_address, default_jobs

    if isinstance(rollouts, Model | Policy) or (rollouts is None and options.get("model")):
        model = options.pop("model", None) if rollouts is None else rollouts
        if rollouts is not None and options.get("model") is not None:
            raise InvalidArgument(f"give rollouts or {arg('model')}, not both")
        return region(model, **options)
    objects = {k: options[k] for k in ("dataset", "held_out")
               if isinstance(options.get(k), Dataset)}
    o = {**EVALUATE.defaults(), **EVALUATE.check(options, skip=tuple(objects)), **objects}
    if o["model"] is not None:
        raise InvalidArgument(f"{arg('model')}: the region of applicability is "
                              "dsmp.region(model); evaluate measures rollouts")
    EVALUATE.check_needs(o, EVALUATE.explicit({k: v for k, v in options.items()
                                                 if k not in objects}))
    items = _items(rollouts)
    if o["dask"]:
        check_dask_address(o["dask"])
    if o["robot_urdf"]:
        from dsmp.formats.files import regular_input

        regular_input(o["robot_urdf"], "a URDF file")
    jobs = min(o["jobs"] or default_jobs(), len(items))
    return Metrics(evaluate_rollouts(items, o["dataset"], o["pos_tol"],
                                     math.radians(o["ori_tol"]), jobs, o["dask"],
                                     o["robot_urdf"], o["held_out"]))


def region(model: Model | Policy | str | Path, *, region: float = 2.0, starts: int = 200,
           seed: int = 0, time_budget: float | None = None, jobs: int | None = None) -> Region:
    """The region of applicability (paper §IV-B): each DS rolled out from ``starts`` seeded
    starts filling the demonstrations' box scaled by ``region``, for ``time_budget``
    seconds each (default 10 x the median demonstration duration); the DS side by side in
    ``jobs`` processes (default: one per DS, as the cores allow; the same results)."""
    from dsmp import progress
    from dsmp.sweep import default_jobs, run_jobs

    o = EVALUATE.check({"region": region, "starts": starts, "seed": seed,
                        "time_budget": time_budget, "jobs": jobs})
    m = as_model(model)
    studies = [(ds, o["region"], o["starts"], o["seed"], o["time_budget"])
               for ds in m.policy.systems]
    workers = min(o["jobs"] or default_jobs(), len(studies))
    with progress.activity("region of applicability", unit=" steps"):
        if workers <= 1:
            results = [_region_study(s) for s in studies]
        else:
            results = run_jobs(_region_study, studies, workers, progress=False,
                               label="region studies")
    return Region({"format": "dsmp-region", "format_version": 1,
                   "model": Path(m.path).name if m.path else None, "region": results})


def _region_study(study: tuple[Any, float, int, int, float | None]) -> dict[str, Any]:
    """One DS's region study (a job of :func:`region`)."""
    from dsmp.region import region_of_applicability

    ds, factor, starts, seed, budget = study
    return region_of_applicability(ds, factor, starts, seed, time_budget=budget)


Figure = tuple[str, Callable[[Path], Any]]


def plan_figures(rollouts: Sequence[tuple[str, dict[str, Any], dict[str, Any]]],
                 dataset: Dataset | None, model: Model | None, factor: float,
                 robot_urdf: str | None) -> list[Figure]:
    """The figures the inputs allow, ``(file name, draw(path))``, before any is drawn."""
    import numpy as np

    from dsmp import plot as figures
    from dsmp.evaluation import rollout_kinematics

    policy = model.policy if model is not None else None
    _check_every_input_draws(dataset, model)
    plan: list[Figure] = []
    if dataset is not None and dataset.position_dim:
        plan.append(("paths.png", lambda p: figures.plot_paths_3d(
            dataset, [(a, t) for _, a, t in rollouts], p)))
    if policy is not None:
        for system in ("position", "orientation"):
            if dataset is not None and getattr(policy, system) is not None:
                plan.append((f"phase_{system}.png",
                             lambda p, s=system: figures.plot_phase(dataset, policy, p, s)))
        if policy.position is not None:
            plan.append(("streamlines.png",
                         lambda p: figures.plot_streamlines(policy, p, dataset, factor)))
    if len(rollouts) >= 2:
        plan.append(("sweep_summary.png", lambda p: figures.plot_sweep_summary(
            [(stem, attrs) for stem, _, attrs in rollouts], p)))
    for stem, arrays, attrs in rollouts:
        plan.append((f"{stem}_timeline.png",
                     lambda p, a=arrays, t=attrs: figures.plot_timeline(a, t, p).path))
        kin, _ = rollout_kinematics(str(attrs.get("robot", "")), attrs.get("ee_frame"),
                                    np.asarray(arrays["q"]).shape[1], {}, robot_urdf)
        if kin is not None:
            plan.append((f"{stem}_joints.png", lambda p, a=arrays, t=attrs, k=kin:
                         figures.plot_joints(a, t, k.joints, p, joint_names=list(k.joint_names),
                                             theta=k.theta, units=k.units)))
    return plan


def _check_every_input_draws(dataset: Dataset | None, model: Model | None) -> None:
    """Refuse a dataset or model that would add no figure (an orientation-only model without
    the demonstrations its phase plot needs, a dataset without positions and no model): one
    line naming the file and what to add, not a silent empty (or partial) folder."""
    if model is not None and model.policy.position is None and dataset is None:
        raise DsmpError(f"has no position DS, so it draws no figure without the "
                        f"demonstrations (its phase plot needs them): give {arg('dataset')} "
                        "DATASET.h5 too", model.path or arg("model"))
    if dataset is not None and not dataset.position_dim and model is None:
        raise DsmpError(f"has no positions, so it draws no figure without a model (its phase "
                        f"plot needs one): give {arg('model')} MODEL.h5 too",
                        dataset.path or arg("dataset"))


def figure_inputs(rollouts: Rollouts | None, **options: Any
                  ) -> tuple[list[tuple[str, dict[str, Any], dict[str, Any]]], Dataset | None,
                             Model | None, dict[str, Any]]:
    """The rollouts ``(stem, arrays, attrs)``, dataset, model and options of :func:`plot`."""
    from dsmp.formats.rollout import read_rollout

    o = {**PLOT.defaults(), **PLOT.check({k: v for k, v in options.items()
                                          if not isinstance(v, Dataset | Model | Policy)},
                                         )}
    dataset = options.get("dataset")
    model = options.get("model")
    if not (rollouts or dataset is not None or model is not None):
        raise InvalidArgument("nothing to plot: give rollouts, dataset and/or model")
    PLOT.check_needs({**o, "model": model, "rollouts": bool(rollouts)},
                     PLOT.explicit({k: v for k, v in options.items()
                                    if not isinstance(v, Dataset | Model | Policy)}))
    if o["robot_urdf"]:
        from dsmp.formats.files import regular_input

        regular_input(o["robot_urdf"], "a URDF file")
    shown = None if dataset is None else as_dataset(dataset)
    fitted = None if model is None else as_model(model)
    items = []
    for i, item in enumerate(_items(rollouts) if rollouts else []):
        if isinstance(item, tuple):
            name, arrays, attrs = item
            items.append((Path(name).stem if name else f"rollout_{i:03d}", arrays, attrs))
        else:
            arrays, attrs = read_rollout(item)
            items.append((Path(item).stem, arrays, attrs))
    return items, shown, fitted, o


def draw_figures(output_dir: str | Path, rollouts: Rollouts | None = None, *, force: bool = False,
         **options: Any) -> list[Path]:
    """Draw every figure the inputs allow into ``output_dir`` (PNG; created if its parent
    exists): demonstrations and rollouts in 3-D, phase plots with the GMM and GMR,
    streamlines, a sweep's summary, each rollout's timeline and joints.  Every figure, or
    none; an existing one is replaced only with ``force``.  Options: ``dataset``,
    ``model`` (objects or paths), ``region``, ``robot_urdf``."""
    from dsmp import progress
    from dsmp.formats.files import REPLACE_HINT, check_output_dir, staged_files

    out = Path(check_paths(output_dir, arg("output_dir"))[0])
    items, dataset, model, o = figure_inputs(rollouts, **options)
    plan = plan_figures(items, dataset, model, o["region"], o["robot_urdf"])
    inputs = [str(v) for v in (*(i for i in _listed(rollouts) if isinstance(i, str | Path)),
                               options.get("dataset"), options.get("model"), o["robot_urdf"])
              if isinstance(v, str | Path)]
    check_output_dir(out, inputs, [name for name, _ in plan])
    existing = [name for name, _ in plan if (out / name).exists()]
    if existing and not force:
        raise DsmpError(f"exists; {REPLACE_HINT}", out / existing[0])
    with staged_files(out, replace=force) as stage:  # every figure, or none
        written: list[Path] = []
        with progress.activity("figures", total=len(plan), unit=" figures"):
            for name, draw in plan:
                written.append(out / draw(stage / name).name)
                progress.tick()
    return written


def report_page(folders: Sequence[str | Path], title: str = "dsmp report",
                output: str | Path | None = None) -> str:
    """One self-contained HTML page of each task folder's figures and metrics (``output``:
    where the page will be written, so a folder's ``replay.html`` is linked relative to
    it)."""
    from dsmp.report import build_report

    folders = check_paths(folders, arg("folders"))
    if any(not str(f).strip() for f in folders):
        raise InvalidArgument("an empty name is not a task folder; give the path of one (e.g. "
                              "out/katana_brick)")
    if not isinstance(title, str):
        raise InvalidArgument(f"{arg('title')}: {type(title).__name__}; give text")
    return build_report([Path(f) for f in folders], title,
                        None if output is None else Path(output))


def replay_page(rollouts: Sequence[str | Path | Rollout] | str | Path | Rollout | Sweep, *,
                title: str = "dsmp replay", **options: Any) -> str:
    """One self-contained, offline HTML page animating rollouts (files, sweep folders, or
    rollouts saved to a file) on their arms, with the target, the paths, the demonstrations
    of ``dataset`` and the perturbations (needs ``pip install 'dsmp[sim]'``).  The options
    are ``dsmp replay``'s (:data:`dsmp.pipeline.parameters.REPLAY`)."""
    from dsmp import replay as scene

    o = {**REPLAY.defaults(), **REPLAY.check({k: v for k, v in options.items()
                                              if not isinstance(v, Dataset)})}
    shown = options.get("dataset")
    if not isinstance(title, str):
        raise InvalidArgument(f"{arg('title')}: {type(title).__name__}; give text")
    paths = []
    for r in _listed(rollouts):
        if isinstance(r, Rollout) and not r.path:
            raise InvalidArgument(f"{arg('rollouts')}: a rollout in memory; save it first "
                                  "(rollout.save(path)) and replay the file")
        paths.append(r.path if isinstance(r, Rollout) else r)
    scene.meshcat_modules()  # the extra, before any work
    if o["robot_urdf"]:
        from dsmp.formats.files import regular_input

        regular_input(o["robot_urdf"], "a URDF file")
    dataset = None if shown is None else as_dataset(shown)
    loaded = scene.load_replay(paths, o["robot_urdf"])
    return scene.replay_html(loaded, dataset, o["fps"], o["layout"], title)
